//! The tick protocol, defined once: what the world and a robot say to each other each control
//! tick, and the robot's side of it as one state machine that every transport drives.
//!
//! Per tick k the world answers every robot that asked with its `ToRobot::Sample` (or `Idle`
//! when the world quarantined it). A robot that bid at the previous tick first gets that
//! auction's bid set from its cell's bus. On an auction tick it then says `Ready` (it has let
//! go of buses of cells it left) and waits for `Go`, which the world sends once every robot is
//! ready: that barrier is what makes the cell bus exact (`ipc::cell`). Then it steps its
//! controller, publishes its bid (auction ticks) and answers with its `Command`, which is also
//! its request for tick k + 1. At the end the world answers `Stop`.
//!
//! Stale and duplicate messages: the world answers every request it holds at the next tick,
//! so a robot that fell behind is back in step there; a robot that finds the world moved past
//! a barrier skips to the newer tick. Message faults (`fault`) are applied here, in the robot's
//! outgoing path, the same for every transport.
//!
//! `RobotSide` is the robot's half: a closed `Event` in, `Action`s out, no I/O. An agent
//! process loops over it on iceoryx2 (`ipc::robot`); the in-process run steps N of them in one
//! thread (`local::LocalSwarm`). `WorldTransport` is the world's half, which the one world
//! driver runs over either.

use std::sync::Arc;
use std::time::Instant;

use cellmap::{CellId, CellMap};

use crate::fault::{BidFate, CommandFate, Held, MessageFaults};
use crate::ids::RobotId;
use crate::msg::{Bid, Command, Sample};
use crate::schedule::Schedule;
use crate::trace::{BidOut, CommandOut, Trace};

/// The protocol's version. A robot says it in its `Hello`; a world refuses another.
pub const PROTOCOL_VERSION: u32 = 3;

/// World -> robot.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub enum ToRobot {
    /// Your sample for its tick: step and answer with a command.
    Sample(Sample),
    /// You have no sample at `tick` (the world quarantined you): answer, do not step.
    Idle { tick: u64 },
    /// Every robot is ready at auction tick `tick`: bid now.
    Go { tick: u64 },
    /// The run is over: end cleanly.
    Stop,
}

/// Robot -> world.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub enum ToWorld {
    /// The robot is connected and waits for its first sample.
    Hello { robot: RobotId, version: u32 },
    /// The robot has let go of stale cell buses at auction tick `tick`.
    Ready { robot: RobotId, tick: u64 },
    /// The robot's command for its tick.
    Command(Command),
}

impl ToWorld {
    /// The tick a message is about (0 for a hello).
    pub fn tick(&self) -> u64 {
        match self {
            ToWorld::Hello { .. } => 0,
            ToWorld::Ready { tick, .. } => *tick,
            ToWorld::Command(c) => c.tick,
        }
    }
}

/// What a controller decides in one step.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Decision {
    /// The control to hold until the next tick.
    pub command: Command,
    /// The bid to post to the robot's current cell, on auction ticks.
    pub bid: Option<Bid>,
}

/// A robot's decision making, as the protocol drives it: its own sample and the bid set of
/// the auction it took part in at the previous tick, in; a command and maybe a bid, out.
pub trait Decide {
    fn decide(&mut self, sample: &Sample, bids: &[Bid]) -> Decision;
}

/// What happens to a robot.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Event<'a> {
    /// The world said this.
    World(ToRobot),
    /// The bid set a `FetchSet` asked for; None when none came in time (the robot decides
    /// alone).
    Set(Option<&'a [Bid]>),
}

/// What a robot does, in order. The transport carries each out.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Action {
    /// Send this to the world.
    Send(ToWorld),
    /// Hand back (`Event::Set`) round `round`'s bid set of `cell`, the auction this robot bid
    /// in at the previous tick.
    FetchSet { cell: CellId, round: u64 },
    /// The robot is at `pos`: let go of the bus of a cell it is no longer in, at once on an
    /// auction tick (before the barrier), else at the next tick (its cell-mates may not have
    /// read a set it published yet). A transport without memberships ignores it.
    Locate { pos: [f64; 2], auction: bool },
    /// The world quarantined the robot: if it holds the auctioneer role of `pending`'s cell,
    /// publish that round's set (its bid still counts for its cell-mates), then let go of the
    /// bus at the next tick.
    Quarantined { pending: Option<(CellId, u64)> },
    /// Join `cell`'s bus (claiming the auctioneer role if nobody holds it) to bid there.
    Join(CellId),
    /// Publish a bid on the bus joined.
    Publish(Bid),
    /// A bid a delay fault held back, now due: publish it if still a member of its cell.
    PublishLate(Bid),
    /// Hold the next message back this many milliseconds (a delay fault on commands).
    Delay(u64),
    /// The run is over.
    Stopped,
}

/// A message the robot cannot take where it stands in the protocol.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("robot {robot}: the world sent {got} at tick {tick} where it should have sent {expected}")]
pub struct ProtocolError {
    pub robot: u32,
    pub tick: u64,
    pub got: &'static str,
    pub expected: &'static str,
}

fn name(m: &ToRobot) -> &'static str {
    match m {
        ToRobot::Sample(_) => "a sample",
        ToRobot::Idle { .. } => "idle",
        ToRobot::Go { .. } => "go",
        ToRobot::Stop => "stop",
    }
}

fn tick_of(m: &ToRobot) -> u64 {
    match m {
        ToRobot::Sample(s) => s.tick,
        ToRobot::Idle { tick } | ToRobot::Go { tick } => *tick,
        ToRobot::Stop => 0,
    }
}

/// Where a robot stands within a tick.
#[derive(Debug, Clone)]
enum Phase {
    /// Waiting for the world's next message.
    Waiting,
    /// Has its sample; waits for the bid set of (cell, round) it asked for.
    Set { sample: Sample, asked: (CellId, u64) },
    /// Ready at an auction tick; waits for `Go`.
    Go { sample: Sample },
    /// Quarantined, ready at an auction tick; waits for `Go`.
    IdleGo { tick: u64 },
    /// Told to stop.
    Stopped,
}

/// A robot's side of the protocol around its controller `C`. It knows what a robot may know:
/// its id, the cell map, the auction schedule and the message faults that hit it.
#[derive(Debug)]
pub struct RobotSide<C> {
    robot: RobotId,
    controller: C,
    map: Arc<CellMap>,
    schedule: Option<Schedule>,
    faults: Arc<MessageFaults>,
    phase: Phase,
    /// The auction this robot bid in at the previous tick: (cell, round).
    pending: Option<(CellId, u64)>,
    /// The bids of the set in hand this tick.
    bids: Vec<Bid>,
    held: Held,
    last_bid: Option<Bid>,
    actions: Vec<Action>,
    /// What it took and sent since the transport last drained it, when recording.
    trace: Option<Vec<Trace>>,
}

impl<C: Decide> RobotSide<C> {
    pub fn new(robot: RobotId, controller: C, map: Arc<CellMap>, schedule: Option<Schedule>, faults: Arc<MessageFaults>) -> RobotSide<C> {
        RobotSide {
            robot,
            controller,
            map,
            schedule,
            faults,
            phase: Phase::Waiting,
            pending: None,
            bids: Vec::new(),
            held: Held::default(),
            last_bid: None,
            actions: Vec::new(),
            trace: None,
        }
    }

    /// The same side, noting a `Trace` of every message it takes or sends (with what the
    /// message faults made of it) for the transport to drain (`drain_trace`) and record.
    pub fn tracing(mut self) -> Self {
        self.trace = Some(Vec::new());
        self
    }

    /// Whether the side noted anything since the last `drain_trace`.
    #[inline]
    pub fn traced(&self) -> bool {
        self.trace.as_ref().is_some_and(|t| !t.is_empty())
    }

    /// What the side noted since the last call (nothing when not tracing).
    pub fn drain_trace(&mut self) -> impl Iterator<Item = Trace> + '_ {
        self.trace.iter_mut().flat_map(|t| t.drain(..))
    }

    fn note(&mut self, trace: impl FnOnce() -> Trace) {
        if let Some(t) = self.trace.as_mut() {
            t.push(trace());
        }
    }

    pub fn robot(&self) -> RobotId {
        self.robot
    }

    /// Whether the world told this robot to stop.
    pub fn stopped(&self) -> bool {
        matches!(self.phase, Phase::Stopped)
    }

    /// The first message: the robot's hello.
    pub fn hello(&self) -> ToWorld {
        ToWorld::Hello { robot: self.robot, version: PROTOCOL_VERSION }
    }

    /// Take `event`; the actions to carry out, in order.
    pub fn handle(&mut self, event: Event<'_>) -> Result<&[Action], ProtocolError> {
        self.actions.clear();
        self.take(event)?;
        Ok(&self.actions)
    }

    /// `handle(Event::World(ToRobot::Sample(sample)))` for a transport without memberships
    /// (it ignores `Locate`), made cheap for the common tick: when the robot waits for its
    /// sample, fetches no bid set, is at no auction and has no message fault, nothing held
    /// back, and its controller does not bid, it steps the controller and gives the command
    /// to send, with no action list. Otherwise it gives the actions `handle` gives, less
    /// `Locate`, or `Quick::No` without doing anything, when only `handle` can take the
    /// sample. The same decisions and messages either way.
    pub fn quick(&mut self, sample: &Sample) -> Quick<'_> {
        let plain = matches!(self.phase, Phase::Waiting)
            && self.pending.is_none()
            && self.faults.is_empty()
            && self.held.is_empty()
            && !self.is_auction(sample.tick);
        if !plain {
            return Quick::No;
        }
        self.bids.clear();
        self.note(|| Trace::Sample(*sample));
        let out = self.controller.decide(sample, &self.bids);
        if out.bid.is_none() {
            self.note(|| Trace::Command { command: out.command, fate: CommandOut::Sent });
            return Quick::Send(out.command);
        }
        self.actions.clear();
        self.finish(sample, out);
        Quick::Acted(&self.actions)
    }

    fn take(&mut self, event: Event<'_>) -> Result<(), ProtocolError> {
        let robot = self.robot;
        match (std::mem::replace(&mut self.phase, Phase::Waiting), event) {
            (Phase::Stopped, _) => {
                self.phase = Phase::Stopped;
                Ok(())
            }
            (_, Event::World(ToRobot::Stop)) => {
                self.phase = Phase::Stopped;
                self.actions.push(Action::Stopped);
                Ok(())
            }
            (Phase::Waiting, Event::World(ToRobot::Sample(sample))) => {
                self.bids.clear();
                self.note(|| Trace::Sample(sample));
                match self.pending.take() {
                    Some((cell, round)) => {
                        self.phase = Phase::Set { sample, asked: (cell, round) };
                        self.actions.push(Action::FetchSet { cell, round });
                    }
                    None => self.after_set(sample),
                }
                Ok(())
            }
            (Phase::Waiting, Event::World(ToRobot::Idle { tick })) => {
                self.note(|| Trace::Idle { tick });
                self.actions.push(Action::Quarantined { pending: self.pending.take() });
                if self.is_auction(tick) {
                    self.actions.push(Action::Send(ToWorld::Ready { robot, tick }));
                    self.phase = Phase::IdleGo { tick };
                } else {
                    self.quiet(tick);
                }
                Ok(())
            }
            (Phase::Set { sample, asked: (cell, round) }, Event::Set(set)) => {
                if let Some(bids) = set {
                    self.bids.extend_from_slice(bids);
                }
                // An empty set and none at all are one to the controller (and to the two
                // transports: in memory an empty round delivers an empty set, over iceoryx2
                // none): both are noted as none.
                self.note(|| Trace::Set { tick: sample.tick, cell, round, bids: set.filter(|b| !b.is_empty()).map(<[Bid]>::to_vec) });
                self.after_set(sample);
                Ok(())
            }
            (Phase::Go { sample }, Event::World(ToRobot::Go { .. })) => {
                self.step(sample);
                Ok(())
            }
            (Phase::IdleGo { tick }, Event::World(ToRobot::Go { .. })) => {
                self.quiet(tick);
                Ok(())
            }
            // Too late for this tick's barrier: the world has moved on. Skip the tick (no step,
            // no bid) and take the new one.
            (Phase::Go { sample, .. }, Event::World(m @ (ToRobot::Sample(_) | ToRobot::Idle { .. }))) => {
                tracing::warn!(robot = robot.0, tick = sample.tick, "missed the auction barrier; skipping to tick {}", tick_of(&m));
                self.take(Event::World(m))
            }
            (Phase::IdleGo { .. }, Event::World(m @ (ToRobot::Sample(_) | ToRobot::Idle { .. }))) => self.take(Event::World(m)),
            (phase, Event::World(m)) => {
                let expected = match phase {
                    Phase::Go { .. } | Phase::IdleGo { .. } => "go",
                    _ => "a sample",
                };
                self.phase = phase;
                Err(ProtocolError { robot: robot.0, tick: tick_of(&m), got: name(&m), expected })
            }
            (phase, Event::Set(_)) => {
                // A set nobody asked for: nothing to do with it.
                self.phase = phase;
                Ok(())
            }
        }
    }

    /// Answer a tick without a step: no control.
    fn quiet(&mut self, tick: u64) {
        let command = Command::quiet(self.robot, tick);
        self.note(|| Trace::Command { command, fate: CommandOut::Sent });
        self.actions.push(Action::Send(ToWorld::Command(command)));
    }

    fn is_auction(&self, tick: u64) -> bool {
        self.schedule.is_some_and(|s| s.is_auction(tick))
    }

    /// The set is in hand: leave stale buses, then the barrier on auction ticks, else step.
    fn after_set(&mut self, sample: Sample) {
        let auction = self.is_auction(sample.tick);
        self.actions.push(Action::Locate { pos: sample.pos, auction });
        if auction {
            self.actions.push(Action::Send(ToWorld::Ready { robot: self.robot, tick: sample.tick }));
            self.phase = Phase::Go { sample };
        } else {
            self.step(sample);
        }
    }

    fn step(&mut self, sample: Sample) {
        let out = self.controller.decide(&sample, &self.bids);
        self.finish(&sample, out);
    }

    /// What a step does after its controller decided `out`: the bids and the command out,
    /// through the message faults.
    fn finish(&mut self, sample: &Sample, out: Decision) {
        let tick = sample.tick;
        for late in self.held.take_due(tick) {
            self.note(|| Trace::Bid { tick, bid: late, fate: BidOut::Late });
            self.actions.push(Action::PublishLate(late));
        }
        if let Some(bid) = out.bid
            && self.faults.partitioned(bid.cell.0, tick)
        {
            self.note(|| Trace::Bid { tick, bid, fate: BidOut::Partitioned });
        }
        if let Some(bid) = out.bid
            && !self.faults.partitioned(bid.cell.0, tick)
        {
            self.actions.push(Action::Join(bid.cell));
            let fate = self.faults.bid(self.robot, bid.cell.0, tick);
            self.note(|| Trace::Bid {
                tick,
                bid,
                fate: match fate {
                    BidFate::Send => BidOut::Sent,
                    BidFate::Drop => BidOut::Dropped,
                    BidFate::Delay(k) => BidOut::Delayed(k),
                    BidFate::Duplicate => BidOut::Duplicated,
                    BidFate::Reorder => BidOut::Reordered,
                },
            });
            let copies = match fate {
                BidFate::Drop => 0,
                BidFate::Delay(k) => {
                    self.held.hold(bid, tick + k);
                    0
                }
                BidFate::Duplicate => 2,
                BidFate::Send | BidFate::Reorder => 1,
            };
            for _ in 0..copies {
                self.actions.push(Action::Publish(bid));
            }
            if let (BidFate::Reorder, Some(previous)) = (fate, self.last_bid) {
                self.note(|| Trace::Bid { tick, bid: previous, fate: BidOut::Again });
                self.actions.push(Action::Publish(previous));
            }
            self.last_bid = Some(bid);
            self.pending = Some((bid.cell, bid.round));
        }
        let mut command = out.command;
        // Where the command is sent from: only a fault on commands asks.
        let here = if self.faults.is_empty() { None } else { self.map.locate(cellmap::Point::new(sample.pos[0], sample.pos[1])) };
        let fate = match self.faults.command(self.robot, here.map(|c| c.0), tick) {
            CommandFate::Send => CommandOut::Sent,
            // It reaches the world unusable (a past tick): a miss, and the world answers at
            // the next tick as after any late command.
            CommandFate::Spoil => {
                command.tick = tick.wrapping_sub(1);
                CommandOut::Spoiled
            }
            CommandFate::Delay(ms) => {
                self.actions.push(Action::Delay(ms));
                CommandOut::Delayed(ms)
            }
        };
        self.note(|| Trace::Command { command: out.command, fate });
        self.actions.push(Action::Send(ToWorld::Command(command)));
    }
}

/// What `RobotSide::quick` did with a sample.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Quick<'a> {
    /// A plain tick: send this command, nothing else to do.
    Send(Command),
    /// Carry out these actions (`handle`'s, less `Locate`).
    Acted(&'a [Action]),
    /// Not a plain tick: nothing was done; `handle` the sample.
    No,
}

/// A robot the world found gone, and when.
pub type Gone = (RobotId, Instant);

/// The world's half of the protocol, as the world driver uses it: requests held per robot,
/// answered all at once each phase.
pub trait WorldTransport {
    /// Answer held requests, then wake the robots: `answer(robot, request)` gives the answer,
    /// or None to keep that request held for a later phase (the request is None where the
    /// robot sent something that is no message of the protocol). `answered[i]` says who was
    /// answered (and so will send again); returns how many. `answer` depends on its
    /// arguments alone (it may be called from several threads, in any order).
    fn answer_all<F: Fn(RobotId, Option<&ToWorld>) -> Option<ToRobot> + Sync>(
        &mut self,
        answered: &mut [bool],
        answer: F,
    ) -> Result<usize, TransportError>;

    /// Wait until every robot with `waiting[i]` has sent a message `accept` takes, or until
    /// `deadline`, or until `stop` is set (`TransportError::Stopped`). `accept(robot,
    /// message)` judges each message: `Some(a)` takes it, and `taken[robot]` becomes `Some(a)`
    /// (the slots of robots that sent nothing taken are left as they were); `None` does not.
    /// Every message is held, taken or not; a robot whose message was not taken is no longer
    /// awaited. Robots found gone stop being awaited. `accept` depends on its arguments alone
    /// (it may be called from several threads, in any order). `waiting_still` is called at
    /// least every 50 ms while it waits. Returns how many awaited robots gave no taken message.
    #[allow(clippy::too_many_arguments)]
    fn collect<A: Send, F: Fn(RobotId, Option<&ToWorld>) -> Option<A> + Sync>(
        &mut self,
        waiting: &mut [bool],
        missing: usize,
        deadline: Instant,
        stop: &std::sync::atomic::AtomicBool,
        waiting_still: &mut dyn FnMut(),
        taken: &mut [Option<A>],
        accept: F,
    ) -> Result<usize, TransportError>;

    /// Whether every robot answers the moment it is asked (the robots are in memory): then
    /// `answer_collect` is one pass, and a driver uses it where nothing comes between the
    /// answers and the replies.
    const ANSWERS_AT_ONCE: bool = false;

    /// `answer_all`, then `collect` of the robots it answered; returns (answered, missing).
    /// A transport whose robots answer at once does both robot by robot, in one pass.
    #[allow(clippy::too_many_arguments)]
    fn answer_collect<A: Send, F, G>(
        &mut self,
        waiting: &mut [bool],
        answer: F,
        deadline: Instant,
        stop: &std::sync::atomic::AtomicBool,
        waiting_still: &mut dyn FnMut(),
        taken: &mut [Option<A>],
        accept: G,
    ) -> Result<(usize, usize), TransportError>
    where
        F: Fn(RobotId, Option<&ToWorld>) -> Option<ToRobot> + Sync,
        G: Fn(RobotId, Option<&ToWorld>) -> Option<A> + Sync,
    {
        let answered = self.answer_all(waiting, answer)?;
        let missing = self.collect(waiting, answered, deadline, stop, waiting_still, taken, accept)?;
        Ok((answered, missing))
    }

    /// How `answer_collect_then` splits `robots` robots into lanes: this many consecutive
    /// robots each, the last maybe fewer (None: one lane of all).
    fn lane_len(&self, _robots: usize) -> Option<usize> {
        None
    }

    /// `answer_collect` with the caller's own work for each robot done in the same pass:
    /// `parts` holds that work, one part per lane of `lane_len`. A robot of lane c is
    /// answered with `answer(&parts[c], robot, request)`; once its reply is judged,
    /// `then(&mut parts[c], robot, taken)` is called with what `taken[robot]` holds, for
    /// every robot of the lane in robot order, answered or not. It does not stop midway on
    /// `stop`, so that `then` runs for every robot or, on an error, the run is given up.
    /// A transport whose robots answer at once does it robot by robot, each lane on one
    /// thread; this default answers all, collects, then calls `then` robot by robot.
    #[allow(clippy::too_many_arguments)]
    fn answer_collect_then<A: Send, P: Send + Sync, F, G, H>(
        &mut self,
        waiting: &mut [bool],
        parts: &mut [P],
        answer: F,
        deadline: Instant,
        stop: &std::sync::atomic::AtomicBool,
        waiting_still: &mut dyn FnMut(),
        taken: &mut [Option<A>],
        accept: G,
        then: H,
    ) -> Result<(usize, usize), TransportError>
    where
        F: Fn(&P, RobotId, Option<&ToWorld>) -> Option<ToRobot> + Sync,
        G: Fn(RobotId, Option<&ToWorld>) -> Option<A> + Sync,
        H: Fn(&mut P, RobotId, Option<&A>) + Sync,
    {
        let len = self.lane_len(taken.len()).unwrap_or(usize::MAX).max(1);
        let lanes = taken.len().div_ceil(len).max(1);
        if parts.len() != lanes {
            return Err(TransportError::Failed(Box::new(LaneMismatch { parts: parts.len(), lanes })));
        }
        let shared = &*parts;
        let answered =
            self.answer_all(waiting, |robot, request| shared.get(robot.index() / len).and_then(|p| answer(p, robot, request)))?;
        let missing = self.collect(waiting, answered, deadline, stop, waiting_still, taken, accept)?;
        for (i, t) in taken.iter().enumerate() {
            if let Some(part) = parts.get_mut(i / len) {
                then(part, RobotId(i as u32), t.as_ref());
            }
        }
        Ok((answered, missing))
    }

    /// Whether robot `robot` has a message held.
    fn holds(&self, robot: RobotId) -> bool;

    /// Check a robot the world did not hear from this tick: if it is gone it is kept for
    /// `take_gone`.
    fn check_silent(&mut self, robot: RobotId);

    /// How many robots were found gone and not yet taken.
    fn gone_pending(&self) -> usize;

    /// The robots found gone since the last call, in the order found.
    fn take_gone(&mut self) -> Vec<Gone>;

    /// This tick is over (every command is in): what was posted on the cell buses becomes what
    /// is delivered at the next tick, where the transport does not do that itself.
    fn end_tick(&mut self) {}

    /// Add what the transport measured of the world's hops (the command hop) to `hops`.
    fn measured(&mut self, _hops: &mut crate::latency::WorldHops) {}

    /// Carry out a fault of the hosts a run across machines spans, before a tick: the robots
    /// it hit (which `take_gone` then gives, found when they were), or None where the
    /// transport spans no such host (a transport of one machine spans none).
    fn host_fault(&mut self, _fault: HostFault) -> Result<Option<Vec<RobotId>>, TransportError> {
        Ok(None)
    }
}

/// A fault of a host of a run across machines (hosts numbered from 1, as `--host` gives them).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum HostFault {
    /// The host's daemon and its robots die at once, as when the machine fails.
    Kill { host: u32 },
    /// Nothing of the run crosses between the host and the others from this tick on (the
    /// hit robots are the host's, none of them gone) ...
    Partition { host: u32 },
    /// ... until this tick: the partition heals (partitions of one host nest).
    Heal { host: u32 },
    /// Every message between the world's side and the host takes `ms` milliseconds more,
    /// each way, from this tick on (the longest of a host's delays in force holds) ...
    Delay { host: u32, ms: u64 },
    /// ... until this tick: that delay ends.
    DelayEnd { host: u32, ms: u64 },
}

/// Why the world's half of a transport failed.
#[derive(Debug, thiserror::Error)]
pub enum TransportError {
    /// A signal asked the run to stop.
    #[error("stopped by a signal")]
    Stopped,
    /// The transport itself failed.
    #[error(transparent)]
    Failed(Box<dyn std::error::Error + Send + Sync>),
}

/// The caller's work for a tick came in another number of parts than the transport has
/// lanes of robots (`WorldTransport::answer_collect_then`).
#[derive(Debug, thiserror::Error)]
#[error("the world's work for the tick came in {parts} parts for {lanes} lanes of robots: split it by `lane_len`")]
pub struct LaneMismatch {
    pub parts: usize,
    pub lanes: usize,
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::msg::Mode;
    use crate::testing;

    /// Bids at every tick that is a multiple of 3, auction or not: a user's policy may.
    #[derive(Debug)]
    struct Eager(RobotId);

    impl Decide for Eager {
        fn decide(&mut self, sample: &Sample, bids: &[Bid]) -> Decision {
            let u = [sample.pos[0] * 0.01 + bids.len() as f64, f64::from(self.0.0)];
            let command = Command { robot: self.0, tick: sample.tick, mode: Mode::StayActive, u };
            let bid = sample.tick.is_multiple_of(3).then_some(Bid {
                robot: self.0,
                cell: CellId(0),
                tick: sample.tick,
                round: sample.tick,
                distance: 1.0,
            });
            Decision { command, bid }
        }
    }

    fn side(robot: u32) -> RobotSide<Eager> {
        let schedule = Schedule::of(4, 2);
        RobotSide::new(RobotId(robot), Eager(RobotId(robot)), testing::map(), Some(schedule), Arc::new(MessageFaults::default()))
    }

    /// What the side sends and publishes for `event`, its memberships left out.
    fn outcome(actions: &[Action]) -> Vec<Action> {
        actions.iter().filter(|a| !matches!(a, Action::Locate { .. })).copied().collect()
    }

    #[test]
    fn the_quick_path_sends_and_publishes_what_handle_does_and_declines_every_other_tick() {
        let (mut slow, mut quick) = (side(1), side(1));
        let (mut quick_ticks, mut acted, mut declined) = (0, 0, 0);
        for tick in 0..24u64 {
            let sample = Sample { robot: RobotId(1), tick, t: tick as f64 * 0.1, pos: [5.0 + tick as f64, 10.0], flow: [0.0, 1.0] };
            let set = [Bid { robot: RobotId(0), cell: CellId(0), tick, round: tick, distance: 2.0 }];
            // Each side through its tick: the bid set where one is asked for, `Go` on auction
            // ticks; the quick side takes the sample through `quick` first.
            let run = |side: &mut RobotSide<Eager>, first: Option<Vec<Action>>| {
                let mut sent = Vec::new();
                let mut next = match first {
                    Some(actions) => actions,
                    None => outcome(side.handle(Event::World(ToRobot::Sample(sample))).expect("a sample")),
                };
                loop {
                    let mut follow = None;
                    for a in &next {
                        match a {
                            Action::FetchSet { .. } => follow = Some(Event::Set(Some(&set[..]))),
                            Action::Send(ToWorld::Ready { .. }) => follow = Some(Event::World(ToRobot::Go { tick })),
                            _ => {}
                        }
                    }
                    sent.extend(next.iter().filter(|a| !matches!(a, Action::FetchSet { .. })).copied());
                    match follow {
                        Some(event) => next = outcome(side.handle(event).expect("the protocol")),
                        None => return sent,
                    }
                }
            };
            let want = run(&mut slow, None);
            let first = match quick.quick(&sample) {
                Quick::Send(command) => {
                    quick_ticks += 1;
                    vec![Action::Send(ToWorld::Command(command))]
                }
                Quick::Acted(actions) => {
                    acted += 1;
                    actions.to_vec()
                }
                Quick::No => {
                    declined += 1;
                    outcome(quick.handle(Event::World(ToRobot::Sample(sample))).expect("a sample"))
                }
            };
            let got = run(&mut quick, Some(first));
            assert_eq!(got, want, "tick {tick}");
        }
        assert!(quick_ticks > 0 && acted > 0 && declined > 0, "every path taken: {quick_ticks} / {acted} / {declined}");
    }
}
