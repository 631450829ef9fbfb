//! Latency histograms (HDR, 3 significant digits, 1 ns to 1 h) of the hops the world sees:
//! the whole tick's exchange, each command's delivery (its send stamp to the world taking
//! it; every process reads the same CLOCK_MONOTONIC), and the integrate step. The world
//! writes them as `latency.json` at the end of a multi-process run.

use hdrhistogram::Histogram;
use serde::Serialize;

/// One hop's histogram, in nanoseconds.
#[derive(Debug, Clone)]
pub struct Hop {
    histogram: Histogram<u64>,
}

impl Default for Hop {
    fn default() -> Hop {
        Hop { histogram: Histogram::new_with_bounds(1, 3_600_000_000_000, 3).expect("constant bounds that hdrhistogram accepts") }
    }
}

/// A hop's figures, in microseconds.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Percentiles {
    pub count: u64,
    pub mean_us: f64,
    pub p50_us: f64,
    pub p90_us: f64,
    pub p99_us: f64,
    pub p999_us: f64,
    pub max_us: f64,
}

impl Hop {
    /// Record one latency; values outside 1 ns..1 h are clamped into it.
    pub fn record(&mut self, ns: u64) {
        self.histogram.saturating_record(ns.max(1));
    }

    pub fn count(&self) -> u64 {
        self.histogram.len()
    }

    /// The `q`-quantile (0..=1) in microseconds; 0 with nothing recorded.
    pub fn quantile_us(&self, q: f64) -> f64 {
        if self.histogram.is_empty() { 0.0 } else { self.histogram.value_at_quantile(q) as f64 / 1000.0 }
    }

    pub fn percentiles(&self) -> Percentiles {
        let us = |ns: u64| ns as f64 / 1000.0;
        Percentiles {
            count: self.count(),
            mean_us: if self.histogram.is_empty() { 0.0 } else { self.histogram.mean() / 1000.0 },
            p50_us: self.quantile_us(0.5),
            p90_us: self.quantile_us(0.9),
            p99_us: self.quantile_us(0.99),
            p999_us: self.quantile_us(0.999),
            max_us: if self.histogram.is_empty() { 0.0 } else { us(self.histogram.max()) },
        }
    }
}

/// The world's hops.
#[derive(Debug, Clone, Default)]
pub struct WorldHops {
    /// First sample sent to last command taken, per tick.
    pub tick: Hop,
    /// A command's send stamp to the world taking it.
    pub command: Hop,
    /// `World::advance`, per tick.
    pub integrate: Hop,
}

/// `latency.json`.
#[derive(Debug, Serialize)]
pub struct LatencyReport {
    pub robots: u32,
    pub ticks: u64,
    pub hops: std::collections::BTreeMap<&'static str, Percentiles>,
}

impl WorldHops {
    pub fn report(&self, robots: u32, ticks: u64) -> LatencyReport {
        let hops = [("tick", &self.tick), ("command", &self.command), ("integrate", &self.integrate)]
            .into_iter()
            .map(|(name, hop)| (name, hop.percentiles()))
            .collect();
        LatencyReport { robots, ticks, hops }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn quantiles_of_known_samples_come_back_to_three_digits() {
        let mut hop = Hop::default();
        // 1..=1000 us: the p-quantile is p * 1000 us.
        for us in 1..=1000u64 {
            hop.record(us * 1000);
        }
        let p = hop.percentiles();
        assert_eq!(p.count, 1000);
        let near = |got: f64, want: f64| (got - want).abs() <= want * 1e-3 + 1e-9;
        assert!(near(p.p50_us, 500.0), "{p:?}");
        assert!(near(p.p90_us, 900.0), "{p:?}");
        assert!(near(p.p99_us, 990.0), "{p:?}");
        assert!(near(p.max_us, 1000.0), "{p:?}");
        assert!(near(p.mean_us, 500.5), "{p:?}");
        assert!(p.p50_us <= p.p90_us && p.p90_us <= p.p99_us && p.p99_us <= p.p999_us && p.p999_us <= p.max_us);
    }

    #[test]
    fn an_empty_hop_reports_zeros_and_wild_values_are_clamped() {
        let mut hop = Hop::default();
        assert_eq!(hop.percentiles().count, 0);
        assert_eq!(hop.quantile_us(0.5), 0.0);
        hop.record(0);
        hop.record(u64::MAX);
        assert_eq!(hop.count(), 2);
        assert!(hop.percentiles().max_us >= 3.5e9, "an hour is the top");
    }
}
