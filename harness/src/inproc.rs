//! The in-process reference run: the world and N robots in one process. It is the one world
//! driver (`world_process::driver`) over the in-memory transport (`cellbus::local::LocalSwarm`,
//! which steps every robot's `RobotSide` in this process, on a gang of threads when the run
//! has more than one), so both modes run the same tick.
//!
//! Process faults are played on the robot sides: a killed or exited robot's side ends (its
//! vehicle drifts with u = 0, it bids no more), a restarted robot gets a new side at once
//! (there is no process to wait for), `sigint` and `sigterm` end the run after their tick; a
//! stall or a killed world need a process, so they are reported as not injected.

use std::sync::Arc;
use std::sync::atomic::AtomicBool;

use agent::Controller;
use cellbus::fault::MessageFaults;
use cellbus::local::LocalSwarm;
use cellbus::{CellId, RobotId, RobotSide, Schedule};
use cellmap::CellMap;
use scenario::Scenario;
use scenario::fault::FaultKind;
use scenario::record::{Sink, Summary};
use world_process::control::Report;
use world_process::driver::{self, Deadlines, Host, Injection, Run, SwarmError};

/// Why an in-process run failed.
#[derive(Debug, thiserror::Error)]
pub enum RunError {
    /// The map, the desired counts or the world cannot be built.
    #[error(transparent)]
    Setup(#[from] scenario::SetupError),
    /// A robot's controller cannot be built.
    #[error("cannot build the controllers")]
    Controller(#[from] agent::ControllerError),
    /// T_a or T_c do not fit the control period.
    #[error("cannot build the auction schedule")]
    Schedule(#[from] agent::ScheduleError),
    /// The baseline's plan cannot be made.
    #[error("cannot plan the baseline's allocation")]
    Plan(#[from] cellmap::AssignError),
    /// The worker threads cannot be started.
    #[error("cannot start {threads} worker threads")]
    Threads {
        threads: usize,
        #[source]
        source: std::io::Error,
    },
    /// The run's recording cannot be written.
    #[error("cannot write the run's recording `{}`", path.display())]
    Record {
        path: std::path::PathBuf,
        #[source]
        source: std::io::Error,
    },
    /// The scenario has a fault of a run across machines.
    #[error(
        "fault {index} (`{kind}`) hits a host of a run across machines, and an in-process run has no hosts: run it with `--host ENDPOINT=COUNT` (a build with the cargo feature `multi-host`), or remove the fault"
    )]
    HostFault { index: usize, kind: &'static str },
    /// The scenario gives some robots a program of their own.
    #[error(
        "agent[{table}] runs its robots with the program `{program}`, and an in-process run starts no programs: its robots are this process's own controllers; run it without --in-process (one process per robot), or remove the table's `program` to run its policy in this process"
    )]
    External { table: usize, program: String },
    /// The scenario's `[[agent]]` tables name one robot twice (checked when it is resolved).
    #[error("agent[{first}] and agent[{second}] both name robot {robot}: a robot runs one program")]
    Overlap { first: usize, second: usize, robot: u32 },
    /// The run itself failed; what was written before stays.
    #[error(transparent)]
    Run(#[from] SwarmError),
}

/// What a robot's side is made from, kept to make a restarted robot's new one (and, in
/// `harness replay`, a recorded robot's).
pub struct Robots<'a> {
    scenario: &'a Scenario,
    map: Arc<CellMap>,
    desired: Arc<[u32]>,
    targets: Vec<CellId>,
    schedule: Option<Schedule>,
    faults: Arc<MessageFaults>,
    /// Robot by robot, its `[[agent]]` table.
    of: Vec<Option<usize>>,
}

impl std::fmt::Debug for Robots<'_> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Robots").field("scenario", &self.scenario.name).finish_non_exhaustive()
    }
}

impl<'a> Robots<'a> {
    /// What `scenario`'s robots are made from, with the initial `world` (the baseline plans
    /// from it, a `cells` table reads where the robots start).
    pub fn new(scenario: &'a Scenario, map: &Arc<CellMap>, desired: &Arc<[u32]>, world: &world::World) -> Result<Robots<'a>, RunError> {
        let control_dt = scenario.physics.control_dt();
        let schedule = scenario.auction_schedule()?;
        let targets = scenario::plan::targets(scenario, world, desired)?;
        let faults = scenario::fault::message_faults(&scenario.faults, scenario.seed, scenario.robots, control_dt, scenario.t_end);
        let of = scenario.agent_of(world.cells()).map_err(|o| RunError::Overlap { first: o.first, second: o.second, robot: o.robot })?;
        Ok(Robots { scenario, map: Arc::clone(map), desired: Arc::clone(desired), targets, schedule, faults: Arc::new(faults), of })
    }

    /// Robot `robot`'s side with its controller, as at the start of the run.
    pub fn side(&self, robot: RobotId) -> Result<RobotSide<Controller>, agent::ControllerError> {
        let control_dt = self.scenario.physics.control_dt();
        let target = self.targets.get(robot.index()).copied();
        let config = self.scenario.controller_of(&self.of, robot.index());
        let controller = Controller::new(robot, &config, control_dt, Arc::clone(&self.map), Arc::clone(&self.desired), target)?;
        Ok(RobotSide::new(robot, controller, Arc::clone(&self.map), self.schedule, Arc::clone(&self.faults)))
    }
}

/// The in-process run's host: it plays process faults on the robot sides, and paces the run.
struct InProcess<'a> {
    robots: Robots<'a>,
    /// A `sigint` or `sigterm` fault was played: the run ends after this tick.
    signalled: bool,
    /// Simulated time units per wall second, and when the run started and how many ticks it
    /// has done (`--pace`).
    pace: Option<(f64, std::time::Instant, u64)>,
    control_dt: f64,
    /// A signal: a paced run stops waiting.
    stop: &'a AtomicBool,
}

impl<'s> Host<LocalSwarm<'s, Controller>> for InProcess<'_> {
    fn report(&mut self, _: Report) {}

    fn inject(&mut self, swarm: &mut LocalSwarm<'s, Controller>, i: &Injection) -> Option<Vec<RobotId>> {
        match i.fault.kind {
            // As the signal would: the run stops at the end of this tick's record.
            FaultKind::Sigint | FaultKind::Sigterm => {
                self.signalled = true;
                Some(i.robots.to_vec())
            }
            FaultKind::Restart => {
                let mut hit = Vec::new();
                let running: Vec<RobotId> = i.robots.iter().copied().filter(|&r| swarm.running(r)).collect();
                for r in running {
                    match self.robots.side(r) {
                        Ok(side) => {
                            swarm.replace(side);
                            hit.push(r);
                        }
                        Err(e) => tracing::warn!(robot = r.0, error = %e, "cannot restart the robot"),
                    }
                }
                Some(hit)
            }
            kind if kind.ends_robots() => {
                let hit: Vec<RobotId> = i.robots.iter().copied().filter(|&r| swarm.running(r)).collect();
                hit.iter().for_each(|&r| swarm.end(r));
                Some(hit)
            }
            _ => {
                tracing::warn!(
                    fault = i.index,
                    kind = i.fault.kind.name(),
                    "an in-process run has no process for this fault; it is skipped"
                );
                None
            }
        }
    }

    fn ends_after_tick(&mut self) -> bool {
        if let Some((pace, started, ticks)) = self.pace.as_mut() {
            *ticks += 1;
            let due =
                std::time::Duration::try_from_secs_f64(*ticks as f64 * self.control_dt / *pace).ok().and_then(|d| started.checked_add(d));
            // In short naps, so a signal ends the wait.
            while let Some(left) = due.and_then(|d| d.checked_duration_since(std::time::Instant::now())) {
                if self.stop.load(std::sync::atomic::Ordering::Relaxed) {
                    break;
                }
                std::thread::sleep(left.min(std::time::Duration::from_millis(50)));
            }
        }
        self.signalled
    }
}

/// Run `scenario` in one process on `threads` threads (1: on the caller's alone; the results
/// are the same bits for any number), reporting to `sink`; stops early, keeping what it has,
/// when `stop` becomes true (checked every 1024 robots, so even a huge tick ends promptly).
/// `source` names the scenario's origin.
pub fn run_in_process(
    scenario: &Scenario,
    source: &str,
    threads: usize,
    sink: &mut dyn Sink,
    stop: &AtomicBool,
) -> Result<Summary, RunError> {
    run_in_process_with(scenario, source, threads, sink, stop, &Extras::default())
}

/// What an in-process run does besides its results.
#[derive(Debug, Clone, Default)]
pub struct Extras {
    /// Record into this directory (existing, empty): the world's `world.rec` (its state and
    /// notes, what the live view reads) and, with `true` (a full recording), its commands and
    /// every robot's trace in `robots.rec` (`cellbus::trace`), for `record::write_mcap`.
    pub record: Option<(std::path::PathBuf, bool)>,
    /// Simulated time units per wall second (`--pace`): the run waits for the clock.
    pub pace: Option<f64>,
}

/// `run_in_process` with `extras`.
pub fn run_in_process_with(
    scenario: &Scenario,
    source: &str,
    threads: usize,
    sink: &mut dyn Sink,
    stop: &AtomicBool,
    extras: &Extras,
) -> Result<Summary, RunError> {
    let record = extras.record.as_ref().map(|(dir, _)| dir.as_path());
    refuse_host_faults(scenario)?;
    refuse_external(scenario)?;
    refuse_unknown_policy(scenario)?;
    let scenario::Setup { map, desired, mut world } = scenario.setup()?;
    let gang = gang(threads)?;
    world.set_gang(gang.clone());
    let robots = Robots::new(scenario, &map, &desired, &world)?;
    let sides = (0..scenario.robots).map(|r| robots.side(RobotId(r))).collect::<Result<Vec<_>, _>>()?;
    let mut swarm = LocalSwarm::new(sides, map.len(), stop).with_gang(gang);
    if let Some((dir, true)) = &extras.record {
        let path = dir.join("robots.rec");
        let file = std::fs::File::create_new(&path).map_err(|source| RunError::Record { path: path.clone(), source })?;
        swarm = swarm
            .recording(Box::new(std::io::BufWriter::with_capacity(1 << 20, file)))
            .map_err(|source| RunError::Record { path, source })?;
    }
    let pace = extras.pace.map(|p| (p, std::time::Instant::now(), 0));
    let mut host = InProcess { robots, signalled: false, pace, control_dt: scenario.physics.control_dt(), stop };
    // No deadline binds: every robot answers the moment it is asked.
    let deadlines = Deadlines { connect: std::time::Duration::ZERO, command: std::time::Duration::ZERO, hung_after: 0 };
    let record_commands = matches!(extras.record, Some((_, true)));
    let run = Run { scenario, source, deadlines, profile_dir: None, record_dir: record, record_commands };
    let (summary, _) = driver::run(&run, world, &desired, &mut swarm, sink, stop, &mut host)?;
    if let Some(e) = swarm.record_failed() {
        tracing::warn!(error = %e, "the robots' recording stopped early (a write failed): run.mcap lacks their messages from then on");
    }
    Ok(summary)
}

/// An in-process run builds every robot's policy from this process's registry
/// (`agent::policy`): a policy it does not know is refused before anything is written.
pub fn refuse_unknown_policy(scenario: &Scenario) -> Result<(), RunError> {
    let registry = agent::policy::registry();
    for policy in scenario.policies() {
        if let agent::Policy::Named(name) = &policy
            && !registry.knows(name)
        {
            return Err(RunError::Controller(agent::ControllerError::Policy(agent::policy::PolicyError::Unknown {
                name: name.clone(),
                known: registry.names().join(", "),
            })));
        }
    }
    Ok(())
}

/// An in-process run refuses a scenario whose `[[agent]]` tables name programs: it starts
/// none.
pub fn refuse_external(scenario: &Scenario) -> Result<(), RunError> {
    match scenario.agents.iter().enumerate().find_map(|(i, t)| t.command_line().map(|c| (i, c))) {
        Some((table, program)) => Err(RunError::External { table, program }),
        None => Ok(()),
    }
}

/// An in-process run refuses a scenario with host faults (`host-kill`): it has no hosts.
pub fn refuse_host_faults(scenario: &Scenario) -> Result<(), RunError> {
    match scenario.faults.iter().enumerate().find(|(_, f)| f.kind.hits_host()) {
        Some((index, f)) => Err(RunError::HostFault { index, kind: f.kind.name() }),
        None => Ok(()),
    }
}

/// The threads of one run (None for one: then the caller's thread does everything).
pub(crate) fn gang(threads: usize) -> Result<Option<Arc<gang::Gang>>, RunError> {
    if threads <= 1 {
        return Ok(None);
    }
    let gang = gang::Gang::new(threads, "inproc").map_err(|source| RunError::Threads { threads, source })?;
    Ok(Some(Arc::new(gang)))
}

/// Every core of this machine: the default for a single in-process run.
pub fn all_cores() -> usize {
    std::thread::available_parallelism().map_or(1, std::num::NonZeroUsize::get)
}

#[cfg(test)]
mod tests {
    use super::*;
    use scenario::record::{Row, Status};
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
        run_on(name, robots, set, &[], 1)
    }

    fn run_on(name: &str, robots: u32, set: &[&str], faults: &[&str], threads: usize) -> (Summary, Memory) {
        let overrides = Overrides {
            robots: Some(robots),
            set: set.iter().map(|s| (*s).to_string()).collect(),
            faults: faults.iter().map(|f| (*f).to_string()).collect(),
            ..Overrides::default()
        };
        let r = resolve(Some(name), &overrides).expect("valid scenario");
        let mut sink = Memory::default();
        let summary = run_in_process(&r.scenario, &r.source, threads, &mut sink, &AtomicBool::new(false)).expect("run");
        (summary, sink)
    }

    /// `summary` without its wall-clock figures.
    fn timeless(summary: &Summary) -> Summary {
        let mut s = Summary { wall_s: 0.0, ..summary.clone() };
        s.lost.iter_mut().for_each(|l| l.detected_ms = 0.0);
        s.faults.iter_mut().for_each(|f| f.detection_ms.iter_mut().for_each(|d| *d = d.map(|_| 0.0)));
        s
    }

    #[test]
    fn any_number_of_threads_gives_the_same_bits() {
        // Large enough that the world and the robots split into several chunks per thread,
        // with what reads random streams or the bus out of step: measurement noise, a
        // time-periodic flow, killed robots and dropped bids.
        let set = ["t_end=20", "noise.measurement_std=0.2", "flow.eps=3", "flow.omega=0.4"];
        let faults = ["kill:at=5:fraction=0.1", "drop-bids:at=8:until=12:fraction=0.3:p=0.5"];
        let (one, rows_one) = run_on("ring", 300, &set, &faults, 1);
        for threads in [2, 3] {
            let (many, rows_many) = run_on("ring", 300, &set, &faults, threads);
            assert_eq!(rows_one.rows, rows_many.rows, "{threads} threads");
            assert_eq!(timeless(&one), timeless(&many), "{threads} threads");
        }
        assert!(!one.lost.is_empty(), "the kill must have hit");
        assert!(one.faults.iter().all(|f| f.injected), "{:?}", one.faults);
    }

    #[test]
    fn the_robots_of_an_agent_table_run_its_policy() {
        // Every robot in a table of passive drifters: the passive swarm's rows, bit for bit
        // (meeting the barrier on auction ticks changes nothing in memory).
        let all = ["t_end=40", "agent=[{ fraction = 1.0, policy = \"passive\" }]"];
        let (tabled, tabled_rows) = run("ring", 120, &all);
        let (passive, passive_rows) = run("ring", 120, &["t_end=40", "controller.policy=\"passive\""]);
        assert_eq!(tabled_rows.rows, passive_rows.rows);
        assert_eq!((tabled.effort_mean, passive.effort_mean), (0.0, 0.0));
        // Half of them: the other half runs the auction, on any number of threads alike.
        let half = ["t_end=40", "agent=[{ fraction = 0.5, policy = \"passive\" }]"];
        let (mixed, mixed_rows) = run_on("ring", 120, &half, &[], 1);
        let (mixed2, mixed2_rows) = run_on("ring", 120, &half, &[], 2);
        assert_eq!((timeless(&mixed), &mixed_rows.rows), (timeless(&mixed2), &mixed2_rows.rows));
        let (auction, _) = run("ring", 120, &["t_end=40"]);
        assert!(
            0.0 < mixed.effort_mean && mixed.effort_mean < auction.effort_mean,
            "{} against {}",
            mixed.effort_mean,
            auction.effort_mean
        );
        assert_eq!(mixed.effort_p50, 0.0, "half the robots never actuate");
        let groups: Vec<(Option<usize>, &str, u32)> = mixed.agents.iter().map(|g| (g.table, g.policy.as_str(), g.count)).collect();
        assert_eq!(groups, [(None, "auction", 60), (Some(0), "passive", 60)]);
        assert_eq!(mixed.agents[1].robots[0], [1, 2], "a fraction takes every other robot");
    }

    #[test]
    fn an_in_process_run_refuses_a_table_with_a_program() {
        let r = resolve(None, &Overrides { set: vec!["agent=[{ program = \"my-agent\", ids = [1] }]".into()], ..Overrides::default() })
            .expect("valid scenario");
        let e =
            run_in_process(&r.scenario, &r.source, 1, &mut Memory::default(), &AtomicBool::new(false)).expect_err("refused").to_string();
        assert!(e.contains("agent[0]") && e.contains("my-agent") && e.contains("without --in-process"), "{e}");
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
        let summary = run_in_process(&r.scenario, &r.source, 1, &mut sink, &AtomicBool::new(true)).expect("run");
        assert_eq!(summary.status, Status::Interrupted);
        assert_eq!(summary.ticks, 0);
        assert_eq!(sink.rows.len(), 1);
    }
}
