//! Swarm metrics, as the paper defines them: the population per cell, the population RMSE
//! `sqrt(mean over cells of (N_i - N-bar_i)^2)`, and the control effort per robot, the
//! integral of |u| dt.

use serde::{Deserialize, Serialize};

use crate::world::{RobotStatus, World};

/// Where the robots are at one instant.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct Population {
    /// N_i, live robots per cell.
    pub per_cell: Vec<u32>,
    /// Live robots outside the workspace (open walls only).
    pub outside: u32,
    /// Quarantined robots.
    pub quarantined: u32,
}

impl Population {
    pub fn of(world: &World) -> Population {
        let mut per_cell = vec![0; world.map().len()];
        let (mut outside, mut quarantined) = (0, 0);
        for v in &world.state().vehicles {
            match (v.status, v.cell) {
                (RobotStatus::Quarantined { .. }, _) => quarantined += 1,
                (RobotStatus::Live, Some(c)) => per_cell[c.index()] += 1,
                (RobotStatus::Live, None) => outside += 1,
            }
        }
        Population { per_cell, outside, quarantined }
    }

    /// All robots accounted for: in a cell, outside or quarantined.
    pub fn total(&self) -> u64 {
        self.per_cell.iter().map(|&n| u64::from(n)).sum::<u64>() + u64::from(self.outside) + u64::from(self.quarantined)
    }
}

/// The population RMSE against `desired`, over all cells of the map.
pub fn rmse(per_cell: &[u32], desired: &[u32]) -> f64 {
    if per_cell.is_empty() {
        return 0.0;
    }
    let sum: f64 = per_cell
        .iter()
        .zip(desired)
        .map(|(&n, &d)| {
            let e = f64::from(n) - f64::from(d);
            e * e
        })
        .sum();
    (sum / per_cell.len() as f64).sqrt()
}

/// The nearest-rank percentile `q` in [0, 1] of `sorted` (ascending); 0 for an empty slice.
pub fn percentile(sorted: &[f64], q: f64) -> f64 {
    if sorted.is_empty() {
        return 0.0;
    }
    let rank = (q * sorted.len() as f64).ceil() as usize;
    sorted[rank.clamp(1, sorted.len()) - 1]
}

/// A count of robot moves from one cell to another (`None` = outside the workspace).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct Transition {
    pub from: Option<u32>,
    pub to: Option<u32>,
    pub count: u64,
}

/// What a run's metrics accumulate tick by tick, identical for every transport.
#[derive(Debug, Clone, PartialEq)]
pub struct RunMetrics {
    desired: Vec<u32>,
    /// Ticks at or after this one make up "the last 10% of the run".
    tail_from_tick: u64,
    tail_sum: f64,
    tail_n: u64,
    /// The RMSE at the latest observed tick.
    pub rmse: f64,
}

impl RunMetrics {
    /// Metrics for a run of `ticks` control ticks. "The last 10%" is the last `ticks / 10`
    /// ticks observed after a step (at least the final one): ticks 4051..=4500 of 4500.
    pub fn new(desired: Vec<u32>, ticks: u64) -> RunMetrics {
        let tail = (ticks / 10).max(1);
        let tail_from_tick = (ticks + 1).saturating_sub(tail);
        RunMetrics { desired, tail_from_tick, tail_sum: 0.0, tail_n: 0, rmse: f64::NAN }
    }

    pub fn desired(&self) -> &[u32] {
        &self.desired
    }

    /// Observe the world after a tick; returns its population.
    pub fn observe(&mut self, world: &World) -> Population {
        let pop = Population::of(world);
        self.rmse = rmse(&pop.per_cell, &self.desired);
        if world.tick() >= self.tail_from_tick {
            self.tail_sum += self.rmse;
            self.tail_n += 1;
        }
        pop
    }

    /// Mean RMSE over the last 10% of the ticks observed so far (NaN before the tail).
    pub fn rmse_tail_mean(&self) -> f64 {
        if self.tail_n == 0 { f64::NAN } else { self.tail_sum / self.tail_n as f64 }
    }
}

/// Effort statistics over all robots: (mean, p50, p90).
pub fn effort_stats(world: &World) -> (f64, f64, f64) {
    let mut e: Vec<f64> = world.state().vehicles.iter().map(|v| v.effort).collect();
    if e.is_empty() {
        return (0.0, 0.0, 0.0);
    }
    let mean = e.iter().sum::<f64>() / e.len() as f64;
    e.sort_by(f64::total_cmp);
    (mean, percentile(&e, 0.5), percentile(&e, 0.9))
}

/// The world's transition counts as a list, in (from, to) order with outside last.
pub fn transitions(world: &World) -> Vec<Transition> {
    world
        .state()
        .transitions
        .iter()
        .map(|(&(from, to), &count)| Transition { from: from.map(|c| c.0), to: to.map(|c| c.0), count })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rmse_is_the_root_mean_square_over_cells() {
        assert_eq!(rmse(&[1, 2, 3, 4], &[1, 2, 3, 4]), 0.0);
        assert!((rmse(&[3, 1], &[1, 1]) - (2.0f64).sqrt()).abs() < 1e-15);
        assert!((rmse(&[0, 0, 0, 0], &[2, 2, 2, 2]) - 2.0).abs() < 1e-15);
    }

    #[test]
    fn percentiles_use_the_nearest_rank() {
        let v: Vec<f64> = (1..=10).map(f64::from).collect();
        assert_eq!(percentile(&v, 0.5), 5.0);
        assert_eq!(percentile(&v, 0.9), 9.0);
        assert_eq!(percentile(&v, 0.0), 1.0);
        assert_eq!(percentile(&v, 1.0), 10.0);
        assert_eq!(percentile(&[], 0.5), 0.0);
    }
}
