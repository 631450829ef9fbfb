//! The one world driver: the world's half of the tick protocol over any transport
//! (`cellbus::protocol::WorldTransport`), the same loop for the robots in their own processes
//! (iceoryx2) and for the in-process run (N robot sides in memory).
//!
//! Per control tick: play the faults due; answer every robot's held request with its own
//! sample (or `Idle` for a quarantined robot) and wake them; on auction ticks wait until every
//! robot is `Ready` and answer `Go` (the cell bus's barrier); wait, up to the deadline, for
//! every robot's command; integrate; record. A robot that misses the deadline gets u = 0 for
//! that tick and is counted as a miss. At the end every robot is told `Stop`.

use std::io::Write as _;
use std::path::Path;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use cellbus::Schedule;
use cellbus::ipc::{RunNamespace, WorldLink};
use cellbus::procstat::ProcStats;
use cellbus::protocol::{HostFault, PROTOCOL_VERSION, ToRobot, ToWorld, TransportError, WorldTransport};
use cellbus::{Order, RobotId};

use scenario::Scenario;
use scenario::fault::{Fault, FaultKind};
use scenario::record::{Lost, Recorder, RunDir, Sink, Status, Summary, log_quarantine};
use world::World;

use crate::control::{Ended, Report};

/// How long the world waits.
#[derive(Debug, Clone, Copy)]
pub struct Deadlines {
    /// For every robot's hello, from the moment the services exist.
    pub connect: Duration,
    /// For every robot's command (and readiness) in a tick.
    pub command: Duration,
    /// Command deadlines a robot may miss in a row, sending nothing at all (not even a late
    /// command), before it counts as hung and the host is told to end it; 0: never.
    pub hung_after: u32,
}

/// What runs the world besides its transport: who hears its reports and carries out its
/// process faults (the harness, for a world process; the in-process run for itself).
pub trait Host<T> {
    /// Say how the run goes.
    fn report(&mut self, report: Report);
    /// Called at least every 50 ms while the world waits for the robots, and after every
    /// tick: the world process says `Heartbeat` from here when it has been silent for
    /// `control::HEARTBEAT_EVERY`.
    fn waiting(&mut self) {}
    /// Carry out a process fault now; the robots it hit (those of `injection.robots` still
    /// running), or None if it was not carried out (then it is reported as not injected).
    fn inject(&mut self, transport: &mut T, injection: &Injection) -> Option<Vec<RobotId>>;
    /// Whether the run ends after this tick (a fault that stands for a signal, in-process).
    fn ends_after_tick(&mut self) -> bool {
        false
    }
    /// While the robots connect: those that will not (their program did not start, or their
    /// process ended before it said hello), each with why. Called at least every 100 ms.
    fn absent(&mut self) -> Vec<(RobotId, String)> {
        Vec::new()
    }
}

/// A fault of the schedule to carry out now, before tick `tick`: the world waits for
/// `Host::inject` to return.
#[derive(Debug)]
pub struct Injection<'a> {
    pub index: usize,
    pub fault: &'a scenario::fault::Fault,
    pub tick: u64,
    pub robots: &'a [RobotId],
}

/// Why a run of the world failed.
#[derive(Debug, thiserror::Error)]
pub enum SwarmError {
    #[error(transparent)]
    Setup(#[from] scenario::SetupError),
    #[error("T_a or T_c do not fit the control period")]
    Schedule(#[from] cellbus::ScheduleError),
    #[error(transparent)]
    Output(#[from] scenario::record::OutputError),
    #[error("the robot transport failed")]
    Transport(#[source] TransportError),
    #[error("{missing} of {robots} robots never connected within {waited_ms} ms (first missing: {first:?})")]
    NotConnected { missing: usize, robots: usize, waited_ms: u64, first: Vec<u32> },
    /// No robot was taken into the run (each said another protocol version, or none started).
    #[error(
        "no robot of the {robots} was taken into the run; robot {robot}: {why} (an agent program of another build speaks another version: build both from the same source, cargo build --workspace --bins)"
    )]
    NoneTaken { robots: usize, robot: u32, why: String },
    #[error("cannot write results")]
    Io(#[from] std::io::Error),
}

impl From<TransportError> for SwarmError {
    fn from(e: TransportError) -> SwarmError {
        SwarmError::Transport(e)
    }
}

/// Per-run figures about the transport, not the science (they are not in `summary.json`,
/// which must equal the in-process run's).
#[derive(Debug, Clone, Default)]
pub struct LinkStats {
    /// Robot-ticks in which a robot's command (or readiness) missed the deadline.
    pub misses: u64,
    /// Wall time of each control tick's exchange with the robots (first sample sent to last
    /// command received), in microseconds.
    pub tick_us: Vec<u32>,
    /// The hops the world sees, as histograms (`latency.json`).
    pub hops: cellbus::latency::WorldHops,
}

impl LinkStats {
    /// The `q`-quantile (0..=1) of the tick times, in ms (nearest rank); 0 with no ticks.
    pub fn tick_ms(&self, q: f64) -> f64 {
        if self.tick_us.is_empty() {
            return 0.0;
        }
        let mut ms: Vec<f64> = self.tick_us.iter().map(|&us| f64::from(us) / 1000.0).collect();
        ms.sort_unstable_by(f64::total_cmp);
        world::metrics::percentile(&ms, q)
    }
}

/// A run of the world: the scenario, where it came from, and what the driver writes beyond
/// the results.
#[derive(Debug, Clone, Copy)]
pub struct Run<'a> {
    pub scenario: &'a Scenario,
    pub source: &'a str,
    pub deadlines: Deadlines,
    /// Where a process run writes `timeline.csv` and `latency.json` (None in-process, where
    /// a tick has no transport to time).
    pub profile_dir: Option<&'a Path>,
    /// Where the world writes its half of the run's recording (`tap`), when recording, and
    /// whether with every tick's commands (a full recording) or only its states and notes
    /// (for the live view).
    pub record_dir: Option<&'a Path>,
    pub record_commands: bool,
}

/// Run the world of `run` over `transport`, writing results to `sink`; `host` hears how it
/// goes and carries out process faults. Stops early, keeping what it has, when `stop` is set.
pub fn run<T: WorldTransport, H: Host<T>>(
    run: &Run<'_>,
    mut world: World,
    desired: &[u32],
    transport: &mut T,
    sink: &mut dyn Sink,
    stop: &AtomicBool,
    host: &mut H,
) -> Result<(Summary, LinkStats), SwarmError> {
    let scenario = run.scenario;
    let control_dt = scenario.physics.control_dt();
    let schedule = scenario.auction_schedule()?;
    let n = scenario.robots as usize;

    let started = Instant::now();
    let mut waiting = vec![true; n];
    let mut versions = vec![None; n];
    let hello = |_: RobotId, m: Option<&ToWorld>| match m {
        Some(ToWorld::Hello { version, .. }) => Some(*version),
        _ => None,
    };
    // Robots not taken into the run, and why: they drift with u = 0 from the start.
    let mut refused: Vec<Option<String>> = vec![None; n];
    let connect_by = started + run.deadlines.connect;
    let mut missing = n;
    loop {
        // In slices, so robots the host finds absent stop being awaited.
        let slice = (Instant::now() + Duration::from_millis(100)).min(connect_by);
        missing = transport.collect(&mut waiting, missing, slice, stop, &mut || host.waiting(), &mut versions, hello)?;
        for (robot, why) in host.absent() {
            if let Some(w) = waiting.get_mut(robot.index()).filter(|w| **w) {
                *w = false;
                missing -= 1;
                refused[robot.index()] = Some(why);
            }
        }
        if missing == 0 || Instant::now() >= connect_by {
            break;
        }
    }
    for (r, v) in versions.iter().enumerate() {
        if let Some(theirs) = v.filter(|&v| v != PROTOCOL_VERSION) {
            refused[r] = Some(format!("it speaks protocol version {theirs}, and this world speaks {PROTOCOL_VERSION}"));
        }
    }
    if refused.iter().all(Option::is_some) && n > 0 {
        let (robot, why) = refused.iter().enumerate().find_map(|(r, w)| w.as_ref().map(|w| (r as u32, w.clone()))).unwrap_or_default();
        return Err(SwarmError::NoneTaken { robots: n, robot, why });
    }
    if missing > 0 {
        let first = waiting.iter().enumerate().filter(|(_, w)| **w).map(|(i, _)| i as u32).take(10).collect();
        return Err(SwarmError::NotConnected { missing, robots: n, waited_ms: started.elapsed().as_millis() as u64, first });
    }
    host.report(Report::Connected { ms: started.elapsed().as_millis() as u64 });

    let ticks = scenario.ticks();
    let _span = tracing::info_span!("world", scenario = %scenario.name, seed = scenario.seed, robots = scenario.robots).entered();
    tracing::info!(ticks, control_dt, "the run starts");
    let mut rec = Recorder::start(scenario, run.source, desired.to_vec(), schedule, &world, sink)?;
    let mut tap = run
        .record_dir
        .map(|dir| crate::tap::WorldTap::create(dir, scenario.record_every_ticks(), ticks, run.record_commands))
        .transpose()?;
    let mut noted = crate::tap::Noted::default();
    if let Some(t) = tap.as_mut() {
        t.state(&world, &vec![None; n], rec.rmse(), true);
    }
    let mut stats = LinkStats::default();
    // Each robot's command of this tick, None for a robot that sent none in time.
    let mut commands: Vec<Option<Order>> = vec![None; n];
    // Robots found gone: they are not awaited, and their misses not counted.
    let mut lost = vec![false; n];
    let mut lost_count = 0usize;
    // Ticks each robot sent no command for by the deadline.
    let mut misses = vec![0u64; n];
    // Robots not taken into the run: never answered, never back.
    let refused_now: Vec<bool> = refused.iter().map(Option::is_some).collect();
    for (r, why) in refused.iter().enumerate() {
        let Some(why) = why else { continue };
        tracing::warn!(robot = r, "robot not taken into the run: {why}; its vehicle drifts with u = 0");
        lost[r] = true;
        lost_count += 1;
        rec.lost(
            Lost { robot: r as u32, tick: 0, t: world.time(), detected_ms: 0.0, rejoined_tick: None, reason: Some(why.clone()) },
            None,
        );
        host.report(Report::Refused { robot: r as u32, why: why.clone() });
    }
    // Deadlines each robot missed in a row sending nothing at all, and the hung ones reported.
    let heard: Vec<std::sync::atomic::AtomicBool> = (0..n).map(|_| std::sync::atomic::AtomicBool::new(false)).collect();
    let mut streak = vec![0u32; n];
    // How many robots have a streak going: the pass below runs only while one has, or when a
    // robot was silent this tick.
    let mut streaking = 0usize;
    let mut hung: Vec<Option<u32>> = vec![None; n];
    // Robots a stall fault holds, until when (a stall is not a hang), and those of a host a
    // partition or delay holds, until which tick.
    let mut stalled_until: Vec<Option<Instant>> = vec![None; n];
    let mut spared_until_tick = vec![0u64; n];
    // Faults that end robots, as carried out: (index, when, robots).
    let mut injected: Vec<(usize, Instant, Vec<RobotId>)> = Vec::new();
    let mut status = Status::Completed;
    // The tick whose host faults' ends were carried out.
    let mut ends_done = None;
    let mut last_report = Instant::now();
    let mut timeline = run.profile_dir.map(|dir| Timeline::create(&dir.join("timeline.csv"))).transpose()?;
    // The process's own costs from its first tick (process runs only: in-process there is no
    // process of the world's own to account).
    let mut first_tick = None;

    while world.tick() < ticks {
        if stop.load(Ordering::Relaxed) {
            status = Status::Interrupted;
            break;
        }
        let tick = world.tick();
        // Host faults that last end first (a partition heals, a delay ends), so one that
        // starts on the same tick holds.
        for end in host_fault_ends(&scenario.faults, control_dt, scenario.t_end, |from, until| until == tick && from < until) {
            transport.host_fault(end)?;
        }
        ends_done = Some(tick);
        for (i, fault) in scenario.faults.iter().enumerate().filter(|(_, f)| f.tick(control_dt) == tick) {
            let robots = fault.targets(i, scenario.seed, scenario.robots, |r| world.state().vehicles[r.index()].cell);
            if fault.kind.message().is_some() {
                // The robots' sides carry message faults out themselves (`cellbus::fault`).
                rec.fault(fault, tick, &robots, true);
                continue;
            }
            if fault.kind.hits_host() {
                // The transport over the hosts carries host faults out itself.
                let host = fault.host.unwrap_or(0);
                let host_fault = match fault.kind {
                    FaultKind::HostKill => HostFault::Kill { host },
                    FaultKind::HostPartition => HostFault::Partition { host },
                    FaultKind::HostDelay => HostFault::Delay { host, ms: fault.ms.unwrap_or(0) },
                    _ => unreachable!("hits_host is only true of host faults"),
                };
                let at = Instant::now();
                match transport.host_fault(host_fault)? {
                    Some(hit) => {
                        if fault.kind.ends_robots() {
                            injected.push((i, at, hit.clone()));
                        }
                        if fault.kind.spans() {
                            // A cut or slowed host's robots are not hung while it lasts.
                            let until = fault.until_tick(control_dt, scenario.t_end) + 1;
                            hit.iter().for_each(|r| spared_until_tick[r.index()] = until);
                        }
                        rec.fault(fault, tick, &hit, true);
                    }
                    None => {
                        tracing::warn!(fault = i, kind = fault.kind.name(), "this run spans no such host; the fault is skipped");
                        rec.fault(fault, tick, &[], false);
                    }
                }
                continue;
            }
            match host.inject(transport, &Injection { index: i, fault, tick, robots: &robots }) {
                Some(hit) => {
                    if fault.kind.ends_robots() {
                        injected.push((i, Instant::now(), hit.clone()));
                    }
                    if fault.kind == FaultKind::Stall {
                        let until =
                            Instant::now() + Duration::from_secs_f64(fault.duration_s.unwrap_or(0.0).max(0.0)) + run.deadlines.command;
                        hit.iter().for_each(|r| stalled_until[r.index()] = Some(until));
                    }
                    rec.fault(fault, tick, &hit, true);
                }
                None => rec.fault(fault, tick, &robots, false),
            }
        }
        if tick == 0 && run.profile_dir.is_some() {
            first_tick = Some(ProcStats::own());
        }
        let tick_started = Instant::now();
        let tick_t = world.time();
        // Robots found gone before the tick (a host-kill's) are not live either.
        let live = (n - lost_count).saturating_sub(transport.gone_pending());
        let exchanged = world_tick(
            &mut world,
            transport,
            &mut waiting,
            &mut commands,
            &mut stats,
            live,
            schedule,
            run.deadlines.command,
            stop,
            host,
            Said { refused: &refused_now, heard: &heard },
        );
        let exchange = tick_started.elapsed();
        stats.tick_us.push(exchange.as_micros().min(u128::from(u32::MAX)) as u32);
        stats.hops.tick.record(exchange.as_nanos().min(u128::from(u64::MAX)) as u64);
        match exchanged {
            Ok((phases, advanced)) => {
                // Most ticks every robot answered: then the passes over the robots below have
                // nothing to do.
                let silent = commands.contains(&None);
                if silent {
                    for (i, m) in commands.iter().enumerate() {
                        if m.is_none() && !lost[i] {
                            transport.check_silent(RobotId(i as u32));
                        }
                    }
                }
                for (robot, found) in transport.take_gone() {
                    if !lost[robot.index()] {
                        lost[robot.index()] = true;
                        lost_count += 1;
                        let detected_ms = found.saturating_duration_since(tick_started).as_secs_f64() * 1000.0;
                        // The fault that ended it, if one did, and the time from it to the finding.
                        let cause = injected
                            .iter()
                            .rev()
                            .find(|(_, _, robots)| robots.contains(&robot))
                            .map(|(f, at, _)| (*f, found.saturating_duration_since(*at).as_secs_f64() * 1000.0));
                        let reason = hung[robot.index()]
                            .take()
                            .map(|m| format!("it hung: it sent nothing the world could take (no command, in time or late) for {m} command deadlines in a row, and its process was ended"));
                        rec.lost(Lost { robot: robot.0, tick, t: tick_t, detected_ms, rejoined_tick: None, reason }, cause);
                        host.report(Report::Lost { robot: robot.0, tick });
                    }
                }
                // A lost robot with a request held is a new process for it (a restart): it is
                // answered with its sample at the next tick and is live again.
                if lost_count > 0 {
                    for (i, l) in lost.iter_mut().enumerate() {
                        if *l && !refused_now[i] && transport.holds(RobotId(i as u32)) {
                            *l = false;
                            lost_count -= 1;
                            rec.rejoined(RobotId(i as u32), tick);
                        }
                    }
                }
                if silent {
                    for (i, m) in commands.iter().enumerate() {
                        if m.is_none() && !lost[i] {
                            misses[i] += 1;
                        }
                    }
                    rec.set_misses(&misses);
                }
                if run.deadlines.hung_after > 0 && (silent || streaking > 0) {
                    let now = Instant::now();
                    for i in 0..n {
                        let said = commands[i].is_some() || heard[i].swap(false, Ordering::Relaxed);
                        if said || lost[i] || stalled_until[i].is_some_and(|t| now < t) || tick < spared_until_tick[i] {
                            if streak[i] > 0 {
                                streaking -= 1;
                            }
                            streak[i] = 0;
                            if said && !lost[i] {
                                // Back: a robot reported hung but not ended (an extra host's) is not hung now.
                                hung[i] = None;
                            }
                            continue;
                        }
                        if streak[i] == 0 {
                            streaking += 1;
                        }
                        streak[i] += 1;
                        if streak[i] == run.deadlines.hung_after && hung[i].is_none() {
                            tracing::warn!(
                                robot = i,
                                misses = streak[i],
                                "robot hung: it sent nothing the world could take for that many command deadlines in a row"
                            );
                            hung[i] = Some(streak[i]);
                            host.report(Report::Hung { robot: i as u32, misses: u64::from(streak[i]) });
                        }
                    }
                }
                transport.end_tick();
                let integrating = Instant::now();
                let commands = &commands;
                // In memory the exchange has integrated the vehicles already.
                let quarantined = advanced.unwrap_or_else(|| world.advance_by(|i| commands[i].map_or([0.0; 2], |c| c.u)));
                for q in quarantined {
                    log_quarantine(&q);
                }
                let integrated = integrating.elapsed();
                stats.hops.integrate.record(integrated.as_nanos().min(u128::from(u64::MAX)) as u64);
                if let Some(t) = timeline.as_mut() {
                    t.row(tick, world.time(), &phases, integrated, exchange, schedule.is_some_and(|s| s.is_auction(tick)))?;
                }
                rec.tick(&world, commands)?;
                if let Some(t) = tap.as_mut() {
                    t.commands(tick, commands);
                    // Before the state after the tick, so the file's ticks never go back.
                    t.note_new(&mut noted, &rec, &world);
                    t.state(&world, commands, rec.rmse(), false);
                }
            }
            Err(TransportError::Stopped) => {
                status = Status::Interrupted;
                break;
            }
            Err(e) => return Err(e.into()),
        }
        host.waiting();
        if last_report.elapsed() >= Duration::from_millis(200) || tick + 1 == ticks {
            last_report = Instant::now();
            if let Some(t) = timeline.as_mut() {
                t.flush()?;
            }
            host.report(Report::Tick { tick: world.tick(), ticks, t: world.time(), rmse: rec.rmse() });
        }
        if host.ends_after_tick() {
            status = Status::Interrupted;
            break;
        }
    }
    if stop.load(Ordering::Relaxed) {
        status = Status::Interrupted;
    }
    if let Some(t) = timeline.as_mut() {
        t.flush()?;
    }
    if let Some(t) = tap.as_mut() {
        // A run stopped between record ticks ends with its last state too.
        let between = !world.tick().is_multiple_of(scenario.record_every_ticks().max(1));
        // (A completed run's last state, or one on a record tick, is written already.)
        if status == Status::Interrupted && between {
            t.state(&world, &commands, rec.rmse(), true);
        }
        t.note_new(&mut noted, &rec, &world);
        t.finish();
    }
    let summary = rec.finish(&world, status)?;
    transport.measured(&mut stats.hops);
    if let Some(dir) = run.profile_dir {
        let now = ProcStats::own();
        let own = first_tick.as_ref().map_or(now, |first| now.since(first));
        let report = stats.hops.report(scenario.robots, world.tick(), stats.misses, own);
        let latency = serde_json::to_string_pretty(&report).map_err(std::io::Error::other)?;
        std::fs::write(dir.join("latency.json"), latency)?;
    }
    host.report(Report::Done {
        ended: if summary.status == Status::Interrupted { Ended::Interrupted } else { Ended::Completed },
        misses: stats.misses,
        tick_p50_ms: stats.tick_ms(0.5),
        tick_p99_ms: stats.tick_ms(0.99),
        tick_max_ms: stats.tick_ms(1.0),
    });
    // A partition or delay still in force ends with the run, so every robot hears `Stop`.
    let last = world.tick();
    let open = |from: u64, until: u64| from < last && (until > last || (until == last && ends_done != Some(last)));
    for end in host_fault_ends(&scenario.faults, control_dt, scenario.t_end, open) {
        if let Err(e) = transport.host_fault(end) {
            tracing::warn!(error = %e, "cannot end a host fault at the end of the run");
        }
    }
    stop_robots(transport, n);
    Ok((summary, stats))
}

/// The ends of the host faults that last (`host-partition`, `host-delay`) whose ticks
/// `[from, until)` pass `when`.
fn host_fault_ends(faults: &[Fault], control_dt: f64, t_end: f64, when: impl Fn(u64, u64) -> bool) -> Vec<HostFault> {
    faults
        .iter()
        .filter(|f| f.kind.hits_host() && f.kind.spans() && when(f.tick(control_dt), f.until_tick(control_dt, t_end)))
        .map(|f| {
            let host = f.host.unwrap_or(0);
            match f.kind {
                FaultKind::HostDelay => HostFault::DelayEnd { host, ms: f.ms.unwrap_or(0) },
                _ => HostFault::Heal { host },
            }
        })
        .collect()
}

/// Run `scenario` as the world process of the run in `ns`, with the robots in their own
/// processes: the run directory `out` gets the results and `timeline.csv` and `latency.json`,
/// and with `record` the world's recording in `out/record` (with `Some(true)` every tick's
/// commands too, with `Some(false)` only the states and notes the live view reads).
#[allow(clippy::too_many_arguments)]
pub fn run_world<H: Host<WorldLink>>(
    scenario: &Scenario,
    source: &str,
    out: &Path,
    ns: &RunNamespace,
    deadlines: Deadlines,
    record: Option<bool>,
    stop: &AtomicBool,
    host: &mut H,
) -> Result<(Summary, LinkStats), SwarmError> {
    let scenario::Setup { map, desired, world } = scenario.setup()?;
    let mut sink = RunDir::create(out, scenario, map.len())?;
    let record_dir = record.map(|_| out.join("record"));
    if let Some(dir) = &record_dir {
        std::fs::create_dir(dir)?;
    }
    // Ready once the tick clock exists: the robots start while the world makes their links.
    let mut link =
        WorldLink::create(ns, || host.report(Report::Ready)).map_err(|e| SwarmError::Transport(TransportError::Failed(Box::new(e))))?;
    let run_of = Run {
        scenario,
        source,
        deadlines,
        profile_dir: Some(out),
        record_dir: record_dir.as_deref(),
        record_commands: record == Some(true),
    };
    run(&run_of, world, &desired, &mut link, &mut sink, stop, host)
}

/// Run `scenario` as the world process of a run across machines (`placement`): this
/// machine's robots over their link in `ns`, which holds every cell's auctioneer role, the
/// other hosts' through their daemons over Zenoh (run `run_id`, presenting `credentials`).
/// The same driver and the same results as on one machine.
#[cfg(feature = "multi-host")]
#[allow(clippy::too_many_arguments)]
pub fn run_world_across<H: Host<hosts::split::Split<WorldLink, hosts::zenoh_carrier::ZenohWorld>>>(
    scenario: &Scenario,
    source: &str,
    out: &Path,
    ns: &RunNamespace,
    run_id: &str,
    placement: &hosts::Placement,
    credentials: &hosts::Credentials,
    deadlines: Deadlines,
    stop: &AtomicBool,
    host: &mut H,
) -> Result<(Summary, LinkStats), SwarmError> {
    let failed = |e: Box<dyn std::error::Error + Send + Sync>| SwarmError::Transport(TransportError::Failed(e));
    let scenario::Setup { map, desired, world } = scenario.setup()?;
    let mut sink = RunDir::create(out, scenario, map.len())?;
    let endpoints: Vec<hosts::Endpoint> = (1..placement.hosts()).filter_map(|h| placement.endpoint(h).cloned()).collect();
    let session = hosts::session::open(&[], &endpoints, credentials).map_err(|e| failed(Box::new(e)))?;
    let carrier = hosts::zenoh_carrier::ZenohWorld::open(&session, run_id, placement.hosts() - 1, deadlines.connect)
        .map_err(|e| failed(Box::new(e)))?;
    let local = WorldLink::create_for(ns, placement.robots_on(0), true, || host.report(Report::Ready)).map_err(|e| failed(Box::new(e)))?;
    let mut split = hosts::split::Split::new(local, placement, carrier).gather_within(deadlines.command);
    let run_of = Run { scenario, source, deadlines, profile_dir: Some(out), record_dir: None, record_commands: false };
    let ran = run(&run_of, world, &desired, &mut split, &mut sink, stop, host);
    if let Err(e) = split.finish() {
        tracing::warn!(error = %e, "cannot tell the other hosts that the run is over; their daemons end it when this harness goes");
    }
    ran
}

/// One control tick's exchange with the robots: fills each robot's command and its mode
/// (zero and `None` for a robot that missed the deadline).
/// What the robots said besides their commands, as a tick notes it: who is not taken into
/// the run (never answered), and who sent something this tick that was no command in time
/// (a late command, which shows its process alive).
struct Said<'a> {
    refused: &'a [bool],
    heard: &'a [std::sync::atomic::AtomicBool],
}

#[allow(clippy::too_many_arguments)]
fn world_tick<T: WorldTransport, H: Host<T>>(
    world: &mut World,
    link: &mut T,
    waiting: &mut [bool],
    commands: &mut [Option<Order>],
    stats: &mut LinkStats,
    live: usize,
    schedule: Option<Schedule>,
    deadline: Duration,
    stop: &AtomicBool,
    host: &mut H,
    said: Said<'_>,
) -> Result<(Phases, Option<Vec<world::Quarantine>>), TransportError> {
    if stop.load(Ordering::Relaxed) {
        return Err(TransportError::Stopped);
    }
    let started = Instant::now();
    let misses_before = stats.misses;
    let mut phases = Phases::default();
    let tick = world.tick();
    // Every held request gets this tick's sample, also one left over from a tick the robot
    // missed: that brings it back into step.
    let take = |robot: RobotId, m: Option<&ToWorld>| match m {
        // A new process for the robot (a restart): held, answered at the next tick.
        Some(ToWorld::Hello { .. }) => None,
        Some(ToWorld::Command(c)) if c.robot == robot && c.tick < tick => {
            // Late (a robot that fell behind, or a spoiled command): a miss, and the robot is
            // brought back into step at the next tick.
            tracing::debug!(robot = robot.0, tick, their_tick = c.tick, "late command; ignored");
            if let Some(h) = said.heard.get(robot.index()) {
                h.store(true, Ordering::Relaxed);
            }
            None
        }
        Some(ToWorld::Command(c)) if c.robot == robot && c.tick == tick => Some(c.order()),
        other => {
            tracing::warn!(robot = robot.0, tick, message = ?other, "unexpected message from a robot; ignored");
            None
        }
    };
    commands.fill(None);
    let auction = schedule.is_some_and(|s| s.is_auction(tick));
    let mut advanced = None;
    let missing = if T::ANSWERS_AT_ONCE && !auction {
        // Robots in memory with no barrier this tick: each is answered, stepped, its command
        // taken and its vehicle integrated in one pass, lane by lane as the transport splits
        // the robots.
        let n = commands.len();
        let (exchanged, quarantined) = world.period(link.lane_len(n), |lanes| {
            let sample = |lane: &world::PeriodLane<'_>, robot: RobotId, _: Option<&ToWorld>| {
                if said.refused.get(robot.index()).copied().unwrap_or(false) {
                    return None;
                }
                Some(match lane.sample(robot) {
                    Some(s) => ToRobot::Sample(s),
                    None => ToRobot::Idle { tick },
                })
            };
            let integrate = |lane: &mut world::PeriodLane<'_>, robot, command: Option<&Order>| {
                lane.advance(robot, command.map_or([0.0; 2], |c| c.u));
            };
            link.answer_collect_then(
                waiting,
                lanes,
                sample,
                Instant::now() + deadline,
                stop,
                &mut || host.waiting(),
                commands,
                take,
                integrate,
            )
        });
        let (awaited, missing) = exchanged?;
        advanced = Some(quarantined);
        stats.misses += live.saturating_sub(awaited) as u64;
        phases.answer = started.elapsed();
        phases.awaited = awaited;
        missing
    } else {
        let sampled: &World = world;
        let sample = |robot: RobotId, _: Option<&ToWorld>| {
            if said.refused.get(robot.index()).copied().unwrap_or(false) {
                return None;
            }
            Some(match sampled.sample(robot) {
                Some(s) => ToRobot::Sample(s),
                None => ToRobot::Idle { tick },
            })
        };
        let mut awaited = link.answer_all(waiting, sample)?;
        stats.misses += live.saturating_sub(awaited) as u64;
        phases.answer = started.elapsed();
        if auction {
            let barrier = Instant::now();
            let ready = |_: RobotId, m: Option<&ToWorld>| matches!(m, Some(ToWorld::Ready { tick: t, .. }) if *t == tick).then_some(());
            let mut readied = vec![None; waiting.len()];
            let missing = link.collect(waiting, awaited, Instant::now() + deadline, stop, &mut || host.waiting(), &mut readied, ready)?;
            if missing > 0 {
                tracing::warn!(tick, missing, "robots missed the auction barrier");
            }
            // Only this tick's `Ready`s get `Go`; anything else stays held for the next tick.
            let go = |_: RobotId, m: Option<&ToWorld>| {
                matches!(m, Some(ToWorld::Ready { tick: t, .. }) if *t == tick).then_some(ToRobot::Go { tick })
            };
            awaited = link.answer_all(waiting, go)?;
            // Robots found dead in the barrier are no misses.
            stats.misses += live.saturating_sub(link.gone_pending()).saturating_sub(awaited) as u64;
            phases.barrier = barrier.elapsed();
        }
        phases.awaited = awaited;
        let collecting = Instant::now();
        let missing = link.collect(waiting, awaited, Instant::now() + deadline, stop, &mut || host.waiting(), commands, take)?;
        phases.collect = collecting.elapsed();
        missing
    };
    if missing > 0 {
        tracing::warn!(tick, missing, "robots missed the command deadline; they get u = 0 this tick");
        stats.misses += missing as u64;
    }
    phases.misses = stats.misses - misses_before;
    Ok((phases, advanced))
}

/// Where one tick's exchange spent its time (`timeline.csv`).
#[derive(Debug, Clone, Copy, Default)]
struct Phases {
    /// Answering every held request with its sample, and waking the robots.
    answer: Duration,
    /// On auction ticks: every robot's `Ready`, and the `Go`s.
    barrier: Duration,
    /// Every awaited command.
    collect: Duration,
    /// Robots answered (whose command was awaited).
    awaited: usize,
    /// Robot-ticks missed in this tick.
    misses: u64,
}

/// `timeline.csv`: one row per tick with its phases, written as the run goes.
struct Timeline {
    out: std::io::BufWriter<std::fs::File>,
}

impl Timeline {
    fn create(path: &Path) -> std::io::Result<Timeline> {
        let file =
            std::fs::File::create(path).map_err(|e| std::io::Error::new(e.kind(), format!("cannot create `{}`: {e}", path.display())))?;
        let mut out = std::io::BufWriter::new(file);
        writeln!(out, "tick,t,answer_us,barrier_us,collect_us,integrate_us,tick_us,awaited,misses,auction")?;
        Ok(Timeline { out })
    }

    fn row(&mut self, tick: u64, t: f64, p: &Phases, integrate: Duration, exchange: Duration, auction: bool) -> std::io::Result<()> {
        let us = |d: Duration| d.as_micros();
        writeln!(
            self.out,
            "{tick},{t},{},{},{},{},{},{},{},{}",
            us(p.answer),
            us(p.barrier),
            us(p.collect),
            us(integrate),
            us(exchange),
            p.awaited,
            p.misses,
            u8::from(auction)
        )
    }

    fn flush(&mut self) -> std::io::Result<()> {
        self.out.flush()
    }
}

/// Tell every robot with a held request that the run is over, after a short wait for those
/// that were still answering.
fn stop_robots<T: WorldTransport>(link: &mut T, n: usize) {
    let mut waiting: Vec<bool> = (0..n).map(|i| !link.holds(RobotId(i as u32))).collect();
    let missing = waiting.iter().filter(|w| **w).count();
    let quiet = AtomicBool::new(false);
    // Robots still computing (a stop mid-tick) get a moment to ask, so they can be answered.
    if let Err(e) = link.collect(
        &mut waiting,
        missing,
        Instant::now() + Duration::from_millis(200),
        &quiet,
        &mut || {},
        &mut vec![None; n],
        |_, _: Option<&ToWorld>| Some(()),
    ) {
        tracing::warn!(error = %e, "cannot collect the robots' last requests");
    }
    if let Err(e) = link.answer_all(&mut waiting, |_, _: Option<&ToWorld>| Some(ToRobot::Stop)) {
        tracing::warn!(error = %e, "cannot tell the robots to stop");
    }
}
