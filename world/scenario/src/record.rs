//! A run's results, shared by both modes so they write the same files from the same code:
//! `Row` and `Summary` (the records), `Sink` (where they go), `Recorder` (what is recorded
//! when, driven by either run loop) and `RunDir`, the output directory, written as the run
//! goes so a run stopped halfway keeps what it produced:
//! - `scenario.toml`: the fully resolved scenario, seed included, written before the run;
//! - `population.csv`: one row per record interval, flushed row by row;
//! - `summary.json`: rewritten atomically at checkpoints (status `running`) and at the end;
//! - `snapshots.csv`: every robot's position and controller mode every `snapshot_every_s`
//!   (for the swarm pictures and the animation), appended as the run goes;
//! - `positions_final.csv`: every robot's final position, exact to the bit.

use std::fs::{self, File};
use std::io::{self, BufWriter, Write};
use std::path::{Path, PathBuf};
use std::time::Instant;

use protocol::Schedule;
use protocol::{Mode, Order, RobotId};
use serde::{Deserialize, Serialize};

use crate::scenario::Scenario;
use world::metrics::{Population, RegimeCounts, RegimeMetrics, RunMetrics, Transition, effort_stats, transitions};
use world::world::{Quarantine, RobotStatus, World};

/// One row of `population.csv`.
#[derive(Debug, Clone, PartialEq)]
pub struct Row {
    pub tick: u64,
    pub t: f64,
    pub rmse: f64,
    pub effort_mean: f64,
    /// Robots whose command over the control period just ended was LEAVE (so the row at
    /// tick k counts the modes chosen at tick k - 1).
    pub leaving: u32,
    pub population: Population,
}

/// How a run ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Status {
    /// Still going: a checkpoint written during the run.
    Running,
    Completed,
    /// Stopped early by SIGINT or SIGTERM; everything up to then is kept.
    Interrupted,
    /// The run broke off (the world process died or hung); written by the harness, with
    /// `ended` saying why. Everything up to the last checkpoint is kept.
    Failed,
}

/// `summary.json`. Both modes write the same one for the same scenario and seed; only
/// `wall_s` differs between runs.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Summary {
    pub scenario: String,
    pub source: String,
    pub seed: u64,
    pub robots: u32,
    pub status: Status,
    pub t_end: f64,
    /// Simulated time reached (t_end unless interrupted).
    pub t_reached: f64,
    pub ticks: u64,
    /// RMSE at the last tick.
    #[serde(deserialize_with = "nan_if_null")]
    pub rmse_final: f64,
    /// Mean RMSE over the control ticks of the last 10% of the run (null if not reached).
    #[serde(deserialize_with = "nan_if_null")]
    pub rmse_mean: f64,
    /// Control effort per robot, the integral of |u| dt: mean, median and 90th percentile.
    #[serde(deserialize_with = "nan_if_null")]
    pub effort_mean: f64,
    #[serde(deserialize_with = "nan_if_null")]
    pub effort_p50: f64,
    #[serde(deserialize_with = "nan_if_null")]
    pub effort_p90: f64,
    pub population_final: Vec<u32>,
    pub outside_final: u32,
    pub desired: Vec<u32>,
    pub transitions: Vec<Transition>,
    /// Robot-time and moves split by each cell's auction regime, for the switched macroscopic
    /// model (`RegimeMetrics` says which auction sets the regime of which step). Null for a
    /// run without auctions (passive, baseline): no regimes there, the constant-rate model is
    /// the whole story. `default` reads summaries written before this field existed.
    #[serde(default)]
    pub regimes: Option<RegimeCounts>,
    pub quarantined: Vec<Quarantine>,
    /// Robots whose process was found dead during the run (multi-process runs only); each
    /// vehicle drifts with u = 0 from its tick on. Absent in older summaries.
    #[serde(default)]
    pub lost: Vec<Lost>,
    /// Which program and policy each robot ran: the robots no `[[agent]]` table names (the
    /// built-in controller with `[controller]`), then each table's (`scenario::agents`).
    /// Absent in older summaries.
    #[serde(default)]
    pub agents: Vec<crate::agents::AgentGroup>,
    /// The faults injected (`[[fault]]`), each with what it did; absent in older summaries.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub faults: Vec<FaultReport>,
    /// Why a run that did not complete ended (written by the harness); absent otherwise.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub ended: Option<String>,
    /// Wall-clock seconds of the simulation loop (the only field that varies between
    /// identical runs).
    pub wall_s: f64,
}

/// JSON has no NaN: serde_json writes it as null, and this reads null back as NaN.
fn nan_if_null<'de, D: serde::Deserializer<'de>>(d: D) -> Result<f64, D::Error> {
    Ok(Option::<f64>::deserialize(d)?.unwrap_or(f64::NAN))
}

/// A robot whose process died (or vanished) during a multi-process run.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Lost {
    pub robot: u32,
    /// The tick in which the world found it gone; it got u = 0 from this tick on.
    pub tick: u64,
    pub t: f64,
    /// Wall time from the start of that tick's exchange to the finding, in ms.
    pub detected_ms: f64,
    /// The tick in which a new process for the robot (a restart) said hello; it is answered
    /// from the next tick on. Null if it never came back.
    #[serde(default)]
    pub rejoined_tick: Option<u64>,
    /// Why the world gave up on it, where that was not its process's death: it was not taken
    /// into the run (another protocol version; its program did not start or ended before
    /// it said hello) or it hung. Absent for a process found dead.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub reason: Option<String>,
}

/// One fault of the schedule, as it happened.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct FaultReport {
    pub kind: crate::fault::FaultKind,
    /// The scheduled time, and the tick it happened before.
    pub at: f64,
    pub tick: u64,
    /// The robots it hit.
    pub robots: Vec<u32>,
    /// Whether it was carried out (false: the harness did not confirm it in time, or an
    /// in-process run, which cannot stall a process, skipped it).
    pub injected: bool,
    /// Per robot (kill, exit): wall ms from the injection to the world finding the process
    /// gone; null if it was not found gone.
    pub detection_ms: Vec<Option<f64>>,
    /// Per robot: ticks it missed (no command by the deadline) from the fault on.
    pub misses: Vec<u64>,
    pub recovery: Recovery,
}

/// How the swarm's RMSE took a fault, over the whole population and over the live robots
/// only (scored against the desired counts scaled to their number).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Recovery {
    /// Mean RMSE over the T_a (or 10 time units without auctions) before the fault.
    #[serde(deserialize_with = "nan_if_null")]
    pub rmse_before: f64,
    /// The highest RMSE after it.
    #[serde(deserialize_with = "nan_if_null")]
    pub rmse_peak: f64,
    /// Time units from the fault until the RMSE, after its peak, is back within 10% of
    /// `rmse_before`; null: not recovered (yet).
    pub recovered_after: Option<f64>,
    #[serde(deserialize_with = "nan_if_null")]
    pub live_rmse_before: f64,
    #[serde(deserialize_with = "nan_if_null")]
    pub live_rmse_peak: f64,
    pub live_recovered_after: Option<f64>,
}

/// The recovery of a fault at tick `at` from per-tick RMSEs (index = tick).
fn recovery(rmse: &[f64], at: u64, window: u64, dt: f64) -> (f64, f64, Option<f64>) {
    let at = (at as usize).min(rmse.len());
    let from = at.saturating_sub(window.max(1) as usize);
    let before_slice = &rmse[from..at.max(from + 1).min(rmse.len())];
    let before = if before_slice.is_empty() { f64::NAN } else { before_slice.iter().sum::<f64>() / before_slice.len() as f64 };
    let after = &rmse[at.min(rmse.len())..];
    let (peak_at, peak) =
        after.iter().copied().enumerate().fold((0, f64::NAN), |(i, p), (j, v)| if p.is_nan() || v > p { (j, v) } else { (i, p) });
    let back = after.iter().enumerate().skip(peak_at).find(|(_, v)| **v <= before * 1.1).map(|(k, _)| k as f64 * dt);
    (before, peak, back)
}

/// A checkpoint summary is written at least this often (besides every tenth of the run).
const CHECKPOINT_WALL: std::time::Duration = std::time::Duration::from_secs(2);

/// Where a run's results go as they are produced.
pub trait Sink {
    /// A row of the population record.
    fn row(&mut self, row: &Row) -> io::Result<()>;
    /// Every robot's position and the mode of its last command (`None`: no command yet, or
    /// it missed the tick), at time `t`.
    fn snapshot(&mut self, _t: f64, _world: &World, _commands: &[Option<Order>]) -> io::Result<()> {
        Ok(())
    }
    /// A summary of the run so far (status `running`), written now and then.
    fn checkpoint(&mut self, summary: &Summary) -> io::Result<()>;
    /// The final summary and the world's final state.
    fn finish(&mut self, summary: &Summary, world: &World) -> io::Result<()>;
}

/// A sink that keeps nothing, for benchmarks.
#[derive(Debug, Default)]
pub struct NullSink;

impl Sink for NullSink {
    fn row(&mut self, _: &Row) -> io::Result<()> {
        Ok(())
    }
    fn checkpoint(&mut self, _: &Summary) -> io::Result<()> {
        Ok(())
    }
    fn finish(&mut self, _: &Summary, _: &World) -> io::Result<()> {
        Ok(())
    }
}

/// What is recorded when: a row at tick 0, every `record_every_s` and at the last tick; a
/// snapshot at tick 0, every `snapshot_every_s` and at the last tick; a checkpoint summary every
/// tenth of the run; the final summary, with the run's moves and, for a run with auctions, its
/// robot-time and moves per regime (`RegimeMetrics`, observed after every tick from the world
/// alone). A run loop calls `start`, then `tick` after every `World::advance`, then `finish`;
/// both modes use this one recorder, which is what makes their files identical.
pub struct Recorder<'s> {
    sink: &'s mut dyn Sink,
    scenario: String,
    source: String,
    seed: u64,
    robots: u32,
    t_end: f64,
    ticks: u64,
    record_every: u64,
    /// 0: no snapshots.
    snapshot_every: u64,
    checkpoint_every: u64,
    /// When the last checkpoint was written: one is also due after `CHECKPOINT_WALL`.
    last_checkpoint: Instant,
    metrics: RunMetrics,
    lost: Vec<Lost>,
    /// Per robot: lost and not back (the live RMSE leaves these out).
    gone: Vec<bool>,
    faults: Vec<FaultReport>,
    /// Per robot, its misses when each fault happened (to count misses from then on).
    misses_at_fault: Vec<Vec<u64>>,
    /// Misses per robot so far (multi-process runs; zeros in-process).
    misses: Vec<u64>,
    /// RMSE at every tick, of all robots and of the live ones.
    rmse_by_tick: Vec<f64>,
    live_rmse_by_tick: Vec<f64>,
    /// Ticks before a fault that make its "before" level.
    fault_window: u64,
    control_dt: f64,
    /// Regimes of a run with auctions.
    regimes: Option<RegimeMetrics>,
    pop: Population,
    leaving: u32,
    /// Which program and policy each robot runs.
    agents: Vec<crate::agents::AgentGroup>,
    started: Instant,
}

impl std::fmt::Debug for Recorder<'_> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Recorder").field("scenario", &self.scenario).field("ticks", &self.ticks).finish_non_exhaustive()
    }
}

impl<'s> Recorder<'s> {
    /// Observe the initial state and write its row. `desired` is N-bar per cell; `schedule`
    /// is the run's auction schedule (`ControllerConfig::auction_schedule`), None without
    /// auctions.
    pub fn start(
        scenario: &Scenario,
        source: &str,
        desired: Vec<u32>,
        schedule: Option<Schedule>,
        world: &World,
        sink: &'s mut dyn Sink,
    ) -> io::Result<Recorder<'s>> {
        let ticks = scenario.ticks();
        let mut metrics = RunMetrics::new(desired, ticks);
        let pop = metrics.observe(world);
        let regimes = schedule.map(|s| RegimeMetrics::new(s, metrics.desired().to_vec(), world, &pop));
        let mut rec = Recorder {
            sink,
            scenario: scenario.name.clone(),
            source: source.to_string(),
            seed: scenario.seed,
            robots: scenario.robots,
            t_end: scenario.t_end,
            ticks,
            record_every: scenario.record_every_ticks(),
            snapshot_every: scenario.snapshot_every_ticks(),
            checkpoint_every: (ticks / 10).max(1),
            last_checkpoint: Instant::now(),
            lost: Vec::new(),
            gone: vec![false; scenario.robots as usize],
            faults: Vec::new(),
            misses_at_fault: Vec::new(),
            misses: vec![0; scenario.robots as usize],
            rmse_by_tick: vec![metrics.rmse],
            live_rmse_by_tick: vec![metrics.rmse],
            fault_window: schedule.map_or_else(|| (10.0 / scenario.physics.control_dt()).round() as u64, |s| s.ticks_per_auction),
            control_dt: scenario.physics.control_dt(),
            metrics,
            regimes,
            pop,
            leaving: 0,
            agents: {
                // The scenario was validated, so its tables do not overlap.
                let of = scenario.agent_of(world.cells()).unwrap_or_else(|_| vec![None; scenario.robots as usize]);
                crate::agents::groups(&scenario.agents, &scenario.controller, &of)
            },
            started: Instant::now(),
        };
        rec.write_row(world)?;
        if rec.snapshot_every > 0 {
            rec.sink.snapshot(world.time(), world, &vec![None; world.robots()])?;
        }
        // A summary exists from the start, so a run that breaks off early still has one.
        let summary = rec.summary(world, Status::Running);
        rec.sink.checkpoint(&summary)?;
        Ok(rec)
    }

    /// Note a robot found dead; it is in the summary from now on. `since_fault_ms` is the
    /// fault that ended it, if one did, and the wall ms from that fault to the finding.
    pub fn lost(&mut self, lost: Lost, since_fault_ms: Option<(usize, f64)>) {
        if let Some(reason) = &lost.reason {
            tracing::debug!(robot = lost.robot, tick = lost.tick, reason, "robot lost");
        } else if since_fault_ms.is_some() {
            tracing::info!(robot = lost.robot, tick = lost.tick, "robot ended by a fault: its vehicle drifts with u = 0 from now on");
        } else {
            tracing::warn!(
                robot = lost.robot,
                tick = lost.tick,
                detected_ms = lost.detected_ms,
                "robot process gone: its vehicle drifts with u = 0 from now on"
            );
        }
        if let Some((f, ms)) = since_fault_ms
            && let Some(report) = self.faults.get_mut(f)
            && let Some(k) = report.robots.iter().position(|&r| r == lost.robot)
        {
            report.detection_ms[k] = Some(ms);
        }
        if let Some(g) = self.gone.get_mut(lost.robot as usize) {
            *g = true;
        }
        self.lost.push(lost);
    }

    /// Note that a lost robot is back (a new process for it).
    pub fn rejoined(&mut self, robot: RobotId, tick: u64) {
        tracing::info!(robot = robot.0, tick, "robot back: a new process for it said hello");
        if let Some(g) = self.gone.get_mut(robot.index()) {
            *g = false;
        }
        if let Some(l) = self.lost.iter_mut().rev().find(|l| l.robot == robot.0 && l.rejoined_tick.is_none()) {
            l.rejoined_tick = Some(tick);
        }
    }

    /// Note a fault of the schedule as it happens (or is skipped: `injected` false).
    pub fn fault(&mut self, fault: &crate::fault::Fault, tick: u64, robots: &[RobotId], injected: bool) {
        let robots: Vec<u32> = robots.iter().map(|r| r.0).collect();
        self.misses_at_fault.push(robots.iter().map(|&r| self.misses.get(r as usize).copied().unwrap_or(0)).collect());
        let nan = f64::NAN;
        self.faults.push(FaultReport {
            kind: fault.kind,
            at: fault.at,
            tick,
            detection_ms: vec![None; robots.len()],
            misses: vec![0; robots.len()],
            robots,
            injected,
            recovery: Recovery {
                rmse_before: nan,
                rmse_peak: nan,
                recovered_after: None,
                live_rmse_before: nan,
                live_rmse_peak: nan,
                live_recovered_after: None,
            },
        });
    }

    /// The misses per robot so far (multi-process runs).
    pub fn set_misses(&mut self, misses: &[u64]) {
        self.misses.clear();
        self.misses.extend_from_slice(misses);
    }

    /// The faults with their misses and recovery as of now.
    fn fault_reports(&self) -> Vec<FaultReport> {
        let mut reports = self.faults.clone();
        for (report, at_fault) in reports.iter_mut().zip(&self.misses_at_fault) {
            for (k, &r) in report.robots.iter().enumerate() {
                report.misses[k] = self.misses.get(r as usize).copied().unwrap_or(0).saturating_sub(at_fault[k]);
            }
            let (before, peak, back) = recovery(&self.rmse_by_tick, report.tick, self.fault_window, self.control_dt);
            let (live_before, live_peak, live_back) = recovery(&self.live_rmse_by_tick, report.tick, self.fault_window, self.control_dt);
            report.recovery = Recovery {
                rmse_before: before,
                rmse_peak: peak,
                recovered_after: back,
                live_rmse_before: live_before,
                live_rmse_peak: live_peak,
                live_recovered_after: live_back,
            };
        }
        reports
    }

    /// The faults and the lost robots noted so far, in the order they happened.
    pub fn events(&self) -> (&[FaultReport], &[Lost]) {
        (&self.faults, &self.lost)
    }

    /// Number of control ticks the run is to have.
    pub fn ticks(&self) -> u64 {
        self.ticks
    }

    /// RMSE at the last observed tick.
    pub fn rmse(&self) -> f64 {
        self.metrics.rmse
    }

    /// Record the world after a control period with these commands, robot by robot (`None`
    /// for a robot that sent no command).
    pub fn tick(&mut self, world: &World, commands: &[Option<Order>]) -> io::Result<()> {
        self.leaving = commands.iter().filter(|c| c.is_some_and(|c| c.mode == Mode::Leave)).count() as u32;
        let before = std::mem::replace(&mut self.pop, self.metrics.observe(world));
        if let Some(r) = &mut self.regimes {
            r.observe(&before, &self.pop, world);
        }
        self.rmse_by_tick.push(self.metrics.rmse);
        let live = if self.gone.contains(&true) { self.live_rmse(world) } else { self.metrics.rmse };
        self.live_rmse_by_tick.push(live);
        let tick = world.tick();
        if tick.is_multiple_of(self.record_every) || tick == self.ticks {
            self.write_row(world)?;
        }
        if self.snapshot_every > 0 && (tick.is_multiple_of(self.snapshot_every) || tick == self.ticks) {
            self.sink.snapshot(world.time(), world, commands)?;
        }
        let due = tick.is_multiple_of(self.checkpoint_every) || self.last_checkpoint.elapsed() >= CHECKPOINT_WALL;
        if due && tick < self.ticks {
            self.last_checkpoint = Instant::now();
            let summary = self.summary(world, Status::Running);
            self.sink.checkpoint(&summary)?;
        }
        Ok(())
    }

    /// Write the final row (if the run stopped between rows) and the final summary.
    pub fn finish(mut self, world: &World, status: Status) -> io::Result<Summary> {
        if status == Status::Interrupted && !world.tick().is_multiple_of(self.record_every) {
            self.write_row(world)?;
        }
        let summary = self.summary(world, status);
        self.sink.finish(&summary, world)?;
        Ok(summary)
    }

    fn write_row(&mut self, world: &World) -> io::Result<()> {
        let row = Row {
            tick: world.tick(),
            t: world.time(),
            rmse: self.metrics.rmse,
            effort_mean: effort_stats(world).0,
            leaving: self.leaving,
            population: self.pop.clone(),
        };
        self.sink.row(&row)
    }

    /// The RMSE of the live robots (not lost) against the desired counts scaled to them.
    fn live_rmse(&self, world: &World) -> f64 {
        let mut per_cell = vec![0u32; self.pop.per_cell.len()];
        let mut live = 0u32;
        for (i, v) in world.state().vehicles.iter().enumerate() {
            if self.gone.get(i).copied().unwrap_or(false) || !matches!(v.status, RobotStatus::Live) {
                continue;
            }
            live += 1;
            if let Some(c) = v.cell {
                per_cell[c.index()] += 1;
            }
        }
        match cellmap::scale_counts(self.metrics.desired(), live) {
            Ok(desired) => world::metrics::rmse(&per_cell, &desired),
            Err(_) => f64::NAN,
        }
    }

    fn summary(&self, world: &World, status: Status) -> Summary {
        let (effort_mean, effort_p50, effort_p90) = effort_stats(world);
        Summary {
            scenario: self.scenario.clone(),
            source: self.source.clone(),
            seed: self.seed,
            robots: self.robots,
            status,
            t_end: self.t_end,
            t_reached: world.time(),
            ticks: world.tick(),
            rmse_final: self.metrics.rmse,
            rmse_mean: self.metrics.rmse_tail_mean(),
            effort_mean,
            effort_p50,
            effort_p90,
            population_final: self.pop.per_cell.clone(),
            outside_final: self.pop.outside,
            desired: self.metrics.desired().to_vec(),
            transitions: transitions(world),
            regimes: self.regimes.as_ref().map(RegimeMetrics::counts),
            quarantined: world.state().quarantines.clone(),
            lost: self.lost.clone(),
            agents: self.agents.clone(),
            faults: self.fault_reports(),
            ended: None,
            wall_s: self.started.elapsed().as_secs_f64(),
        }
    }
}

/// Report a quarantine on stderr (it is also in `summary.json`).
pub fn log_quarantine(q: &Quarantine) {
    tracing::warn!(robot = q.robot.0, tick = q.tick, reason = ?q.reason, "robot quarantined: a non-finite value stopped its integration");
}

/// The files of one run.
#[derive(Debug)]
pub struct RunDir {
    dir: PathBuf,
    population: BufWriter<File>,
    snapshots: Option<BufWriter<File>>,
}

/// Why an output directory could not be prepared.
#[derive(Debug, thiserror::Error)]
pub enum OutputError {
    /// The directory exists and is not empty.
    #[error("output directory `{0}` is not empty (it may hold an earlier run); choose another --out or remove it")]
    Occupied(PathBuf),
    /// The directory or a file in it could not be created.
    #[error("cannot create `{path}`")]
    Create { path: PathBuf, source: io::Error },
}

impl RunDir {
    /// Create `dir` (and its parents) and write `scenario.toml` and the CSV header.
    pub fn create(dir: &Path, scenario: &Scenario, cells: usize) -> Result<RunDir, OutputError> {
        let create = |path: &Path, source| OutputError::Create { path: path.to_path_buf(), source };
        // Never write into a directory that holds anything: it may be an earlier run's
        // results, complete or cut short.
        if dir.exists() {
            let mut entries = fs::read_dir(dir).map_err(|e| create(dir, e))?;
            if entries.next().is_some() {
                return Err(OutputError::Occupied(dir.to_path_buf()));
            }
        }
        fs::create_dir_all(dir).map_err(|e| create(dir, e))?;
        let toml_path = dir.join("scenario.toml");
        fs::write(&toml_path, scenario.to_toml()).map_err(|e| create(&toml_path, e))?;
        let csv_path = dir.join("population.csv");
        let file = File::create(&csv_path).map_err(|e| create(&csv_path, e))?;
        let mut population = BufWriter::new(file);
        let mut header = String::from("t,tick,rmse,effort_mean,leaving,outside,quarantined");
        for c in 0..cells {
            header.push_str(&format!(",cell_{c}"));
        }
        writeln!(population, "{header}").map_err(|e| create(&csv_path, e))?;
        let snapshots = if scenario.snapshot_every_ticks() > 0 {
            let path = dir.join("snapshots.csv");
            let mut file = BufWriter::new(File::create(&path).map_err(|e| create(&path, e))?);
            writeln!(file, "t,robot,x,y,mode").map_err(|e| create(&path, e))?;
            Some(file)
        } else {
            None
        };
        Ok(RunDir { dir: dir.to_path_buf(), population, snapshots })
    }

    pub fn path(&self) -> &Path {
        &self.dir
    }

    fn write_summary(&self, summary: &Summary) -> io::Result<()> {
        let json = serde_json::to_string_pretty(summary).map_err(io::Error::other)?;
        write_atomically(&self.dir.join("summary.json"), json.as_bytes())
    }
}

impl Sink for RunDir {
    fn row(&mut self, row: &Row) -> io::Result<()> {
        let p = &row.population;
        // The time is printed rounded to 1e-9 (3 * 0.1 reads 0.3); the tick is exact.
        let t = (row.t * 1e9).round() / 1e9;
        let mut line = format!("{},{},{},{},{},{},{}", t, row.tick, row.rmse, row.effort_mean, row.leaving, p.outside, p.quarantined);
        for n in &p.per_cell {
            line.push_str(&format!(",{n}"));
        }
        writeln!(self.population, "{line}")?;
        self.population.flush()
    }

    fn snapshot(&mut self, t: f64, world: &World, commands: &[Option<Order>]) -> io::Result<()> {
        let Some(out) = self.snapshots.as_mut() else { return Ok(()) };
        let t = (t * 1e9).round() / 1e9;
        for (i, v) in world.state().vehicles.iter().enumerate() {
            let mode = match v.status {
                RobotStatus::Quarantined { .. } => "quarantined",
                RobotStatus::Live => commands.get(i).copied().flatten().map_or("none", |o| o.mode.name()),
            };
            writeln!(out, "{t},{i},{},{},{mode}", v.pos[0], v.pos[1])?;
        }
        out.flush()
    }

    fn checkpoint(&mut self, summary: &Summary) -> io::Result<()> {
        self.write_summary(summary)
    }

    fn finish(&mut self, summary: &Summary, world: &World) -> io::Result<()> {
        self.population.flush()?;
        let mut csv = String::from("robot,x,y,cell,status\n");
        for (i, v) in world.state().vehicles.iter().enumerate() {
            let cell = v.cell.map_or(String::new(), |c| c.to_string());
            let status = match v.status {
                RobotStatus::Live => "live",
                RobotStatus::Quarantined { .. } => "quarantined",
            };
            // `{}` prints the shortest decimal that reads back to the same f64, bit for bit.
            csv.push_str(&format!("{i},{},{},{cell},{status}\n", v.pos[0], v.pos[1]));
        }
        write_atomically(&self.dir.join("positions_final.csv"), csv.as_bytes())?;
        self.write_summary(summary)
    }
}

/// Write via a temporary file and a rename, so a reader (or a crash) never sees half a file.
fn write_atomically(path: &Path, bytes: &[u8]) -> io::Result<()> {
    let tmp = path.with_extension("tmp");
    fs::write(&tmp, bytes)?;
    fs::rename(&tmp, path)
}

/// `runs/<name>-<UTC timestamp>`, with a numeric suffix if that exists already.
pub fn default_dir(name: &str) -> PathBuf {
    let secs = std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH).map_or(0, |d| d.as_secs());
    let base = format!("{name}-{}", utc_stamp(secs));
    let mut dir = Path::new("runs").join(&base);
    let mut k = 2;
    while dir.exists() {
        dir = Path::new("runs").join(format!("{base}-{k}"));
        k += 1;
    }
    dir
}

/// `YYYYMMDD-HHMMSS` in UTC for Unix time `secs` (civil-from-days, proleptic Gregorian).
fn utc_stamp(secs: u64) -> String {
    let days = (secs / 86_400) as i64;
    let rem = secs % 86_400;
    let z = days + 719_468;
    let era = z.div_euclid(146_097);
    let doe = z - era * 146_097;
    let yoe = (doe - doe / 1_460 + doe / 36_524 - doe / 146_096) / 365;
    let doy = doe - (365 * yoe + yoe / 4 - yoe / 100);
    let mp = (5 * doy + 2) / 153;
    let day = doy - (153 * mp + 2) / 5 + 1;
    let month = if mp < 10 { mp + 3 } else { mp - 9 };
    let year = yoe + era * 400 + i64::from(month <= 2);
    format!("{year:04}{month:02}{day:02}-{:02}{:02}{:02}", rem / 3600, rem % 3600 / 60, rem % 60)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_summary_written_before_regimes_were_recorded_still_reads() {
        let summary = Summary {
            scenario: "ring".into(),
            source: "built-in ring".into(),
            seed: 1,
            robots: 2,
            status: Status::Completed,
            t_end: 1.0,
            t_reached: 1.0,
            ticks: 10,
            rmse_final: 0.5,
            rmse_mean: f64::NAN,
            effort_mean: 0.0,
            effort_p50: 0.0,
            effort_p90: 0.0,
            population_final: vec![1, 1],
            outside_final: 0,
            desired: vec![1, 1],
            transitions: Vec::new(),
            regimes: None,
            quarantined: Vec::new(),
            lost: Vec::new(),
            agents: Vec::new(),
            faults: Vec::new(),
            ended: None,
            wall_s: 0.0,
        };
        let mut json = serde_json::to_value(&summary).expect("serialises");
        json.as_object_mut().expect("object").remove("regimes");
        let back: Summary = serde_json::from_value(json).expect("reads without `regimes`");
        assert_eq!((back.regimes, back.rmse_final, back.rmse_mean.is_nan()), (None, 0.5, true));
    }

    #[test]
    fn utc_stamps_match_known_dates() {
        assert_eq!(utc_stamp(0), "19700101-000000");
        assert_eq!(utc_stamp(951_782_400), "20000229-000000");
        assert_eq!(utc_stamp(1_797_244_289), "20261214-103129");
    }
}
