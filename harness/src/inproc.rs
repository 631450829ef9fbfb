//! The in-process reference run: the world's physics and N controllers in one process, with
//! the in-memory cell bus (`cellbus::local`) in between.
//!
//! Per control tick: every live robot gets its own sample and the bids its cell's bus
//! delivered, steps its controller, posts its bid (on auction ticks) and hands back its
//! command; the bus then turns this tick's bids into next tick's deliveries and the world
//! integrates one control period. Results go to a `Sink` as the run goes.

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};

use agent::Controller;
use cellbus::fault::{BidFate, CommandFate, Held};
use cellbus::local::LocalBus;
use cellbus::{CellId, RobotId};
use scenario::Scenario;
use scenario::fault::FaultKind;
use scenario::record::{Recorder, Sink, Status, Summary};

/// Why an in-process run failed.
#[derive(Debug, thiserror::Error)]
pub enum RunError {
    /// The map, the desired counts or the world cannot be built.
    #[error(transparent)]
    Setup(#[from] scenario::SetupError),
    /// T_a or T_c do not fit the control period.
    #[error("cannot build the controllers")]
    Controller(#[from] agent::ControllerError),
    /// T_a or T_c do not fit the control period.
    #[error("cannot build the auction schedule")]
    Schedule(#[from] agent::ScheduleError),
    /// The baseline's plan cannot be made.
    #[error("cannot plan the baseline's allocation")]
    Plan(#[from] cellmap::AssignError),
    /// A result file could not be written; what was written before stays.
    #[error("cannot write results")]
    Io(#[from] std::io::Error),
}

/// Run `scenario` in one process, reporting to `sink`; stops early, keeping what it has,
/// when `stop` becomes true (checked every 1024 robots, so even a huge tick ends promptly).
/// `source` names the scenario's origin.
pub fn run_in_process(scenario: &Scenario, source: &str, sink: &mut dyn Sink, stop: &AtomicBool) -> Result<Summary, RunError> {
    let scenario::Setup { map, desired, mut world } = scenario.setup()?;
    let n = scenario.robots as usize;
    let control_dt = scenario.physics.control_dt();
    let schedule = scenario.controller.auction_schedule(control_dt)?;
    let targets = scenario::plan::targets(scenario.controller.policy, &world, &desired)?;
    let mut controllers = (0..scenario.robots)
        .map(|r| {
            let target = targets.get(r as usize).copied();
            Controller::new(RobotId(r), &scenario.controller, control_dt, Arc::clone(&map), Arc::clone(&desired), target)
        })
        .collect::<Result<Vec<_>, _>>()?;
    let mut bus = LocalBus::new(map.len());
    // The cell each robot bid to at the previous tick: where its deliveries come from.
    let mut bid_cell: Vec<Option<CellId>> = vec![None; n];
    let mut commands = vec![[0.0; 2]; n];
    let mut modes = vec![None; n];
    // Robots a fault ended.
    let mut gone = vec![false; n];
    // Message faults, and the bids they hold back.
    let faults = scenario::fault::message_faults(&scenario.faults, scenario.seed, scenario.robots, control_dt, scenario.t_end);
    let mut held = vec![Held::default(); n];
    let mut last_bid: Vec<Option<cellbus::Bid>> = vec![None; n];

    let ticks = scenario.ticks();
    let _span = tracing::info_span!("run", scenario = %scenario.name, seed = scenario.seed, robots = scenario.robots).entered();
    tracing::info!(ticks, control_dt, "in-process run starts");
    let mut rec = Recorder::start(scenario, source, desired.to_vec(), schedule, &world, sink)?;
    let mut status = Status::Completed;

    while world.tick() < ticks {
        if stop.load(Ordering::Relaxed) {
            status = Status::Interrupted;
            break;
        }
        let tick = world.tick();
        // Faults: a killed or exited robot's controller stops (its vehicle drifts with u = 0,
        // it bids no more), as in the multi-process run; a restarted robot gets a new
        // controller at once (there is no process to wait for); a stall needs a process, so
        // it is reported as not injected.
        for (f, fault) in scenario.faults.iter().enumerate().filter(|(_, fault)| fault.tick(control_dt) == tick) {
            let robots = fault.targets(f, scenario.seed, scenario.robots, |r| world.state().vehicles[r.index()].cell);
            if fault.kind.message().is_some() {
                rec.fault(fault, tick, &robots, true);
                continue;
            }
            if matches!(fault.kind, FaultKind::Sigint | FaultKind::Sigterm) {
                // As the signal would: the run stops at the end of this tick's record.
                rec.fault(fault, tick, &robots, true);
                stop.store(true, Ordering::Relaxed);
                continue;
            }
            let injected = fault.kind.ends_robots();
            if !injected {
                tracing::warn!(fault = f, kind = fault.kind.name(), "an in-process run has no process for this fault; it is skipped");
            }
            rec.fault(fault, tick, &robots, injected);
            for &r in robots.iter().filter(|_| injected) {
                if fault.kind == FaultKind::Restart {
                    let target = targets.get(r.index()).copied();
                    controllers[r.index()] =
                        Controller::new(r, &scenario.controller, control_dt, Arc::clone(&map), Arc::clone(&desired), target)?;
                    bid_cell[r.index()] = None;
                } else if !gone[r.index()] {
                    gone[r.index()] = true;
                    let lost = scenario::record::Lost { robot: r.0, tick, t: world.time(), detected_ms: 0.0, rejoined_tick: None };
                    rec.lost(lost, Some((f, 0.0)));
                }
            }
        }
        let mut stopped = false;
        for (i, controller) in controllers.iter_mut().enumerate() {
            // A stop mid-tick abandons the tick: the results end at the last whole one.
            if i % 1024 == 1023 && stop.load(Ordering::Relaxed) {
                stopped = true;
                break;
            }
            let sample = if gone[i] { None } else { world.sample(RobotId(i as u32)) };
            let Some(sample) = sample else {
                commands[i] = [0.0; 2];
                modes[i] = None;
                bid_cell[i] = None;
                continue;
            };
            let robot = RobotId(i as u32);
            let bids = bid_cell[i].map_or(&[][..], |c| bus.delivered(c));
            let out = controller.step(&sample, bids);
            bid_cell[i] = out.bid.map(|b| b.cell_id());
            for late in held[i].take_due(tick) {
                bus.post(late);
            }
            if let Some(bid) = out.bid {
                // The same fates as the multi-process transport gives (`cellbus::fault`).
                match faults.bid(robot, bid.cell, tick) {
                    _ if faults.partitioned(bid.cell, tick) => bid_cell[i] = None,
                    BidFate::Send => bus.post(bid),
                    BidFate::Drop => {}
                    BidFate::Delay(k) => held[i].hold(bid, tick + k),
                    BidFate::Duplicate => {
                        bus.post(bid);
                        bus.post(bid);
                    }
                    BidFate::Reorder => {
                        bus.post(bid);
                        if let Some(previous) = last_bid[i] {
                            bus.post(previous);
                        }
                    }
                }
                last_bid[i] = Some(bid);
            }
            let cell = world.state().vehicles[i].cell.map(|c| c.0);
            if faults.command(robot, cell, tick) == CommandFate::Spoil {
                // It reaches the world unusable: a miss, u = 0.
                commands[i] = [0.0; 2];
                modes[i] = None;
                continue;
            }
            commands[i] = out.command.u;
            modes[i] = out.command.mode();
        }
        if stopped {
            status = Status::Interrupted;
            break;
        }
        bus.advance();
        for q in world.advance(&commands) {
            scenario::record::log_quarantine(&q);
        }
        rec.tick(&world, &modes)?;
    }
    Ok(rec.finish(&world, status)?)
}

#[cfg(test)]
mod tests {
    use super::*;
    use scenario::record::Row;
    use scenario::{Overrides, resolve};

    /// Keeps every row and the final summary in memory.
    #[derive(Debug, Default)]
    struct Memory {
        rows: Vec<Row>,
        finished: Option<Summary>,
        checkpoints: usize,
    }

    impl Sink for Memory {
        fn row(&mut self, row: &Row) -> std::io::Result<()> {
            self.rows.push(row.clone());
            Ok(())
        }
        fn checkpoint(&mut self, _: &Summary) -> std::io::Result<()> {
            self.checkpoints += 1;
            Ok(())
        }
        fn finish(&mut self, summary: &Summary, _: &world::World) -> std::io::Result<()> {
            self.finished = Some(summary.clone());
            Ok(())
        }
    }

    fn run(name: &str, robots: u32, set: &[&str]) -> (Summary, Memory) {
        let overrides = Overrides { robots: Some(robots), set: set.iter().map(|s| (*s).to_string()).collect(), ..Overrides::default() };
        let r = resolve(Some(name), &overrides).expect("valid scenario");
        let mut sink = Memory::default();
        let summary = run_in_process(&r.scenario, &r.source, &mut sink, &AtomicBool::new(false)).expect("run");
        (summary, sink)
    }

    #[test]
    fn robots_are_conserved_at_every_recorded_tick() {
        for boundary in ["reflect", "open"] {
            let (_, sink) = run("ring", 120, &["t_end=60", &format!("physics.boundary=\"{boundary}\"")]);
            assert_eq!(sink.rows.len(), 61);
            for row in &sink.rows {
                assert_eq!(row.population.total(), 120, "{boundary} at t = {}", row.t);
            }
        }
    }

    #[test]
    fn a_passive_swarm_in_a_divergence_free_flow_stays_uniform() {
        // mu = 0: the flow is divergence-free and tangential on every wall, and reflecting
        // walls keep the noise from changing that, so a uniform density stays uniform. Pearson's
        // chi-square over the 16 cells (15 degrees of freedom) must stay below its 99.9%
        // critical value, 37.70, at every recorded time (fixed seed: deterministic).
        let (_, sink) = run("passive", 1600, &["t_end=40", "record_every_s=10", "flow.mu=0"]);
        for row in &sink.rows {
            let expected = 100.0;
            let chi2: f64 = row.population.per_cell.iter().map(|&n| (f64::from(n) - expected).powi(2) / expected).sum();
            assert!(chi2 < 37.70, "chi-square {chi2:.1} at t = {}: {:?}", row.t, row.population.per_cell);
        }
    }

    #[test]
    fn a_controlled_ring_ends_far_below_the_passive_swarm() {
        let (controlled, _) = run("ring", 200, &["t_end=200"]);
        let (passive, _) = run("passive", 200, &["t_end=200"]);
        assert!(
            controlled.rmse_final < 0.4 * passive.rmse_final,
            "controlled RMSE {} is not far below passive RMSE {}",
            controlled.rmse_final,
            passive.rmse_final
        );
        assert!(controlled.effort_mean > 0.0);
        assert_eq!(passive.effort_mean, 0.0);
    }

    #[test]
    fn the_same_seed_gives_the_same_results_bit_for_bit() {
        let (a, rows_a) = run("ring", 80, &["t_end=40"]);
        let (b, rows_b) = run("ring", 80, &["t_end=40"]);
        let bits =
            |m: &Memory| m.rows.iter().flat_map(|r| [r.t.to_bits(), r.rmse.to_bits(), r.effort_mean.to_bits()]).collect::<Vec<u64>>();
        assert_eq!(bits(&rows_a), bits(&rows_b));
        assert_eq!(rows_a.rows, rows_b.rows);
        assert_eq!(Summary { wall_s: 0.0, ..a.clone() }, Summary { wall_s: 0.0, ..b });
        assert_eq!(a.rmse_final.to_bits(), rows_a.rows.last().expect("rows").rmse.to_bits());
    }

    #[test]
    fn rmse_mean_averages_exactly_the_last_tenth_of_the_ticks() {
        // 300 ticks, a row every tick: the mean must be over the last 30 rows after t = 0.
        let (summary, sink) = run("ring", 50, &["t_end=30", "record_every_s=0.1"]);
        assert_eq!(sink.rows.len(), 301);
        let tail: Vec<f64> = sink.rows[271..].iter().map(|r| r.rmse).collect();
        assert_eq!(tail.len(), 30);
        let mean = tail.iter().sum::<f64>() / 30.0;
        assert!((summary.rmse_mean - mean).abs() < 1e-12, "rmse_mean {} vs the last 30 rows' {mean}", summary.rmse_mean);
        assert_ne!(summary.rmse_mean, sink.rows[270..].iter().map(|r| r.rmse).sum::<f64>() / 31.0);
    }

    #[test]
    fn every_surplus_robot_is_told_to_leave_at_the_tick_after_the_auction() {
        // Still water, no noise: nobody changes cell before the decision, so the robots in
        // LEAVE during tick 1 (the row at tick 2) are exactly the surplus counted at tick 0.
        let (_, sink) = run("ring", 300, &["t_end=1", "record_every_s=0.1", "flow.A=0", "flow.mu=0", "noise.I=0"]);
        let desired = sink.finished.as_ref().expect("finished").desired.clone();
        let surplus: u32 = sink.rows[0].population.per_cell.iter().zip(&desired).map(|(&n, &d)| n.saturating_sub(d)).sum();
        assert!(surplus > 50, "the initial uniform swarm has a surplus in the centre cells");
        assert_eq!(sink.rows[1].leaving, 0, "tick 0 acts on the initial task, STAY");
        assert_eq!(sink.rows[2].leaving, surplus);
    }

    #[test]
    fn in_a_noise_free_flow_every_baseline_robot_reaches_its_target_cell() {
        // The plan gives every cell exactly its desired count, and the PID follower gets each
        // robot there against the gyres: the final population is the desired one exactly.
        let (summary, _) = run("baseline", 200, &["t_end=200", "noise.I=0"]);
        assert_eq!(summary.population_final, summary.desired);
        assert_eq!(summary.rmse_final, 0.0);
        assert!(summary.effort_mean > 0.0);
    }

    #[test]
    fn each_step_is_counted_in_the_regime_of_the_auction_decided_before_it() {
        // A row every tick, auctions every 100 ticks. Step k (tick k to k + 1) runs on the
        // decision of the last auction tick a < k: cell i is in surplus if N_i(a) > N-bar_i;
        // step 0 precedes every decision and counts as no surplus.
        let (summary, sink) = run("ring", 100, &["t_end=25", "record_every_s=0.1"]);
        let regimes = summary.regimes.as_ref().expect("an auction run records regimes");
        assert_eq!((regimes.auction_period, regimes.decision_delay), (10.0, 0.1));
        let cells = summary.desired.len();
        let mut robot_ticks = [vec![0u64; cells], vec![0u64; cells]];
        for k in 0..sink.rows.len() - 1 {
            let auction = (k > 0).then(|| &sink.rows[(k - 1) / 100 * 100].population.per_cell);
            for (i, &n) in sink.rows[k].population.per_cell.iter().enumerate() {
                let surplus = auction.is_some_and(|p| p[i] > summary.desired[i]);
                robot_ticks[usize::from(surplus)][i] += u64::from(n);
            }
        }
        let exposure = |r: usize| robot_ticks[r].iter().map(|&n| n as f64 * 0.1).collect::<Vec<f64>>();
        assert_eq!(regimes.no_surplus.exposure, exposure(0));
        assert_eq!(regimes.surplus.exposure, exposure(1));
        assert!(regimes.surplus.exposure.iter().sum::<f64>() > 0.0);
        // Every move out of a cell is in exactly one regime.
        let mut split = std::collections::BTreeMap::new();
        for t in regimes.surplus.moves.iter().chain(&regimes.no_surplus.moves) {
            *split.entry((t.from, t.to)).or_insert(0) += t.count;
        }
        let total: std::collections::BTreeMap<_, _> =
            summary.transitions.iter().filter(|t| t.from.is_some()).map(|t| ((t.from, t.to), t.count)).collect();
        assert_eq!(split, total);
        // Without auctions there are no regimes.
        assert_eq!(run("passive", 20, &["t_end=2"]).0.regimes, None);
    }

    #[test]
    fn results_are_reported_as_the_run_goes() {
        let (summary, sink) = run("ring", 30, &["t_end=20"]);
        assert_eq!(summary.status, Status::Completed);
        // One at the start, then one at every tenth but the last (the run takes far less
        // than the 2 s that would add more).
        assert_eq!(sink.checkpoints, 10);
        assert_eq!(sink.finished.as_ref(), Some(&summary));
        assert!(summary.rmse_mean.is_finite());
        assert_eq!(summary.population_final.iter().sum::<u32>(), 30);
        assert_eq!(summary.desired.iter().sum::<u32>(), 30);
    }

    #[test]
    fn a_stop_request_ends_the_run_early_and_keeps_the_summary() {
        let r = resolve(Some("ring"), &Overrides { robots: Some(10), ..Overrides::default() }).expect("valid");
        let mut sink = Memory::default();
        let summary = run_in_process(&r.scenario, &r.source, &mut sink, &AtomicBool::new(true)).expect("run");
        assert_eq!(summary.status, Status::Interrupted);
        assert_eq!(summary.ticks, 0);
        assert_eq!(sink.rows.len(), 1);
    }
}
