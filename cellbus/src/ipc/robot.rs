//! A robot's side of the protocol over iceoryx2: the loop an agent process runs around its
//! `RobotSide`. It carries out the side's actions on the robot's link to the world and on the
//! bus of its cell (join, claim, publish, the round's set, when to let go of a membership) and
//! feeds back what comes in. What the robot decides is the side's; this file only moves
//! messages, and measures their hops when profiling.

use std::sync::atomic::AtomicBool;
use std::time::{Duration, Instant};

use cellmap::CellMap;

use super::cell::{CellBus, CellError, Membership};
use super::link::{LinkError, RobotLink};
use super::run::now_ns;
use super::wire::WireBid;
use crate::latency::RobotHops;
use crate::msg::Bid;
use crate::procstat::ProcStats;
use crate::protocol::{Action, Decide, Event, ProtocolError, RobotSide, ToRobot, ToWorld};

/// How a robot's loop waits.
#[derive(Debug, Clone, Copy)]
pub struct Waits {
    /// How long to wait for the world before asking whether it still runs.
    pub patience: Duration,
    /// How long a member waits for its cell's bid set.
    pub set_wait: Duration,
}

/// How the loop ended without error.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum End {
    /// The world said the run is over.
    Stopped,
    /// A signal asked the process to end.
    Signalled,
}

/// What a robot measured of itself, when profiling.
#[derive(Debug, Default)]
pub struct Profile {
    pub hops: RobotHops,
    /// This process's costs when its first sample came: its CPU per tick leaves out start-up.
    pub first_sample: Option<ProcStats>,
}

/// Where a recording robot writes its trace (`protocol::trace`): its entries are stamped
/// with this process's clock and written every `FLUSH_TICKS` samples and at the end, so a
/// robot killed mid-run loses at most that many ticks of them.
#[derive(Debug)]
pub struct Tap {
    out: std::fs::File,
    buf: Vec<u8>,
    samples: u32,
    /// The first write that failed: the recording stops there, the robot runs on.
    failed: Option<std::io::Error>,
}

impl Tap {
    /// Samples between two writes.
    pub const FLUSH_TICKS: u32 = 64;

    /// The trace file at `path`: new, or appended to (a process of the same robot with the
    /// same pid, as after a restart that got its old pid back).
    pub fn create(path: &std::path::Path) -> std::io::Result<Tap> {
        use std::io::Write;
        let mut out = std::fs::OpenOptions::new().append(true).create(true).open(path)?;
        if out.metadata()?.len() == 0 {
            out.write_all(&crate::trace::MAGIC)?;
        }
        Ok(Tap { out, buf: Vec::with_capacity(8192), samples: 0, failed: None })
    }

    /// Write what `side` noted, stamped now; a sample with `received_ns` and the world's
    /// `sent_ns`.
    #[inline]
    fn take<C: Decide>(&mut self, side: &mut RobotSide<C>, sent_ns: u64, received_ns: u64) {
        if !side.traced() {
            return;
        }
        self.write(side, sent_ns, received_ns);
    }

    fn write<C: Decide>(&mut self, side: &mut RobotSide<C>, sent_ns: u64, received_ns: u64) {
        let robot = side.robot();
        let mut now = 0;
        for t in side.drain_trace() {
            if now == 0 {
                now = now_ns();
            }
            // A tick is a sample or the world's idle answer.
            if matches!(t, crate::trace::Trace::Sample(_) | crate::trace::Trace::Idle { .. }) {
                self.samples += 1;
            }
            let at = if matches!(t, crate::trace::Trace::Sample(_)) { received_ns } else { now };
            crate::trace::encode(robot, at, sent_ns, &t, &mut self.buf);
        }
        if self.samples >= Tap::FLUSH_TICKS {
            self.flush();
        }
    }

    /// Write what is buffered.
    pub fn flush(&mut self) {
        use std::io::Write;
        self.samples = 0;
        if self.failed.is_none()
            && let Err(e) = self.out.write_all(&self.buf)
        {
            tracing::warn!(error = %e, "cannot write the robot's recording; it records no more");
            self.failed = Some(e);
        }
        self.buf.clear();
    }

    /// The write that failed, if one did.
    pub fn failed(&self) -> Option<&std::io::Error> {
        self.failed.as_ref()
    }
}

/// Why a robot's loop failed.
#[derive(Debug, thiserror::Error)]
pub enum RobotError {
    #[error("the world link failed")]
    Link(#[from] LinkError),
    #[error("the cell bus failed")]
    Cell(#[from] CellError),
    #[error(transparent)]
    Protocol(#[from] ProtocolError),
    #[error("the world sent a message of unknown kind {kind} at tick {tick}")]
    Unknown { kind: u32, tick: u64 },
}

/// The cells a robot moves between: their map, and the bus of each.
#[derive(Debug, Clone, Copy)]
pub struct Cells<'a> {
    pub map: &'a CellMap,
    pub bus: &'a CellBus,
}

/// Run `side` over `link` and the buses of `cells` until the world stops it, the world vanishes (`alive`
/// says no more), or `stop` is set. With `profile`, every hop is recorded into it; with
/// `tap`, the side's trace (a side made `tracing`) is written to it.
#[allow(clippy::too_many_arguments)]
pub fn run<C: Decide>(
    side: &mut RobotSide<C>,
    link: &mut RobotLink,
    cells: Cells<'_>,
    waits: Waits,
    stop: &AtomicBool,
    alive: &dyn Fn() -> bool,
    profile: Option<&mut Profile>,
    mut tap: Option<&mut Tap>,
) -> Result<End, RobotError> {
    let end = run_inner(side, link, cells, waits, stop, alive, profile, tap.as_deref_mut());
    if let Some(t) = tap {
        t.take(side, 0, 0);
        t.flush();
    }
    end
}

#[allow(clippy::too_many_arguments)]
fn run_inner<C: Decide>(
    side: &mut RobotSide<C>,
    link: &mut RobotLink,
    cells: Cells<'_>,
    waits: Waits,
    stop: &AtomicBool,
    alive: &dyn Fn() -> bool,
    mut profile: Option<&mut Profile>,
    mut tap: Option<&mut Tap>,
) -> Result<End, RobotError> {
    let r = side.robot().0;
    let Cells { map, bus } = cells;
    link.send(&side.hello());
    let mut member: Option<Membership> = None;
    // A membership left at the previous tick. It is dropped only at the next tick: an
    // auctioneer's set lives in its publisher, and a member that has not read it yet would
    // lose it; by the next tick every member has (the world sent the tick only after every
    // member's command, and a member reads the set before it commands).
    let mut retired: Option<Membership> = None;
    let mut wire_set: Vec<WireBid> = Vec::new();
    let mut set: Vec<Bid> = Vec::new();
    let mut received_ns = 0u64;
    let mut bid_sent_ns = 0u64;
    let mut sampled = false;
    loop {
        // A signal ends the robot between messages, even when answers keep coming at once.
        if stop.load(std::sync::atomic::Ordering::Relaxed) {
            return Ok(End::Signalled);
        }
        let wire = match link.recv(waits.patience, stop, alive) {
            Ok(m) => m,
            Err(LinkError::Stopped) => return Ok(End::Signalled),
            Err(e) => return Err(e.into()),
        };
        let Some(message) = wire.message() else { return Err(RobotError::Unknown { kind: wire.kind, tick: wire.sample.tick }) };
        // Dropped in place: a membership is 3 KB, and `take` would copy it every tick.
        if retired.is_some() {
            retired = None;
        }
        // A command answers the last sample (on auction ticks, after the barrier's `Go`).
        match message {
            ToRobot::Sample(_) => sampled = true,
            ToRobot::Idle { .. } => sampled = false,
            ToRobot::Go { .. } | ToRobot::Stop => {}
        }
        if matches!(message, ToRobot::Sample(_)) {
            received_ns = now_ns();
            if let Some(p) = profile.as_deref_mut() {
                if p.first_sample.is_none() {
                    p.first_sample = Some(ProcStats::own());
                }
                p.hops.sample.record(received_ns.saturating_sub(wire.sample.sent_ns));
            }
        }
        let sent_ns = wire.sample.sent_ns;
        let mut event = Event::World(message);
        loop {
            // What the side noted of the last round of actions: they are all done now.
            if let Some(t) = tap.as_deref_mut() {
                t.take(side, sent_ns, received_ns);
            }
            let actions = side.handle(event)?;
            let mut fetched = None;
            for action in actions {
                match *action {
                    Action::Send(m) => {
                        if let (ToWorld::Command(_), true, Some(p)) = (&m, sampled, profile.as_deref_mut()) {
                            p.hops.compute.record(now_ns().saturating_sub(received_ns));
                            sampled = false;
                        }
                        link.send(&m);
                    }
                    Action::FetchSet { cell, round } => {
                        set.clear();
                        let got = match member.as_mut().filter(|m| m.cell() == cell) {
                            Some(m) => {
                                let got = m.round_set(round, Instant::now() + waits.set_wait, &mut wire_set)?;
                                if got && let Some(p) = profile.as_deref_mut() {
                                    let now = now_ns();
                                    p.hops.round.record(now.saturating_sub(bid_sent_ns));
                                    for b in wire_set.iter().filter(|b| b.robot != r) {
                                        p.hops.bid.record(now.saturating_sub(b.sent_ns));
                                    }
                                }
                                if !got {
                                    tracing::warn!(
                                        robot = r,
                                        cell = cell.0,
                                        round,
                                        "no bid set from the cell's auctioneer in time; deciding alone"
                                    );
                                }
                                set.extend(wire_set.iter().map(WireBid::bid));
                                got
                            }
                            None => {
                                tracing::warn!(robot = r, cell = cell.0, "bid without a cell bus membership");
                                true
                            }
                        };
                        fetched = Some(got);
                    }
                    Action::Locate { pos, auction } => {
                        let here = map.locate(cellmap::Point::new(pos[0], pos[1]));
                        if member.as_ref().is_some_and(|m| Some(m.cell()) != here) {
                            // On auction ticks at once, before the barrier, so no auctioneer
                            // lets go while bids are on their way to it (no set was published
                            // this tick: T_a is at least two ticks, so an auction tick decides
                            // nothing).
                            if auction {
                                member = None;
                            } else {
                                retired = member.take();
                            }
                        }
                    }
                    Action::Quarantined { pending } => {
                        if let Some((cell, round)) = pending
                            && let Some(m) = member.as_mut().filter(|m| m.cell() == cell && m.is_auctioneer())
                        {
                            m.round_set(round, Instant::now(), &mut wire_set)?;
                        }
                        retired = member.take();
                    }
                    Action::Join(cell) => {
                        if member.as_ref().is_none_or(|m| m.cell() != cell) {
                            member = Some(bus.join(link.node(), cell, crate::ids::RobotId(r))?);
                        }
                        if let Some(m) = member.as_mut() {
                            bus.claim(m)?;
                        }
                    }
                    Action::Publish(bid) => {
                        if let Some(m) = member.as_ref() {
                            bid_sent_ns = now_ns();
                            let reached = m.publish(&WireBid::new(&bid, bid_sent_ns))?;
                            if reached != 1 {
                                tracing::warn!(robot = r, tick = bid.tick, cell = bid.cell.0, reached, "a bid reached no auctioneer");
                            }
                        }
                    }
                    Action::PublishLate(bid) => {
                        if let Some(m) = member.as_ref().filter(|m| m.cell() == bid.cell) {
                            m.publish(&WireBid::new(&bid, now_ns()))?;
                        }
                    }
                    Action::Delay(ms) => std::thread::sleep(Duration::from_millis(ms)),
                    Action::Stopped => return Ok(End::Stopped),
                }
            }
            match fetched {
                Some(got) => event = Event::Set(got.then_some(&set[..])),
                None => {
                    if let Some(t) = tap.as_deref_mut() {
                        t.take(side, sent_ns, received_ns);
                    }
                    break;
                }
            }
        }
    }
}

/// A conformance-suite robot (`testing::side`) over the iceoryx2 link of run `ns`, as a
/// test thread runs it: how the suite's robots run in this crate's tests and in every
/// transport built on this one.
#[doc(hidden)]
pub fn conformance_robot(ns: &super::RunNamespace, robot: u32, log: &crate::testing::Log, stop: &AtomicBool) -> Result<End, RobotError> {
    let mut link = RobotLink::open(ns, crate::ids::RobotId(robot))?;
    let bus = CellBus::new(crate::testing::ROBOTS);
    let mut side = crate::testing::side(robot, log);
    let waits = Waits { patience: Duration::from_millis(200), set_wait: Duration::from_secs(10) };
    let map = crate::testing::map();
    run(&mut side, &mut link, Cells { map: &map, bus: &bus }, waits, stop, &|| true, None, None)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::ipc::WorldLink;
    use crate::ipc::testutil::scratch;
    use crate::testing::{self, Log, ROBOTS};

    #[test]
    fn the_iceoryx2_transport_passes_the_conformance_suite() {
        let scratch = scratch("conf", ROBOTS, 2);
        let ns = &scratch.0;
        let mut world = WorldLink::create(ns, || {}).expect("the world's link");
        let log = Log::default();
        let stop = AtomicBool::new(false);
        let (played, ends) = std::thread::scope(|scope| {
            let robots: Vec<_> = (0..ROBOTS)
                .map(|r| {
                    let (log, stop) = (&log, &stop);
                    scope.spawn(move || conformance_robot(ns, r, log, stop))
                })
                .collect();
            let played = testing::play(&mut world, &log, Duration::from_secs(20));
            // Watchdog: robots still waiting (the script failed) give up.
            if played.is_err() {
                stop.store(true, std::sync::atomic::Ordering::Relaxed);
            }
            let ends: Vec<_> = robots.into_iter().map(|t| t.join().expect("robot thread").map_err(|e| e.to_string())).collect();
            (played, ends)
        });
        played.unwrap_or_else(|e| panic!("{e}"));
        assert!(ends.iter().all(|e| matches!(e, Ok(End::Stopped))), "every robot ends at Stop: {ends:?}");
    }
}
