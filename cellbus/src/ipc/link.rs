//! The world <-> robot tick link.
//!
//! Robot i has two blackboards of its own, each one entry of one value, written in place:
//! `names::robot_down(i)`, which the world makes and writes (`DownWire`: its latest answer,
//! numbered by the request it answers) and only robot i reads, and `names::robot_up(i, k)`,
//! which robot i's k-th process makes and writes (`UpWire`: its latest request, numbered) and
//! only the world reads. The world opens a robot's `up` once the robot's reader shows on its
//! `down` (the robot makes its `up` first), so the world's set-up makes one blackboard per
//! robot, not two. A robot writes a request (hello, ready or its command) and counts itself on
//! the run's tick clock (`clock`); the world takes the requests it has not taken yet
//! (`collect`), holds each until it has the robot's next sample, writes the answers and, once
//! every robot has its answer, wakes them all through the clock. A robot thus maps only its
//! own two blackboards and the clock's three counters: no other robot's sample is ever in its
//! address space.
//!
//! No queue, no loan, no connection: a robot has one request out at a time (the protocol
//! answers every request before the robot sends the next), so one slot each way is enough.
//! This layout was measured against request-response per robot (the layout before it,
//! 1.7-2x the bare limit at N = 500) and publish-subscribe with a one-sample history both
//! ways: see README, "Performance".
//!
//! A writer that is killed keeps its entry for good (iceoryx2 0.10 does not give a dead
//! writer's entry back), so each process of a robot writes a blackboard of its own: when the
//! world finds a robot's process gone, it drops that process's `up` blackboard and says the
//! next incarnation's number in the robot's `down` value, where a restarted process looks
//! before it makes its own `up` (until the world has found the old one gone, the number is
//! the old one's, whose blackboard still exists, and the new process waits).
//!
//! Every wait blocks in the kernel (a futex, never a spin) and is bounded by a deadline or a
//! liveness check.

use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use iceoryx2::port::reader::{EntryHandle, Reader};
use iceoryx2::port::writer::{EntryHandleMut, Writer};
use iceoryx2::prelude::*;

use super::clock::{TickClock, Waited};
use super::names;
use super::run::RunNamespace;
use super::run::process_running;
use super::run::{Cause, now_ns};
use super::wire::{DownWire, ToRobotWire as ToRobot, ToWorldKind, ToWorldWire as ToWorld, UpWire};
use crate::ids::RobotId;
use crate::latency::{Hop, WorldHops};
use crate::protocol::{self, Gone, TransportError, WorldTransport};
use crate::relay::{BidRelay, RoundSet};

type Srv = ipc::Service;
/// The one key of every link blackboard.
type Key = u64;
const KEY: Key = 0;
type DownWriter = EntryHandleMut<Srv, Key, DownWire>;
type DownReader = EntryHandle<Srv, Key, DownWire>;
type UpWriter = EntryHandleMut<Srv, Key, UpWire>;
type UpReader = EntryHandle<Srv, Key, UpWire>;

/// What went wrong on the link; each names the robot or service it concerns.
#[derive(Debug, thiserror::Error)]
pub enum LinkError {
    /// The run's iceoryx2 configuration, a node or the tick clock cannot be made.
    #[error("iceoryx2 setup: {what}")]
    Setup {
        what: String,
        #[source]
        source: Cause,
    },
    #[error("cannot create or open `{service}`")]
    Service {
        service: String,
        #[source]
        source: Cause,
    },
    #[error(transparent)]
    Cell(#[from] super::cell::CellError),
    #[error("the world did not answer robot {robot} for {waited_ms} ms and its process is gone")]
    WorldGone { robot: u32, waited_ms: u64 },
    #[error(
        "robot {robot}'s link did not open within {waited_ms} ms: the world has not made its blackboards, or not named the \
         next incarnation for a new process of this robot (is the world running, and has it found the robot's previous process gone?)"
    )]
    NoLink {
        robot: u32,
        waited_ms: u64,
        #[source]
        source: Cause,
    },
    #[error("stopped by a signal")]
    Stopped,
}

pub(crate) fn node(ns: &RunNamespace, name: &str) -> Result<Node<Srv>, LinkError> {
    node_with(ns, name, None)
}

/// How long the world's `opener` node waits for a robot's `up` blackboard that is still being
/// made (the run's configuration waits 10 s, which a robot killed while it makes one would
/// cost the world): the look after is soon enough.
const OPEN_WAIT: Option<Duration> = Some(Duration::from_millis(5));

/// A node of the run; `creation_timeout` overrides how long an open waits for a service
/// still being made.
fn node_with(ns: &RunNamespace, name: &str, creation_timeout: Option<Duration>) -> Result<Node<Srv>, LinkError> {
    let setup = |what: String| move |e: names::NameError| LinkError::Setup { what, source: Box::new(e) };
    let mut config = ns.config().map_err(setup("the run's configuration".into()))?;
    if let Some(t) = creation_timeout {
        config.global.creation_timeout = t;
    }
    NodeBuilder::new()
        .name(&names::node(name).map_err(setup(format!("node `{name}`")))?)
        .config(&config)
        .signal_handling_mode(SignalHandlingMode::Disabled)
        .create::<Srv>()
        .map_err(|e| LinkError::Setup { what: format!("cannot create node `{name}`"), source: Box::new(e) })
}

/// A service name as iceoryx2 takes it.
fn service_name(name: &str) -> Result<ServiceName, LinkError> {
    names::service(name).map_err(|e| LinkError::Setup { what: format!("service `{name}`"), source: Box::new(e) })
}

// The one definition of a link blackboard's settings, used to create (the world) and to open
// (the robot). Nodes: the world, the robot's process and, for a moment, a new process of the
// robot while the world has not yet cleaned up after the old one. Readers likewise.
const BOARD_READERS: usize = 2;
const BOARD_NODES: usize = 3;

type Board = iceoryx2::service::port_factory::blackboard::PortFactory<Srv, Key>;

fn create_board<V: ZeroCopySend + Copy + std::fmt::Debug + 'static>(node: &Node<Srv>, name: &str, value: V) -> Result<Board, LinkError> {
    node.service_builder(&service_name(name)?)
        .blackboard_creator::<Key>()
        .max_readers(BOARD_READERS)
        .max_nodes(BOARD_NODES)
        .add::<V>(KEY, value)
        .create()
        .map_err(port_error(name))
}

fn open_board(node: &Node<Srv>, name: &str) -> Result<Board, LinkError> {
    node.service_builder(&service_name(name)?)
        .blackboard_opener::<Key>()
        .max_readers(BOARD_READERS)
        .max_nodes(BOARD_NODES)
        .open()
        .map_err(port_error(name))
}

/// What a failed call on the link service `name` becomes.
fn port_error<E: std::error::Error + Send + Sync + 'static>(name: &str) -> impl Fn(E) -> LinkError + '_ {
    move |e| LinkError::Service { service: name.to_string(), source: Box::new(e) }
}

/// The world's end of robot `robot`'s `down` blackboard: its one entry, to write. The writer
/// port itself is let go (the entry keeps the service), which saves the world an open file per
/// robot: at N = 2000 the world's files come close to what this machine allows.
fn world_down(node: &Node<Srv>, robot: RobotId) -> Result<(Board, DownWriter), LinkError> {
    let name = names::robot_down(robot);
    let board = create_board(node, &name, DownWire::empty(0))?;
    let writer = board.writer_builder().create().map_err(port_error(&name))?;
    let entry = writer.entry::<DownWire>(&KEY).map_err(port_error(&name))?;
    Ok((board, entry))
}

/// The world's end of the `up` blackboard of robot `robot`'s `incarnation`-th process, which
/// that process has made.
fn world_up(node: &Node<Srv>, robot: RobotId, incarnation: u32) -> Result<UpReader, LinkError> {
    let name = names::robot_up(robot, incarnation);
    let reader = open_board(node, &name)?.reader_builder().create().map_err(port_error(&name))?;
    reader.entry::<UpWire>(&KEY).map_err(port_error(&name))
}

/// The world's end: every robot's two blackboards, the cell services, and the tick clock.
/// It serves robots `first..first + count` (all robots of the run, or on a machine of a run
/// across several, that host's share); its slices (`waiting`, `answered`, `taken`) have one
/// entry per robot it serves, robot `first + i` at `i`.
pub struct WorldLink {
    _cells: super::cell::CellServices,
    /// The first robot served.
    first: u32,
    /// Holds every cell's auctioneer role, where the cells' bids cross to other hosts.
    gateway: Option<super::cell::CellGateway>,
    node: Node<Srv>,
    /// Opens the robots' `up` blackboards: its configuration waits only briefly for a
    /// blackboard still being made (see `OPEN_WAIT`).
    opener: Node<Srv>,
    /// Each robot's `down` blackboard (its reader count says the robot's process is there)
    /// and its entry.
    boards: Vec<Board>,
    down: Vec<DownWriter>,
    /// The `up` blackboard of each robot's current incarnation, once its process has made it.
    up: Vec<Option<UpReader>>,
    incarnation: Vec<u32>,
    /// The `seq` of the last request taken from each robot.
    taken: Vec<u64>,
    /// The request each robot waits to have answered.
    held: Vec<Option<ToWorld>>,
    answers: Vec<Option<ToRobot>>,
    clock: TickClock,
    /// Each robot's process id, from its latest message (0 until it has sent one).
    pids: Vec<u32>,
    /// Robots found dead, and when, not yet taken by `take_gone`; the first `cleaned` of them
    /// have had their resources removed.
    gone: Vec<(RobotId, Instant)>,
    cleaned: usize,
    /// A command's send stamp to the world taking it.
    command_hop: Hop,
}

impl std::fmt::Debug for WorldLink {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("WorldLink").field("robots", &self.down.len()).finish_non_exhaustive()
    }
}

/// How often a robot waiting for the world checks that the world process still runs. Each
/// check is a wake-up: at N = 2000, where a tick takes 30-50 ms, a 50 ms check woke most
/// robots a second time in many ticks (CPU per tick 98 ms against 66-76 ms at 100-200 ms).
/// At 100 ms, robots leave 0.12-0.14 s after their world's death.
const WORLD_CHECK: Duration = Duration::from_millis(100);
/// A wait that outlasts several checks (the robots wait while the others connect, or for the
/// first auction's bids) checks less and less often, doubling up to this: at N = 2000 the
/// robots that connected first wait about 2 s, which at 100 ms was some 40,000 wake-ups and
/// checks while the world still made the others' links and needed the CPU. A robot that gets
/// an answer checks every 100 ms again, so mid-run a dead world is still noticed as soon.
const WORLD_CHECK_LONG: Duration = Duration::from_secs(1);

/// A bounded wait slice, so a stop request is seen within this long.
const SLICE: Duration = Duration::from_millis(50);

/// How long a `collect` waits before it checks whether the robots it still awaits are alive,
/// and how often after that: a robot that died is found within this of its tick's start.
const LIVENESS_EVERY: Duration = Duration::from_millis(50);

/// The clock file in a run's root.
fn clock_path(ns: &RunNamespace) -> std::path::PathBuf {
    ns.root().join("clock")
}

impl WorldLink {
    /// Create the tick clock, every robot's link and every cell's bus services. Robots may
    /// start once the clock exists, which `started` is told: each then waits on the clock
    /// for its own `down` blackboard (`TickClock::wait_made`), so the robots make their own
    /// nodes and `up` blackboards while the world still makes the rest. The clock expects all
    /// N hellos.
    pub fn create(ns: &RunNamespace, started: impl FnOnce()) -> Result<WorldLink, LinkError> {
        WorldLink::create_for(ns, 0..ns.robots, false, started)
    }

    /// `create` for robots `robots` of the run only (a host's share of a run across
    /// machines). With `gateway`, the link also holds every cell's auctioneer role
    /// (`CellGateway`), before any robot can bid: the robots' bids come to it and it
    /// publishes the sets it is given (`BidRelay`), so that a cell whose members are on
    /// several hosts has one bid set.
    pub fn create_for(
        ns: &RunNamespace,
        robots: std::ops::Range<u32>,
        gateway: bool,
        started: impl FnOnce(),
    ) -> Result<WorldLink, LinkError> {
        let robots = robots.start.min(robots.end)..robots.end;
        let path = clock_path(ns);
        let clock = TickClock::create(&path)
            .map_err(|e| LinkError::Setup { what: format!("cannot create the tick clock `{}`", path.display()), source: Box::new(e) })?;
        clock.expect(robots.len() as u32);
        let node = node(ns, names::world_node())?;
        let opener = node_with(ns, &format!("{}-opener", names::world_node()), OPEN_WAIT)?;
        started();
        let n = robots.len();
        let mut boards = Vec::with_capacity(n);
        let mut down = Vec::with_capacity(n);
        for r in robots.clone() {
            let (board, entry) = world_down(&node, RobotId(r))?;
            boards.push(board);
            down.push(entry);
            clock.made(r + 1, robots.end);
        }
        // No robot joins a bus before its first sample, which comes after this returns.
        let bus = super::cell::CellBus::new(ns.robots);
        let cells = bus.create_services(&node, ns.cells)?;
        let gateway = if gateway { Some(bus.gateway(&node, ns.cells)?) } else { None };
        Ok(WorldLink {
            _cells: cells,
            first: robots.start,
            gateway,
            node,
            opener,
            boards,
            down,
            up: (0..n).map(|_| None).collect(),
            incarnation: vec![0; n],
            taken: vec![0; n],
            held: vec![None; n],
            answers: Vec::new(),
            clock,
            pids: vec![0; n],
            gone: Vec::new(),
            cleaned: 0,
            command_hop: Hop::default(),
        })
    }

    /// Wait until every robot with `waiting[i]` has sent a request `on` accepts, or until
    /// `deadline`, or until `stop` is set. `on(robot, message)` judges each request as it
    /// arrives; true clears `waiting[i]`. Every request is held, accepted or not, so no robot
    /// is ever left without an answer: a rejected one (late, from an earlier phase) is answered
    /// at the next `answer_all`, which brings that robot back into step. A robot whose
    /// request was rejected is no longer awaited (it will not send another). Returns how many
    /// awaited robots gave no accepted request. `waiting_still` is called at least every
    /// 50 ms while it waits (the world's heartbeat to the harness goes out from there).
    pub fn collect(
        &mut self,
        waiting: &mut [bool],
        missing: usize,
        deadline: Instant,
        stop: &AtomicBool,
        waiting_still: &mut dyn FnMut(),
        on: &mut dyn FnMut(RobotId, Option<&protocol::ToWorld>) -> bool,
    ) -> Result<usize, LinkError> {
        let mut target = missing as u32;
        let mut tally = Tally { missing, rejected: 0 };
        let mut looked = false;
        let started = Instant::now();
        let mut next_check = started + LIVENESS_EVERY;
        while tally.missing > 0 {
            if stop.load(Ordering::Relaxed) {
                return Err(LinkError::Stopped);
            }
            waiting_still();
            // Note the count before looking: a reply after this makes the wait return at once.
            let seen = self.clock.replies_now();
            let now = Instant::now();
            if seen >= target || now >= deadline {
                self.look(waiting, &mut tally, on);
                looked = true;
            }
            if tally.missing == 0 || now >= deadline {
                break;
            }
            if now >= next_check {
                next_check = now + LIVENESS_EVERY;
                // Still waiting: look once more, then give up on robots whose process is gone.
                self.look(waiting, &mut tally, on);
                let dead = self.sweep_dead(waiting);
                if dead > 0 {
                    self.clean_up_dead(dead);
                }
                tally.missing -= dead;
                target = target.saturating_sub(dead as u32);
                if tally.missing == 0 {
                    break;
                }
            }
            if let Waited::Interrupted = self.clock.wait_replies(seen, (deadline - now).min(SLICE).min(next_check - now)) {
                continue;
            }
        }
        if !looked {
            self.look(waiting, &mut tally, on);
        }
        Ok(tally.missing + tally.rejected)
    }

    /// Stop awaiting every awaited robot whose process is known and no longer running; they
    /// are kept for `take_gone`. Returns how many.
    fn sweep_dead(&mut self, waiting: &mut [bool]) -> usize {
        let mut dead = 0;
        for (id, w) in waiting.iter_mut().enumerate() {
            if *w && self.held[id].is_none() && self.pids[id] != 0 && !process_running(self.pids[id]) {
                *w = false;
                dead += 1;
                self.pids[id] = 0;
                self.gone.push((self.id(id), Instant::now()));
            }
        }
        dead
    }

    /// Check whether robot `robot`, which the world did not hear from this tick, still runs;
    /// if its process is gone it is kept for `take_gone`. (A robot is only awaited once it
    /// has asked; this finds one that vanished without asking again.)
    pub fn check_silent(&mut self, robot: RobotId) {
        let Some(id) = self.slot(robot) else { return };
        if self.held[id].is_none() && self.pids[id] != 0 && !process_running(self.pids[id]) {
            self.pids[id] = 0;
            self.gone.push((robot, Instant::now()));
        }
    }

    /// How many robots were found dead and not yet taken by `take_gone`.
    pub fn gone_pending(&self) -> usize {
        self.gone.len()
    }

    /// The robots found dead since the last call, with when, in the order found. A robot that
    /// sends a message again (a new process for the same id) is simply awaited again. What the
    /// dead left in the run's iceoryx2 resources is removed when they are found
    /// (`clean_up_dead`), so a dead auctioneer's hold on its cell's bid service is released
    /// and a live member takes the role (about 0.1 s at N = 500).
    pub fn take_gone(&mut self) -> Vec<(RobotId, Instant)> {
        let fresh = self.gone.len() - self.cleaned;
        if fresh > 0 {
            self.clean_up_dead(fresh);
        }
        self.cleaned = 0;
        std::mem::take(&mut self.gone)
    }

    /// Remove what dead nodes left in the run's iceoryx2 resources, and expect a new `up`
    /// blackboard for each robot found gone since the last clean-up. Done as soon as a
    /// `collect` finds robots dead, before the phase's answers go out, so on an auction tick
    /// a dead auctioneer's slot is free before the live members bid.
    fn clean_up_dead(&mut self, found: usize) {
        // Let go of the dead processes' blackboards first, and name each robot's next
        // incarnation: only then are the old boards removed with the dead nodes, so a new
        // process that makes the old number's board once it is gone reads the new number
        // after it (`current_incarnation`).
        for i in self.cleaned..self.gone.len() {
            let Some(id) = self.slot(self.gone[i].0) else { continue };
            self.up[id] = None;
            self.renew(id);
        }
        let state = self.node.try_cleanup_dead_nodes();
        self.cleaned = self.gone.len();
        tracing::info!(robots = found, cleanups = state.cleanups, failed = state.failed_cleanups, "removed the resources of dead robots");
    }

    /// Expect the `up` blackboard of robot `robot`'s next process (its old one is dropped by
    /// now), and say its number in the robot's `down` blackboard, where that process looks first (`open_arrived` opens it).
    fn renew(&mut self, id: usize) {
        let next = self.incarnation[id].wrapping_add(1);
        self.incarnation[id] = next;
        self.taken[id] = 0;
        self.down[id].update_with_copy(DownWire::empty(next));
    }

    /// Open the `up` blackboard of every robot whose process is there (it reads its `down`
    /// blackboard) and has not been opened yet. One that is not made yet is tried again at
    /// the next look.
    fn open_arrived(&mut self) {
        use iceoryx2::service::port_factory::PortFactory as _;
        for (id, up) in self.up.iter_mut().enumerate() {
            if up.is_none() && self.boards[id].dynamic_config().number_of_readers() > 0 {
                *up = world_up(&self.opener, RobotId(self.first + id as u32), self.incarnation[id]).ok();
            }
        }
    }

    /// Take the request of every robot that has a new one and is not held yet.
    fn look(&mut self, waiting: &mut [bool], tally: &mut Tally, on: &mut dyn FnMut(RobotId, Option<&protocol::ToWorld>) -> bool) {
        self.open_arrived();
        for (id, up) in self.up.iter().enumerate() {
            if self.held[id].is_some() {
                continue;
            }
            let Some(up) = up else { continue };
            let value = up.get();
            if value.seq == 0 || value.seq == self.taken[id] {
                continue;
            }
            self.taken[id] = value.seq;
            let message = value.message;
            if message.pid != 0 {
                self.pids[id] = message.pid;
            }
            if message.kind() == Some(ToWorldKind::Command) {
                self.command_hop.record(now_ns().saturating_sub(message.command.sent_ns));
            }
            let accepted = on(RobotId(self.first + id as u32), message.message().as_ref());
            self.held[id] = Some(message);
            if waiting[id] {
                waiting[id] = false;
                tally.missing -= 1;
                if !accepted {
                    tally.rejected += 1;
                }
            }
        }
    }

    /// Whether robot `robot` has a request waiting for an answer.
    pub fn holds(&self, robot: RobotId) -> bool {
        self.slot(robot).is_some_and(|i| self.held[i].is_some())
    }

    /// The robots this link serves.
    pub fn robots(&self) -> std::ops::Range<u32> {
        self.first..self.first + self.down.len() as u32
    }

    /// Where robot `robot` is in this link's slices, if it serves it.
    fn slot(&self, robot: RobotId) -> Option<usize> {
        robot.0.checked_sub(self.first).map(|i| i as usize).filter(|&i| i < self.down.len())
    }

    /// The robot at `i` of this link's slices.
    fn id(&self, i: usize) -> RobotId {
        RobotId(self.first + i as u32)
    }

    /// Answer held requests, then wake every robot: `answer(robot, request)` gives the answer,
    /// or None to keep that request held for a later phase. `answered[i]` says who was
    /// answered (and so will ask again); returns how many.
    pub fn answer_all(
        &mut self,
        answered: &mut [bool],
        answer: &dyn Fn(RobotId, Option<&protocol::ToWorld>) -> Option<protocol::ToRobot>,
    ) -> Result<usize, LinkError> {
        self.answers.clear();
        for (i, slot) in self.held.iter().enumerate() {
            let robot = RobotId(self.first + i as u32);
            let message = slot.as_ref().and_then(|request| answer(robot, request.message().as_ref()));
            self.answers.push(message.map(|m| ToRobot::new(robot, &m, now_ns())));
        }
        let count = self.answers.iter().filter(|a| a.is_some()).count();
        // Before any answer goes out, so no reply to it can be counted for the old phase.
        self.clock.expect(count as u32);
        for (i, slot) in self.held.iter_mut().enumerate() {
            answered[i] = false;
            let Some(message) = self.answers[i] else { continue };
            if slot.take().is_none() {
                continue;
            }
            self.down[i].update_with_copy(DownWire { answers: self.taken[i], up: self.incarnation[i], _pad: 0, message });
            answered[i] = true;
        }
        self.clock.wake_all();
        Ok(count)
    }
}

fn failed(e: LinkError) -> TransportError {
    match e {
        LinkError::Stopped => TransportError::Stopped,
        e => TransportError::Failed(Box::new(e)),
    }
}

impl WorldTransport for WorldLink {
    fn answer_all<F: Fn(RobotId, Option<&protocol::ToWorld>) -> Option<protocol::ToRobot> + Sync>(
        &mut self,
        answered: &mut [bool],
        answer: F,
    ) -> Result<usize, TransportError> {
        WorldLink::answer_all(self, answered, &answer).map_err(failed)
    }

    fn collect<A: Send, F: Fn(RobotId, Option<&protocol::ToWorld>) -> Option<A> + Sync>(
        &mut self,
        waiting: &mut [bool],
        missing: usize,
        deadline: Instant,
        stop: &AtomicBool,
        waiting_still: &mut dyn FnMut(),
        taken: &mut [Option<A>],
        accept: F,
    ) -> Result<usize, TransportError> {
        let first = self.first as usize;
        let on =
            &mut |robot: RobotId, m: Option<&protocol::ToWorld>| match (accept(robot, m), taken.get_mut(robot.index().wrapping_sub(first)))
            {
                (Some(a), Some(slot)) => {
                    *slot = Some(a);
                    true
                }
                (a, _) => a.is_some(),
            };
        WorldLink::collect(self, waiting, missing, deadline, stop, waiting_still, on).map_err(failed)
    }

    fn holds(&self, robot: RobotId) -> bool {
        WorldLink::holds(self, robot)
    }

    fn check_silent(&mut self, robot: RobotId) {
        WorldLink::check_silent(self, robot);
    }

    fn gone_pending(&self) -> usize {
        WorldLink::gone_pending(self)
    }

    fn take_gone(&mut self) -> Vec<Gone> {
        WorldLink::take_gone(self)
    }

    fn measured(&mut self, hops: &mut WorldHops) {
        hops.command.merge(&self.command_hop);
        self.command_hop = Hop::default();
    }
}

/// The link's gateway: what its robots bid, and the sets for them (a link made with
/// `gateway`; without one it has nothing to drain and refuses to publish).
impl BidRelay for WorldLink {
    fn drain_bids(&mut self, out: &mut Vec<crate::msg::Bid>) -> Result<(), TransportError> {
        match self.gateway.as_mut() {
            Some(g) => g.drain(out).map_err(|e| TransportError::Failed(Box::new(e))),
            None => Ok(()),
        }
    }

    fn publish_sets(&mut self, sets: &[RoundSet]) -> Result<(), TransportError> {
        let Some(g) = self.gateway.as_mut() else {
            return Err(TransportError::Failed("this world link holds no cell roles: make it with a gateway to publish sets".into()));
        };
        for set in sets {
            g.publish(set.cell, set.round, &set.bids).map_err(|e| TransportError::Failed(Box::new(e)))?;
        }
        Ok(())
    }
}

/// Counts of one `collect`.
struct Tally {
    missing: usize,
    rejected: usize,
}

/// How long a robot's process waits for the world to make its link (a restarted process:
/// until the world has found the previous one gone).
const OPEN_PATIENCE: Duration = Duration::from_secs(10);

/// A robot's end: its two blackboards and the tick clock.
pub struct RobotLink {
    robot: RobotId,
    node: Node<Srv>,
    down: DownReader,
    /// Kept: while it lives, the world knows this process is there (see `WorldLink::open_arrived`).
    _reader: Reader<Srv, Key>,
    up: UpWriter,
    /// Kept for its port tag, which is what the world's clean-up finds when this process dies.
    _writer: Writer<Srv, Key>,
    /// The number of the last request written (see `UpWire::seq`).
    seq: u64,
    clock: TickClock,
    /// The clock's generation when this robot last read an answer.
    seen: u32,
}

impl std::fmt::Debug for RobotLink {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("RobotLink").field("robot", &self.robot).field("seq", &self.seq).finish_non_exhaustive()
    }
}

/// Robot `robot`'s end of its `down` blackboard: its entry, to read.
fn robot_down(node: &Node<Srv>, robot: RobotId) -> Result<(Reader<Srv, Key>, DownReader), LinkError> {
    let name = names::robot_down(robot);
    let reader = open_board(node, &name)?.reader_builder().create().map_err(port_error(&name))?;
    let entry = reader.entry::<DownWire>(&KEY).map_err(port_error(&name))?;
    Ok((reader, entry))
}

/// Robot `robot`'s end of its `incarnation`-th `up` blackboard: the writer port and its entry.
fn robot_up(node: &Node<Srv>, robot: RobotId, incarnation: u32) -> Result<(Writer<Srv, Key>, UpWriter), LinkError> {
    let name = names::robot_up(robot, incarnation);
    let writer = create_board(node, &name, UpWire::empty())?.writer_builder().create().map_err(port_error(&name))?;
    let entry = writer.entry::<UpWire>(&KEY).map_err(port_error(&name))?;
    Ok((writer, entry))
}

/// Make what the world's current incarnation number for a robot (`read`, from its `down`
/// value) names, with `make`; `retry` says whether to try again after a failure (and
/// waits). Something made for a number the world replaced meanwhile is dropped and made
/// again: the world names the next incarnation before it removes the dead process's `up`
/// blackboard, so a process that read the old number just before could otherwise make that
/// board once it is removed, and wait on a board the world never reads.
fn current_incarnation<T>(
    read: impl Fn() -> u32,
    mut make: impl FnMut(u32) -> Result<T, LinkError>,
    retry: impl Fn(LinkError) -> Result<(), LinkError>,
) -> Result<(T, u32), LinkError> {
    loop {
        let incarnation = read();
        match make(incarnation) {
            Ok(made) if read() == incarnation => return Ok((made, incarnation)),
            // Replaced while it was made: dropped, and the new number's made.
            Ok(_) => {}
            Err(e) => retry(e)?,
        }
    }
}

impl RobotLink {
    /// Open robot `robot`'s link: the clock and the `down` blackboard, which the world has
    /// made, and this process's own `up` blackboard, which it makes. A new process of a robot
    /// whose previous process died waits (up to 10 s) until the world has found that and
    /// named the next incarnation.
    pub fn open(ns: &RunNamespace, robot: RobotId) -> Result<RobotLink, LinkError> {
        let node = node(ns, &names::robot_node(robot))?;
        let path = clock_path(ns);
        let clock = TickClock::open(&path)
            .map_err(|e| LinkError::Setup { what: format!("cannot open the tick clock `{}`", path.display()), source: Box::new(e) })?;
        let started = Instant::now();
        // The world makes the `down` blackboards in robot order while the robots start.
        if !clock.wait_made(robot.0, OPEN_PATIENCE) {
            return Err(LinkError::NoLink {
                robot: robot.0,
                waited_ms: started.elapsed().as_millis() as u64,
                source: "the world did not make this robot's blackboard".into(),
            });
        }
        let retry = |e: LinkError| {
            if started.elapsed() >= OPEN_PATIENCE {
                return Err(LinkError::NoLink { robot: robot.0, waited_ms: started.elapsed().as_millis() as u64, source: Box::new(e) });
            }
            std::thread::sleep(Duration::from_millis(2));
            Ok(())
        };
        let (reader, down) = loop {
            match robot_down(&node, robot) {
                Ok(opened) => break opened,
                Err(e) => retry(e)?,
            }
        };
        let ((writer, up), incarnation) = current_incarnation(|| down.get().up, |k| robot_up(&node, robot, k), retry)?;
        let seen = clock.now();
        Ok(RobotLink { robot, node, down, _reader: reader, up, _writer: writer, seq: u64::from(incarnation) << 32, clock, seen })
    }

    /// The robot's iceoryx2 node, for its cell bus.
    pub fn node(&self) -> &Node<Srv> {
        &self.node
    }

    /// Write `message` for the world and count it on the clock.
    pub fn send(&mut self, message: &protocol::ToWorld) {
        self.send_wire(ToWorld::new(message, now_ns()));
    }

    /// Write a wire message as it is, also one that breaks the protocol (the world's tests
    /// play a rogue robot with it).
    pub fn send_wire(&mut self, wire: ToWorld) {
        self.seq += 1;
        self.up.update_with_copy(UpWire { seq: self.seq, message: wire });
        self.clock.replied();
    }

    /// Wait for the world's answer to the last request: sleep on the clock until the world
    /// wakes the robots, then read. After each `patience` without a wake-up it asks
    /// `world_alive`, and gives up when the world is gone or `stop` is set.
    pub fn recv(&mut self, patience: Duration, stop: &AtomicBool, mut world_alive: impl FnMut() -> bool) -> Result<ToRobot, LinkError> {
        let started = Instant::now();
        let mut check = WORLD_CHECK;
        loop {
            // Short waits, so a world that died is noticed within about WORLD_CHECK (within
            // WORLD_CHECK_LONG in a long wait).
            let waited = self.clock.wait_generation(self.seen, patience.min(check));
            let generation = self.clock.now();
            let value = self.down.get();
            // A signal first, also when the answer is there: a signal sent before the world
            // answered (the harness's `exit` and `kill` faults) then ends the robot before
            // that tick however the robot was scheduled, so the tick it is lost in is the same
            // on every run.
            if stop.load(Ordering::Relaxed) {
                return Err(LinkError::Stopped);
            }
            if value.answers == self.seq {
                self.seen = generation;
                return Ok(value.message);
            }
            match waited {
                // Woken for answers that were not for this robot (it was late): wait for the next.
                Waited::Changed => self.seen = generation,
                Waited::TimedOut => {
                    if !world_alive() {
                        return Err(LinkError::WorldGone { robot: self.robot.0, waited_ms: started.elapsed().as_millis() as u64 });
                    }
                    check = (check * 2).min(WORLD_CHECK_LONG);
                }
                Waited::Interrupted => {}
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::cell::{Cell, RefCell};

    fn not_yet() -> LinkError {
        LinkError::NoLink { robot: 7, waited_ms: 0, source: "the old board is still there".into() }
    }

    #[test]
    fn a_board_made_for_an_incarnation_the_world_replaced_meanwhile_is_made_again_for_the_new_one() {
        // The world names incarnation 4 while the process makes 3's board (it read 3 just
        // before): 3's board is dropped and 4's made.
        let named = Cell::new(3u32);
        let made = RefCell::new(Vec::new());
        let make = |k: u32| {
            made.borrow_mut().push(k);
            if k == 3 {
                named.set(4);
            }
            Ok(k * 10)
        };
        let got = current_incarnation(|| named.get(), make, Err).expect("made");
        assert_eq!(got, (40, 4));
        assert_eq!(*made.borrow(), vec![3, 4]);
    }

    #[test]
    fn a_board_that_cannot_be_made_yet_is_tried_again_until_retry_gives_up() {
        // The dead process's board is still there until the world names 1: then 1's is made.
        let named = Cell::new(0u32);
        let tries = Cell::new(0);
        let make = |k: u32| if k == 1 { Ok(k) } else { Err(not_yet()) };
        let retry = |_: LinkError| {
            tries.set(tries.get() + 1);
            if tries.get() == 3 {
                named.set(1);
            }
            Ok(())
        };
        assert_eq!(current_incarnation(|| named.get(), make, retry).expect("made"), (1, 1));
        assert_eq!(tries.get(), 3);
        // A retry that gives up ends it with its error.
        let e = current_incarnation(|| 0, |_| Err::<u32, _>(not_yet()), Err).expect_err("gave up");
        assert!(matches!(e, LinkError::NoLink { robot: 7, .. }), "{e}");
    }
}
