//! The world <-> robot tick link.
//!
//! Robot i has its own request-response service `names::robot_link(i)`: the robot is its one
//! client, the world its one server. A robot sends a request (`ToWorld`: hello, ready or its
//! command) and counts itself on the run's tick clock (`clock`); the world holds the request
//! (`ActiveRequest`) until it has the robot's next sample, responds with it (`ToRobot`) and,
//! once every robot has its response, wakes them all through the clock. A robot thus maps
//! only its own link's segments and the clock's three counters: no other robot's sample is
//! ever in its address space.
//!
//! Every wait blocks in the kernel (a futex, never a spin) and is bounded by a deadline or a
//! liveness check.

use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use iceoryx2::active_request::ActiveRequest;
use iceoryx2::pending_response::PendingResponse;
use iceoryx2::port::client::Client;
use iceoryx2::port::server::Server;
use iceoryx2::prelude::*;
use iceoryx2::service::port_factory::request_response::PortFactory as RrFactory;

use super::clock::{TickClock, Waited};
use super::names;
use super::run::RunNamespace;
use super::run::process_running;
use super::run::{Cause, now_ns};
use super::wire::{ToRobotWire as ToRobot, ToWorldKind, ToWorldWire as ToWorld};
use crate::ids::RobotId;
use crate::latency::{Hop, WorldHops};
use crate::protocol::{self, Gone, TransportError, WorldTransport};

type Srv = ipc::Service;
type LinkFactory = RrFactory<Srv, ToWorld, (), ToRobot, ()>;
type LinkServer = Server<Srv, ToWorld, (), ToRobot, ()>;
type Held = ActiveRequest<Srv, ToWorld, (), ToRobot, ()>;
type LinkClient = Client<Srv, ToWorld, (), ToRobot, ()>;
type Pending = PendingResponse<Srv, ToWorld, (), ToRobot, ()>;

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
    #[error("cannot send on `{service}`")]
    Send {
        service: String,
        #[source]
        source: Cause,
    },
    #[error("cannot receive on `{service}`")]
    Receive {
        service: String,
        #[source]
        source: Cause,
    },
    #[error(transparent)]
    Cell(#[from] super::cell::CellError),
    #[error("the world did not answer robot {robot} for {waited_ms} ms and its process is gone")]
    WorldGone { robot: u32, waited_ms: u64 },
    #[error("the world's server did not take robot {robot}'s request within {waited_ms} ms")]
    NoServer { robot: u32, waited_ms: u64 },
    #[error("stopped by a signal")]
    Stopped,
}

pub(crate) fn node(ns: &RunNamespace, name: &str) -> Result<Node<Srv>, LinkError> {
    let setup = |what: String| move |e: names::NameError| LinkError::Setup { what, source: Box::new(e) };
    let config = ns.config().map_err(setup("the run's configuration".into()))?;
    NodeBuilder::new()
        .name(&names::node(name).map_err(setup(format!("node `{name}`")))?)
        .config(&config)
        .signal_handling_mode(SignalHandlingMode::Disabled)
        .create::<Srv>()
        .map_err(|e| LinkError::Setup { what: format!("cannot create node `{name}`"), source: Box::new(e) })
}

/// The one definition of a robot link's settings, used to create (world) and open (robot).
fn link_service(node: &Node<Srv>, robot: RobotId, create: bool) -> Result<LinkFactory, LinkError> {
    let name = names::robot_link(robot);
    let service = names::service(&name).map_err(|e| LinkError::Setup { what: format!("service `{name}`"), source: Box::new(e) })?;
    let builder = node
        .service_builder(&service)
        .request_response::<ToWorld, ToRobot>()
        .max_clients(1)
        .max_servers(1)
        .max_nodes(2)
        // One request is in flight per tick, but the robot may see its response and send the
        // next request before the world has let go of the one it answered: room for that (and
        // `RobotLink::send` retries should the server still be full). Every buffer is at its
        // smallest: larger ones cost time on every send and receive (measured).
        .max_active_requests_per_client(2)
        .max_response_buffer_size(1)
        .max_loaned_requests(1)
        .max_borrowed_responses_per_pending_response(1)
        .enable_fire_and_forget_requests(false);
    let made: Result<LinkFactory, Cause> =
        if create { builder.create().map_err(|e| Box::new(e) as Cause) } else { builder.open().map_err(|e| Box::new(e) as Cause) };
    made.map_err(|source| LinkError::Service { service: name, source })
}

/// The world's end: a server per robot, the cell services, and the tick clock.
pub struct WorldLink {
    _cells: super::cell::CellServices,
    node: Node<Srv>,
    servers: Vec<LinkServer>,
    held: Vec<Option<Held>>,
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
        f.debug_struct("WorldLink").field("robots", &self.servers.len()).finish_non_exhaustive()
    }
}

/// How often a robot waiting for the world checks that the world process still runs. Each
/// check is a wake-up: at N = 2000, where a tick takes 30-50 ms, a 50 ms check woke most
/// robots a second time in many ticks (CPU per tick 98 ms against 66-76 ms at 100-200 ms).
/// At 100 ms, robots leave 0.12-0.14 s after their world's death.
const WORLD_CHECK: Duration = Duration::from_millis(100);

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
    /// Create every robot's link, every cell's bus services and the tick clock. Robots may
    /// connect once this returns; the clock expects all N hellos.
    pub fn create(ns: &RunNamespace) -> Result<WorldLink, LinkError> {
        let node = node(ns, names::world_node())?;
        let mut servers = Vec::with_capacity(ns.robots as usize);
        for r in 0..ns.robots {
            let service = link_service(&node, RobotId(r), true)?;
            let server = service
                .server_builder()
                .max_loaned_responses_per_request(1)
                .create()
                .map_err(|e| LinkError::Service { service: names::robot_link(RobotId(r)), source: Box::new(e) })?;
            servers.push(server);
        }
        let held = (0..ns.robots).map(|_| None).collect();
        let cells = super::cell::CellBus::new(ns.robots).create_services(&node, ns.cells)?;
        let path = clock_path(ns);
        let clock = TickClock::create(&path)
            .map_err(|e| LinkError::Setup { what: format!("cannot create the tick clock `{}`", path.display()), source: Box::new(e) })?;
        clock.expect(ns.robots);
        let pids = vec![0; ns.robots as usize];
        Ok(WorldLink {
            _cells: cells,
            node,
            servers,
            held,
            answers: Vec::new(),
            clock,
            pids,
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
                self.look(waiting, &mut tally, on)?;
                looked = true;
            }
            if tally.missing == 0 || now >= deadline {
                break;
            }
            if now >= next_check {
                next_check = now + LIVENESS_EVERY;
                // Still waiting: look once more, then give up on robots whose process is gone.
                self.look(waiting, &mut tally, on)?;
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
            self.look(waiting, &mut tally, on)?;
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
                self.gone.push((RobotId(id as u32), Instant::now()));
            }
        }
        dead
    }

    /// Check whether robot `robot`, which the world did not hear from this tick, still runs;
    /// if its process is gone it is kept for `take_gone`. (A robot is only awaited once it
    /// has asked; this finds one that vanished without asking again.)
    pub fn check_silent(&mut self, robot: RobotId) {
        let id = robot.index();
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

    /// Remove what dead nodes left in the run's iceoryx2 resources. Done as soon as a
    /// `collect` finds robots dead, before the phase's answers go out, so on an auction tick
    /// a dead auctioneer's slot is free before the live members bid.
    fn clean_up_dead(&mut self, found: usize) {
        let state = self.node.try_cleanup_dead_nodes();
        self.cleaned = self.gone.len();
        tracing::info!(robots = found, cleanups = state.cleanups, failed = state.failed_cleanups, "removed the resources of dead robots");
    }

    /// Take the request of every robot that has one and is not held yet.
    fn look(
        &mut self,
        waiting: &mut [bool],
        tally: &mut Tally,
        on: &mut dyn FnMut(RobotId, Option<&protocol::ToWorld>) -> bool,
    ) -> Result<(), LinkError> {
        for (id, server) in self.servers.iter().enumerate() {
            if self.held[id].is_some() {
                continue;
            }
            let request =
                server.receive().map_err(|e| LinkError::Receive { service: names::robot_link(RobotId(id as u32)), source: Box::new(e) })?;
            let Some(request) = request else { continue };
            let message = *request.payload();
            if message.pid != 0 {
                self.pids[id] = message.pid;
            }
            if message.kind() == Some(ToWorldKind::Command) {
                self.command_hop.record(now_ns().saturating_sub(message.command.sent_ns));
            }
            let accepted = on(RobotId(id as u32), message.message().as_ref());
            self.held[id] = Some(request);
            if waiting[id] {
                waiting[id] = false;
                tally.missing -= 1;
                if !accepted {
                    tally.rejected += 1;
                }
            }
        }
        Ok(())
    }

    /// Whether robot `robot` has a request waiting for an answer.
    pub fn holds(&self, robot: RobotId) -> bool {
        self.held.get(robot.index()).is_some_and(Option::is_some)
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
            let robot = RobotId(i as u32);
            let message = slot.as_ref().and_then(|request| answer(robot, request.payload().message().as_ref()));
            self.answers.push(message.map(|m| ToRobot::new(robot, &m, now_ns())));
        }
        let count = self.answers.iter().filter(|a| a.is_some()).count();
        // Before any answer goes out, so no reply to it can be counted for the old phase.
        self.clock.expect(count as u32);
        for (i, slot) in self.held.iter_mut().enumerate() {
            answered[i] = false;
            let Some(message) = self.answers[i] else { continue };
            let Some(request) = slot.take() else { continue };
            let robot = RobotId(i as u32);
            request.send_copy(message).map_err(|e| LinkError::Send { service: names::robot_link(robot), source: Box::new(e) })?;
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
        let on = &mut |robot: RobotId, m: Option<&protocol::ToWorld>| match (accept(robot, m), taken.get_mut(robot.index())) {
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

/// Counts of one `collect`.
struct Tally {
    missing: usize,
    rejected: usize,
}

/// A robot's end: its link's client and the tick clock.
pub struct RobotLink {
    robot: RobotId,
    node: Node<Srv>,
    client: LinkClient,
    pending: Option<Pending>,
    clock: TickClock,
    /// The clock's generation when this robot last read an answer.
    seen: u32,
}

impl std::fmt::Debug for RobotLink {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("RobotLink").field("robot", &self.robot).finish_non_exhaustive()
    }
}

impl RobotLink {
    /// Open robot `robot`'s link and the clock, which the world has created.
    pub fn open(ns: &RunNamespace, robot: RobotId) -> Result<RobotLink, LinkError> {
        let node = node(ns, &names::robot_node(robot))?;
        let client = link_service(&node, robot, false)?
            .client_builder()
            .create()
            .map_err(|e| LinkError::Service { service: names::robot_link(robot), source: Box::new(e) })?;
        let path = clock_path(ns);
        let clock = TickClock::open(&path)
            .map_err(|e| LinkError::Setup { what: format!("cannot open the tick clock `{}`", path.display()), source: Box::new(e) })?;
        let seen = clock.now();
        Ok(RobotLink { robot, node, client, pending: None, clock, seen })
    }

    /// The robot's iceoryx2 node, for its cell bus.
    pub fn node(&self) -> &Node<Srv> {
        &self.node
    }

    /// Send `message` to the world and count it on the clock. A request the server cannot
    /// take yet (it has not let go of the one it just answered, or, for the hello, it is not
    /// connected yet) is sent again until `connect` has passed.
    pub fn send(&mut self, message: &protocol::ToWorld, connect: Duration) -> Result<(), LinkError> {
        self.send_wire(ToWorld::new(message, now_ns()), connect)
    }

    /// Send a wire message as it is, also one that breaks the protocol (the world's tests
    /// play a rogue robot with it).
    pub fn send_wire(&mut self, wire: ToWorld, connect: Duration) -> Result<(), LinkError> {
        let send_err = |source: Cause| LinkError::Send { service: names::robot_link(self.robot), source };
        self.pending = None;
        let started = Instant::now();
        let pending = loop {
            let pending = self.client.send_copy(wire).map_err(|e| send_err(Box::new(e)))?;
            if pending.number_of_server_connections() > 0 {
                break pending;
            }
            drop(pending);
            if started.elapsed() >= connect {
                return Err(LinkError::NoServer { robot: self.robot.0, waited_ms: started.elapsed().as_millis() as u64 });
            }
            std::thread::sleep(Duration::from_micros(200));
        };
        self.pending = Some(pending);
        self.clock.replied();
        Ok(())
    }

    /// Wait for the world's answer to the last request: sleep on the clock until the world
    /// wakes the robots, then read. After each `patience` without a wake-up it asks
    /// `world_alive`, and gives up when the world is gone or `stop` is set.
    pub fn recv(&mut self, patience: Duration, stop: &AtomicBool, mut world_alive: impl FnMut() -> bool) -> Result<ToRobot, LinkError> {
        let started = Instant::now();
        loop {
            // Short waits, so a world that died is noticed within about WORLD_CHECK.
            let waited = self.clock.wait_generation(self.seen, patience.min(WORLD_CHECK));
            let generation = self.clock.now();
            if let Some(pending) = &self.pending
                && let Some(response) =
                    pending.receive().map_err(|e| LinkError::Receive { service: names::robot_link(self.robot), source: Box::new(e) })?
            {
                self.seen = generation;
                return Ok(*response);
            }
            if stop.load(Ordering::Relaxed) {
                return Err(LinkError::Stopped);
            }
            match waited {
                // Woken for answers that were not for this robot (it was late): wait for the next.
                Waited::Changed => self.seen = generation,
                Waited::TimedOut => {
                    if !world_alive() {
                        return Err(LinkError::WorldGone { robot: self.robot.0, waited_ms: started.elapsed().as_millis() as u64 });
                    }
                }
                Waited::Interrupted => {}
            }
        }
    }
}
