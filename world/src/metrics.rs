//! Swarm metrics, as the paper defines them: the population per cell, the population RMSE
//! `sqrt(mean over cells of (N_i - N-bar_i)^2)`, and the control effort per robot, the
//! integral of |u| dt. Also what the macroscopic models are fitted from: the moves between
//! cells, and (`RegimeMetrics`) robot-time and moves split by each cell's auction regime.

use std::collections::BTreeMap;

use protocol::Schedule;
use serde::{Deserialize, Serialize};

use crate::world::World;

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
        // From the world's compact array of cells (`None` outside or quarantined) and its
        // quarantines (a vehicle is quarantined once, for good), not from every vehicle.
        let mut in_cells = 0u32;
        for &c in world.cells().iter().flatten() {
            per_cell[c.index()] += 1;
            in_cells += 1;
        }
        let quarantined = world.state().quarantines.len() as u32;
        let outside = world.robots() as u32 - in_cells - quarantined;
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

/// One regime's share of a run (see `RegimeMetrics`): robot-time per cell and moves out of
/// each cell, counted while the cell moved from was in this regime.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RegimeTally {
    /// Robot-time per cell: the left-point sum of N_i times the control period over the steps
    /// in which cell i was in this regime.
    pub exposure: Vec<f64>,
    /// Moves out of a cell during those steps, by edge (`to: null` = outside), in (from, to)
    /// order.
    pub moves: Vec<Transition>,
}

/// `summary.json`'s `regimes`: a controlled run's robot-time and moves split by each cell's
/// regime, surplus (N_i > N-bar_i at the last auction) or not. Null for a run without auctions.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RegimeCounts {
    /// Time between auctions, T_a; the auctions are at t = 0, T_a, 2 T_a, ...
    pub auction_period: f64,
    /// Time from an auction to the first commands it decides: one control period.
    pub decision_delay: f64,
    /// Cells with a surplus: their robots are ranked and the surplus told to leave.
    pub surplus: RegimeTally,
    /// Cells without one: every robot stays.
    pub no_surplus: RegimeTally,
}

/// Robot-time and moves per regime, accumulated step by step from the world alone (so both
/// modes record the same).
///
/// Which population sets the regime for which steps: step k is the world's advance from tick
/// k to k + 1 with the commands of tick k. At an auction tick a the regime of cell i becomes
/// `surplus_i = N_i(a) > N-bar_i`, N_i(a) the live robots in cell i at tick a, which are the
/// robots that bid in cell i at that auction (in the multi-process run, all of them unless one
/// misses the auction barrier). The bids are decided on at tick a + 1, so that
/// regime governs the commands of ticks a + 1 ..= a + T_a, the steps a + 1 ..= a + T_a (a
/// robot told to leave keeps leaving until the next decision). Step 0 comes before any
/// decision: every robot starts with the task STAY, as in a cell without surplus, so every
/// cell is in the no-surplus regime for it. A step's robot-time and its moves out of cell i
/// go to cell i's regime for that step; moves from outside the workspace belong to no cell
/// and are left out.
#[derive(Debug, Clone, PartialEq)]
pub struct RegimeMetrics {
    schedule: Schedule,
    control_dt: f64,
    desired: Vec<u32>,
    /// Per cell: the regime of the current step (true = surplus).
    in_force: Vec<bool>,
    /// The regime of the last auction tick, in force from the step after it.
    decided: Option<Vec<bool>>,
    /// The world's tick at the last observation (`observe` follows every advance).
    seen_tick: u64,
    /// Per regime (0 = no surplus, 1 = surplus): robot-ticks per cell and moves per edge.
    robot_ticks: [Vec<u64>; 2],
    moves: [BTreeMap<(u32, Option<u32>), u64>; 2],
}

impl RegimeMetrics {
    /// Start observing `world`, whose population is `now`, at its current tick, with N-bar
    /// `desired` per cell.
    pub fn new(schedule: Schedule, desired: Vec<u32>, world: &World, now: &Population) -> RegimeMetrics {
        let cells = desired.len();
        let mut m = RegimeMetrics {
            schedule,
            control_dt: world.control_dt(),
            in_force: vec![false; cells],
            decided: None,
            desired,
            seen_tick: world.tick(),
            robot_ticks: [vec![0; cells], vec![0; cells]],
            moves: [BTreeMap::new(), BTreeMap::new()],
        };
        m.decide(world.tick(), now);
        m
    }

    /// Account for the step that just took `world` from population `before` (at the previous
    /// tick) to `now` (at its current tick).
    pub fn observe(&mut self, before: &Population, now: &Population, world: &World) {
        for (i, &n) in before.per_cell.iter().enumerate() {
            if let Some(&surplus) = self.in_force.get(i) {
                self.robot_ticks[usize::from(surplus)][i] += u64::from(n);
            }
        }
        debug_assert_eq!(world.tick(), self.seen_tick + 1, "observed after every advance");
        self.seen_tick = world.tick();
        for &(from, to) in world.last_moves() {
            if let Some(from) = from {
                let surplus = self.in_force.get(from.index()).copied().unwrap_or(false);
                *self.moves[usize::from(surplus)].entry((from.0, to.map(|c| c.0))).or_insert(0) += 1;
            }
        }
        if let Some(decided) = self.decided.take() {
            self.in_force = decided;
        }
        self.decide(world.tick(), now);
    }

    fn decide(&mut self, tick: u64, pop: &Population) {
        if self.schedule.is_auction(tick) {
            self.decided = Some(self.desired.iter().enumerate().map(|(i, &d)| pop.per_cell.get(i).is_some_and(|&n| n > d)).collect());
        }
    }

    /// The counts so far.
    pub fn counts(&self) -> RegimeCounts {
        let tally = |r: usize| RegimeTally {
            exposure: self.robot_ticks[r].iter().map(|&n| n as f64 * self.control_dt).collect(),
            moves: self.moves[r].iter().map(|(&(from, to), &count)| Transition { from: Some(from), to, count }).collect(),
        };
        RegimeCounts {
            auction_period: self.schedule.ticks_per_auction as f64 * self.control_dt,
            decision_delay: self.control_dt,
            surplus: tally(1),
            no_surplus: tally(0),
        }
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
