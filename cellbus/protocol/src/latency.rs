//! Latency histograms (HDR, 2 significant digits, 100 ns to 1 h) of a run's hops. The world
//! records the tick's exchange, each command's delivery (its send stamp to the world taking
//! it; every process reads the same CLOCK_MONOTONIC) and the integrate step, and writes them
//! as `latency.json`; each robot records its sample deliveries, its compute time, the
//! deliveries of its cell's bids and its own auction rounds (`RobotHops`), and leaves them as
//! bucket counts for the harness to merge into the same file.

use hdrhistogram::Histogram;
use serde::Serialize;

/// One hop's histogram, in nanoseconds.
#[derive(Debug, Clone)]
pub struct Hop {
    histogram: Histogram<u64>,
}

impl Default for Hop {
    fn default() -> Hop {
        // Two significant digits (1%) keep each histogram near 30 KB, which matters in a robot
        // process whose whole budget is 6 MB.
        Hop { histogram: Histogram::new_with_bounds(100, 3_600_000_000_000, 2).expect("constant bounds that hdrhistogram accepts") }
    }
}

/// A hop's figures, in microseconds.
#[derive(Debug, Clone, PartialEq, Serialize, serde::Deserialize)]
pub struct Percentiles {
    pub count: u64,
    pub mean_us: f64,
    pub p50_us: f64,
    pub p90_us: f64,
    pub p99_us: f64,
    pub p999_us: f64,
    pub max_us: f64,
    /// The percentile curve: (quantile, microseconds) at `CURVE_QUANTILES`, for plotting the
    /// whole distribution (absent in files written before it existed).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub curve: Vec<(f64, f64)>,
}

/// Where a hop's percentile curve is sampled: the body, then ever further into the tail.
pub const CURVE_QUANTILES: [f64; 14] = [0.0, 0.1, 0.25, 0.5, 0.75, 0.9, 0.95, 0.99, 0.995, 0.999, 0.9995, 0.9999, 0.99999, 1.0];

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

    /// Add every count of `other`.
    pub fn merge(&mut self, other: &Hop) {
        // Both have the same bounds, so adding cannot fail.
        let _ = self.histogram.add(&other.histogram);
    }

    /// The recorded buckets as (value in ns, count), for storing.
    pub fn buckets(&self) -> Vec<(u64, u64)> {
        self.histogram.iter_recorded().map(|v| (v.value_iterated_to(), v.count_at_value())).collect()
    }

    /// A hop from stored buckets.
    pub fn from_buckets(buckets: &[(u64, u64)]) -> Hop {
        let mut hop = Hop::default();
        for &(value, count) in buckets {
            let _ = hop.histogram.record_n(value.max(1), count);
        }
        hop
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
            curve: if self.histogram.is_empty() {
                Vec::new()
            } else {
                CURVE_QUANTILES.iter().map(|&q| (q, if q >= 1.0 { us(self.histogram.max()) } else { self.quantile_us(q) })).collect()
            },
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
    /// A run across machines: a host's gathering, from the world's side asking to its reply
    /// (the host's own wait for its robots included), per host and phase.
    pub host_round: Hop,
    /// The same less the host's own wait: the way there and back and the handling at both
    /// ends (two machines' clocks are never compared).
    pub host_link: Hop,
    /// Messages and bytes between the world's side and the hosts, both ways.
    pub host_messages: u64,
    pub host_bytes: u64,
}

/// A robot's hops.
#[derive(Debug, Clone, Default)]
pub struct RobotHops {
    /// A sample's send stamp to the robot receiving it.
    pub sample: Hop,
    /// The sample received to the command sent.
    pub compute: Hop,
    /// A cell-mate's bid, from its send stamp to this robot holding its round's set.
    pub bid: Hop,
    /// This robot's own bid sent to its round's set in hand.
    pub round: Hop,
}

/// What a robot leaves for the harness: each hop's buckets.
#[derive(Debug, Clone, Default, PartialEq, Serialize, serde::Deserialize)]
pub struct StoredHops {
    pub hops: std::collections::BTreeMap<String, Vec<(u64, u64)>>,
    /// The robot process's costs, CPU counted from its first sample.
    #[serde(default)]
    pub process: Option<crate::procstat::ProcStats>,
}

impl RobotHops {
    pub fn store(&self) -> StoredHops {
        let hops = [("sample", &self.sample), ("compute", &self.compute), ("bid", &self.bid), ("round", &self.round)]
            .into_iter()
            .map(|(name, hop)| (name.to_string(), hop.buckets()))
            .collect();
        StoredHops { hops, process: None }
    }
}

/// `latency.json`.
#[derive(Debug, Clone, Serialize, serde::Deserialize)]
pub struct LatencyReport {
    pub robots: u32,
    pub ticks: u64,
    /// How many robots left their hops (those that ran to the end); absent until the harness
    /// has merged them.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub robots_reporting: Option<u32>,
    /// Robot-ticks in which a command (or an auction's readiness) missed the deadline.
    #[serde(default)]
    pub misses: u64,
    pub hops: std::collections::BTreeMap<String, Percentiles>,
    /// What the processes cost: the world's reading, and the robots' once the harness has
    /// merged a profiled run's.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub resources: Option<crate::procstat::Resources>,
    /// A run across machines: what crossed between the world's side and the hosts.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub hosts: Option<HostTraffic>,
}

/// What crossed between the world's side and the extra hosts in a run across machines, both
/// ways.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, serde::Deserialize)]
pub struct HostTraffic {
    pub messages: u64,
    pub bytes: u64,
    pub messages_per_tick: f64,
    pub bytes_per_tick: f64,
}

impl WorldHops {
    pub fn report(&self, robots: u32, ticks: u64, misses: u64, world: crate::procstat::ProcStats) -> LatencyReport {
        let mut hops: std::collections::BTreeMap<String, Percentiles> =
            [("tick", &self.tick), ("command", &self.command), ("integrate", &self.integrate)]
                .into_iter()
                .map(|(name, hop)| (name.to_string(), hop.percentiles()))
                .collect();
        for (name, hop) in [("host_round", &self.host_round), ("host_link", &self.host_link)] {
            if hop.count() > 0 {
                hops.insert(name.to_string(), hop.percentiles());
            }
        }
        let per_tick = |x: u64| x as f64 / ticks.max(1) as f64;
        let hosts = (self.host_messages > 0).then(|| HostTraffic {
            messages: self.host_messages,
            bytes: self.host_bytes,
            messages_per_tick: per_tick(self.host_messages),
            bytes_per_tick: per_tick(self.host_bytes),
        });
        LatencyReport {
            robots,
            ticks,
            robots_reporting: None,
            misses,
            hops,
            resources: Some(crate::procstat::Resources::of(world, &[], ticks)),
            hosts,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn quantiles_of_known_samples_come_back_to_two_digits() {
        let mut hop = Hop::default();
        // 1..=1000 us: the p-quantile is p * 1000 us.
        for us in 1..=1000u64 {
            hop.record(us * 1000);
        }
        let p = hop.percentiles();
        assert_eq!(p.count, 1000);
        let near = |got: f64, want: f64| (got - want).abs() <= want * 1e-2 + 1e-9;
        assert!(near(p.p50_us, 500.0), "{p:?}");
        assert!(near(p.p90_us, 900.0), "{p:?}");
        assert!(near(p.p99_us, 990.0), "{p:?}");
        assert!(near(p.max_us, 1000.0), "{p:?}");
        assert!(near(p.mean_us, 500.5), "{p:?}");
        assert!(p.p50_us <= p.p90_us && p.p90_us <= p.p99_us && p.p99_us <= p.p999_us && p.p999_us <= p.max_us);
        assert_eq!(p.curve.len(), CURVE_QUANTILES.len());
        assert!(p.curve.windows(2).all(|w| w[0].0 < w[1].0 && w[0].1 <= w[1].1), "the curve rises: {:?}", p.curve);
        assert!(
            (p.curve[0].1 - 1.0).abs() < 0.05 && near(p.curve[3].1, 500.0) && p.curve.last() == Some(&(1.0, p.max_us)),
            "{:?}",
            p.curve
        );
    }

    #[test]
    fn stored_buckets_merge_back_into_the_same_percentiles() {
        let (mut a, mut b, mut both) = (Hop::default(), Hop::default(), Hop::default());
        for ns in (1..500u64).map(|k| k * 7919 % 1_000_000) {
            a.record(ns);
            both.record(ns);
        }
        for ns in (1..300u64).map(|k| k * 104_729 % 5_000_000) {
            b.record(ns);
            both.record(ns);
        }
        let mut merged = Hop::from_buckets(&a.buckets());
        merged.merge(&Hop::from_buckets(&b.buckets()));
        assert_eq!(merged.percentiles(), both.percentiles());
    }

    #[test]
    fn an_empty_hop_reports_zeros_and_wild_values_are_clamped() {
        let mut hop = Hop::default();
        assert_eq!(hop.percentiles().count, 0);
        assert!(hop.percentiles().curve.is_empty());
        assert_eq!(hop.quantile_us(0.5), 0.0);
        hop.record(0);
        hop.record(u64::MAX);
        assert_eq!(hop.count(), 2);
        assert!(hop.percentiles().max_us >= 3.5e9, "an hour is the top");
    }
}
