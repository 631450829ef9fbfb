//! The robot process: one `Controller` driven over the iceoryx2 transport.
//!
//! Per tick it waits for its own sample, fetches the bids of the auction it took part in at
//! the previous tick from its cell's bus, steps the controller, publishes its bid on auction
//! ticks and sends its command. The protocol with the cell bus (the barrier on auction ticks,
//! when a robot joins and leaves a cell's bus) is described in `cellbus::ipc::cell`.

use std::path::Path;
use std::sync::Arc;
use std::sync::atomic::AtomicBool;
use std::time::{Duration, Instant};

use cellbus::fault::{BidFate, CommandFate, Held};
use cellbus::ipc::{CellBus, Membership, ProcessWatch, RobotLink, RunNamespace, ToRobot, ToRobotKind, ToWorld, ToWorldKind, now_ns};
use cellbus::latency::RobotHops;
use cellbus::procstat::ProcStats;
use cellbus::{Bid, CellId, Command, Mode, RobotId};

use crate::controller::Controller;
use crate::spec::AgentSpec;

/// How long a request may wait for the world's server to take it.
const SEND_PATIENCE: Duration = Duration::from_secs(2);

/// How a robot process ended without error.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum End {
    /// The world said the run is over.
    Stopped,
    /// A signal asked the process to end.
    Signalled,
}

/// Why a robot process failed.
#[derive(Debug, thiserror::Error)]
pub enum AgentError {
    #[error(transparent)]
    Spec(#[from] crate::spec::SpecError),
    #[error("robot {robot}: cannot build its controller")]
    Controller { robot: u32, source: crate::config::ControllerError },
    #[error("robot {robot}: the world link failed")]
    Link { robot: u32, source: cellbus::ipc::LinkError },
    #[error("robot {robot}: the cell bus failed")]
    Cell { robot: u32, source: cellbus::ipc::CellError },
    #[error("robot {robot}: the world sent `{kind}` at tick {tick} where it should have sent `{expected}`")]
    Protocol { robot: u32, tick: u64, kind: u32, expected: &'static str },
}

/// Run robot `robot` of the run described by the spec at `spec_path` until the world stops
/// it, the world vanishes, or `stop` is set. `world_pid` is checked whenever the world is
/// silent for the spec's patience.
pub fn run(spec_path: &Path, robot: RobotId, world_pid: Option<u32>, stop: &AtomicBool) -> Result<End, AgentError> {
    let spec = AgentSpec::read(spec_path)?;
    let map = Arc::new(spec.cell_map(spec_path)?);
    let desired: Arc<[u32]> = spec.desired.clone().into();
    let r = robot.0;
    let target = spec.targets.get(robot.index()).map(|&c| CellId(c));
    let mut controller = Controller::new(robot, &spec.controller, spec.control_dt, Arc::clone(&map), desired, target)
        .map_err(|source| AgentError::Controller { robot: r, source })?;
    let schedule = spec.controller.auction_schedule(spec.control_dt).map_err(|e| AgentError::Controller { robot: r, source: e.into() })?;
    let ns = RunNamespace { id: spec.namespace.clone(), shm: spec.shm.clone(), robots: spec.robots, cells: map.len() as u32 };
    let link_err = |source| AgentError::Link { robot: r, source };
    let cell_err = |source| AgentError::Cell { robot: r, source };
    let mut link = RobotLink::open(&ns, robot).map_err(link_err)?;
    let bus = CellBus::new(spec.robots);
    let patience = Duration::from_millis(spec.patience_ms.max(1));
    let set_wait = Duration::from_millis(spec.set_wait_ms);
    // Zombie-aware: a world that died is gone even before the harness reaps it. A pidfd
    // makes the check one system call (robots make it every 50 ms of waiting).
    let world = world_pid.map(ProcessWatch::new);
    let alive = || world.as_ref().is_none_or(ProcessWatch::running);

    let quiet = |tick| Command { tick, sent_ns: now_ns(), robot: r, mode: Mode::Passive as u32, u: [0.0; 2] };
    link.send(ToWorld::new(ToWorldKind::Hello, quiet(0)), patience.max(Duration::from_secs(5))).map_err(link_err)?;

    let mut member: Option<Membership> = None;
    // A membership left at the previous tick. It is dropped only at the next tick: an
    // auctioneer's set lives in its publisher, and a member that has not read it yet would
    // lose it; by the next tick every member has (the world sent the tick only after every
    // member's command, and a member reads the set before it commands).
    let mut retired: Option<Membership> = None;
    // The auction this robot bid in at the previous tick: (cell, round).
    let mut pending: Option<(CellId, u64)> = None;
    let mut bids: Vec<Bid> = Vec::new();
    // An answer that arrived where another was expected (the robot fell behind and the world
    // moved on): it starts the next iteration.
    let mut next: Option<ToRobot> = None;
    // Message faults on this robot's own bids and commands.
    let faults = &spec.message_faults;
    // Its hops, left for the harness at the end; when its last sample came, and when its
    // pending bid went out.
    let mut hops = spec.profile.then(RobotHops::default);
    // This process's costs when its first sample came (profiling only): its CPU per tick
    // leaves out start-up.
    let mut first_sample: Option<ProcStats> = None;
    let mut received_ns: u64;
    let mut bid_sent_ns = 0u64;
    let mut held = Held::default();
    let mut last_bid: Option<Bid> = None;
    loop {
        // A signal ends the robot between ticks, even when answers keep coming at once.
        if stop.load(std::sync::atomic::Ordering::Relaxed) {
            return Ok(End::Signalled);
        }
        let msg = match next.take() {
            Some(m) => m,
            None => match link.recv(patience, stop, alive) {
                Ok(m) => m,
                Err(cellbus::ipc::LinkError::Stopped) => return Ok(End::Signalled),
                Err(e) => return Err(link_err(e)),
            },
        };
        let tick = msg.sample.tick;
        // Dropped in place: a membership is 3 KB, and `take` would copy it every tick.
        if retired.is_some() {
            retired = None;
        }
        match msg.kind() {
            Some(ToRobotKind::Sample) => {}
            Some(ToRobotKind::Stop) => return Ok(leave(&spec, robot, hops.as_ref(), first_sample.as_ref())),
            Some(ToRobotKind::Idle) => {
                // Quarantined by the world: no sample, no step, no bid. Its last bid still
                // counts for its cell-mates (as in the in-process run), so an auctioneer
                // publishes the round's set before it lets go of the bus.
                if let Some((cell, round)) = pending.take()
                    && let Some(m) = member.as_mut().filter(|m| m.cell() == cell && m.is_auctioneer())
                {
                    m.round_set(round, Instant::now(), &mut bids).map_err(cell_err)?;
                }
                retired = member.take();
                // It keeps in step with the barrier of auction ticks like every robot.
                if schedule.is_some_and(|s| s.is_auction(tick)) {
                    link.send(ToWorld::new(ToWorldKind::Ready, quiet(tick)), SEND_PATIENCE).map_err(link_err)?;
                    match link.recv(patience, stop, alive) {
                        Ok(m) if m.kind() == Some(ToRobotKind::Go) => {}
                        Ok(m) if m.kind() == Some(ToRobotKind::Stop) => {
                            return Ok(leave(&spec, robot, hops.as_ref(), first_sample.as_ref()));
                        }
                        Ok(m) => {
                            next = Some(m);
                            continue;
                        }
                        Err(cellbus::ipc::LinkError::Stopped) => return Ok(End::Signalled),
                        Err(e) => return Err(link_err(e)),
                    }
                }
                link.send(ToWorld::new(ToWorldKind::Command, quiet(tick)), SEND_PATIENCE).map_err(link_err)?;
                continue;
            }
            _ => return Err(AgentError::Protocol { robot: r, tick, kind: msg.kind, expected: "sample" }),
        }
        let sample = msg.sample;
        received_ns = now_ns();
        if hops.is_some() && first_sample.is_none() {
            first_sample = Some(ProcStats::own());
        }
        if let Some(h) = hops.as_mut() {
            h.sample.record(received_ns.saturating_sub(sample.sent_ns));
        }
        let here = map.locate(cellmap::Point::new(sample.pos[0], sample.pos[1]));

        // The decision on last tick's auction, with that auction's bid set.
        bids.clear();
        if let Some((cell, round)) = pending.take() {
            match member.as_mut().filter(|m| m.cell() == cell) {
                Some(m) => {
                    let got = m.round_set(round, Instant::now() + set_wait, &mut bids).map_err(cell_err)?;
                    if got && let Some(h) = hops.as_mut() {
                        let now = now_ns();
                        h.round.record(now.saturating_sub(bid_sent_ns));
                        for b in bids.iter().filter(|b| b.robot != r) {
                            h.bid.record(now.saturating_sub(b.sent_ns));
                        }
                    }
                    if !got {
                        tracing::warn!(
                            robot = r,
                            tick,
                            cell = cell.0,
                            round,
                            "no bid set from the cell's auctioneer in time; deciding alone"
                        );
                    }
                }
                None => tracing::warn!(robot = r, tick, cell = cell.0, "bid without a cell bus membership"),
            }
        }
        let auction = schedule.is_some_and(|s| s.is_auction(tick));
        // Leave the bus of a cell the robot is no longer in. On auction ticks at once, before
        // the barrier, so no auctioneer lets go while bids are on their way to it (no set was
        // published this tick: T_a is at least two ticks, so an auction tick decides nothing).
        if member.as_ref().is_some_and(|m| Some(m.cell()) != here) {
            if auction {
                member = None;
            } else {
                retired = member.take();
            }
        }
        if auction {
            link.send(ToWorld::new(ToWorldKind::Ready, quiet(tick)), SEND_PATIENCE).map_err(link_err)?;
            let go = match link.recv(patience, stop, alive) {
                Ok(m) => m,
                Err(cellbus::ipc::LinkError::Stopped) => return Ok(End::Signalled),
                Err(e) => return Err(link_err(e)),
            };
            match go.kind() {
                Some(ToRobotKind::Go) => {}
                Some(ToRobotKind::Stop) => return Ok(leave(&spec, robot, hops.as_ref(), first_sample.as_ref())),
                Some(ToRobotKind::Sample | ToRobotKind::Idle) => {
                    // Too late for this tick's barrier: the world has moved on. Skip the tick
                    // (no step, no bid) and take the new one.
                    tracing::warn!(robot = r, tick, "missed the auction barrier; skipping to tick {}", go.sample.tick);
                    next = Some(go);
                    continue;
                }
                None => return Err(AgentError::Protocol { robot: r, tick, kind: go.kind, expected: "go" }),
            }
        }

        let out = controller.step(&sample, &bids);
        // Bids a `delay-bids` fault held back, now due: to the bus of their cell, if the
        // robot is still a member there.
        for late in held.take_due(tick) {
            if let Some(m) = member.as_ref().filter(|m| m.cell().0 == late.cell) {
                m.publish(&late).map_err(cell_err)?;
            }
        }
        if let Some(mut bid) = out.bid
            && !faults.partitioned(bid.cell, tick)
        {
            let cell = bid.cell_id();
            if member.as_ref().is_none_or(|m| m.cell() != cell) {
                member = Some(bus.join(link.node(), cell).map_err(cell_err)?);
            }
            if let Some(m) = member.as_mut() {
                bus.claim(m).map_err(cell_err)?;
                bid.sent_ns = now_ns();
                bid_sent_ns = bid.sent_ns;
                let fate = faults.bid(robot, bid.cell, tick);
                let copies = match fate {
                    BidFate::Drop => 0,
                    BidFate::Delay(k) => {
                        held.hold(bid, tick + k);
                        0
                    }
                    BidFate::Duplicate => 2,
                    BidFate::Send | BidFate::Reorder => 1,
                };
                for _ in 0..copies {
                    let reached = m.publish(&bid).map_err(cell_err)?;
                    if reached != 1 {
                        tracing::warn!(robot = r, tick, cell = cell.0, reached, "a bid reached no auctioneer");
                    }
                }
                if let (BidFate::Reorder, Some(previous)) = (fate, last_bid) {
                    m.publish(&previous).map_err(cell_err)?;
                }
                last_bid = Some(bid);
                pending = Some((cell, bid.round));
            }
        }
        let mut command = out.command;
        match faults.command(robot, here.map(|c| c.0), tick) {
            CommandFate::Send => {}
            // It reaches the world unusable (a past tick): a miss, and the world answers at
            // the next tick as after any late command.
            CommandFate::Spoil => command.tick = tick.wrapping_sub(1),
            CommandFate::Delay(ms) => std::thread::sleep(Duration::from_millis(ms)),
        }
        command.sent_ns = now_ns();
        if let Some(h) = hops.as_mut() {
            h.compute.record(command.sent_ns.saturating_sub(received_ns));
        }
        link.send(ToWorld::new(ToWorldKind::Command, command), SEND_PATIENCE).map_err(link_err)?;
    }
}

/// The run is over: when profiling, leave this robot's hops in `<root>/latency/<robot>.json` for the harness
/// (a robot that cannot write them says so and ends all the same).
fn leave(spec: &AgentSpec, robot: RobotId, hops: Option<&RobotHops>, first_sample: Option<&ProcStats>) -> End {
    let Some(hops) = hops else { return End::Stopped };
    let now = ProcStats::own();
    let mut stored = hops.store();
    stored.process = Some(first_sample.map_or(now, |first| now.since(first)));
    let dir = spec.shm.join(&spec.namespace).join("latency");
    let path = dir.join(format!("{}.json", robot.0));
    let written = std::fs::create_dir_all(&dir)
        .and_then(|()| serde_json::to_string(&stored).map_err(std::io::Error::other))
        .and_then(|json| std::fs::write(&path, json));
    if let Err(e) = written {
        tracing::warn!(robot = robot.0, path = %path.display(), error = %e, "cannot leave the robot's latency histograms");
    }
    End::Stopped
}
