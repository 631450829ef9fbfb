//! The world <-> robot tick link.
//!
//! Robot i has its own request-response service `names::robot_link(i)`: the robot is its one
//! client, the world its one server. A robot sends a request (`ToWorld`: hello, ready or its
//! command) and notifies the shared `reply` event with its id; the world holds the request
//! (`ActiveRequest`) until it has the robot's next sample, responds with it (`ToRobot`) and,
//! once every robot has its response, notifies the shared `wake` event once. A robot thus maps
//! only its own link's segments: no other robot's sample is ever in its address space.
//!
//! Every wait is event-driven (a listener blocked in the kernel, never a spin) and bounded by
//! a deadline or a liveness check.

use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use iceoryx2::active_request::ActiveRequest;
use iceoryx2::pending_response::PendingResponse;
use iceoryx2::port::client::Client;
use iceoryx2::port::listener::{Listener, ListenerWaitError};
use iceoryx2::port::notifier::Notifier;
use iceoryx2::port::server::Server;
use iceoryx2::prelude::*;
use iceoryx2::service::port_factory::request_response::PortFactory as RrFactory;

use super::names;
use super::run::RunNamespace;
use super::wire::{ToRobot, ToWorld};
use crate::ids::RobotId;

type Srv = ipc::Service;
type LinkFactory = RrFactory<Srv, ToWorld, (), ToRobot, ()>;
type LinkServer = Server<Srv, ToWorld, (), ToRobot, ()>;
type Held = ActiveRequest<Srv, ToWorld, (), ToRobot, ()>;
type LinkClient = Client<Srv, ToWorld, (), ToRobot, ()>;
type Pending = PendingResponse<Srv, ToWorld, (), ToRobot, ()>;

/// What went wrong on the link; each names the robot or service it concerns.
#[derive(Debug, thiserror::Error)]
pub enum LinkError {
    #[error("iceoryx2 setup: {0}")]
    Setup(String),
    #[error("cannot create or open `{service}`: {message}")]
    Service { service: String, message: String },
    #[error("cannot send on `{service}`: {message}")]
    Send { service: String, message: String },
    #[error("cannot receive on `{service}`: {message}")]
    Receive { service: String, message: String },
    #[error("the world did not answer robot {robot} for {waited_ms} ms and its process is gone")]
    WorldGone { robot: u32, waited_ms: u64 },
    #[error("the world's server did not take robot {robot}'s request within {waited_ms} ms")]
    NoServer { robot: u32, waited_ms: u64 },
    #[error("stopped by a signal")]
    Stopped,
}

pub(crate) fn node(ns: &RunNamespace, name: &str) -> Result<Node<Srv>, LinkError> {
    let config = ns.config().map_err(LinkError::Setup)?;
    NodeBuilder::new()
        .name(&names::node(name).map_err(LinkError::Setup)?)
        .config(&config)
        .signal_handling_mode(SignalHandlingMode::Disabled)
        .create::<Srv>()
        .map_err(|e| LinkError::Setup(format!("cannot create node `{name}`: {e:?}")))
}

/// The one definition of a robot link's settings, used to create (world) and open (robot).
fn link_service(node: &Node<Srv>, robot: RobotId, create: bool) -> Result<LinkFactory, LinkError> {
    let name = names::robot_link(robot);
    let service = names::service(&name).map_err(LinkError::Setup)?;
    let builder = node
        .service_builder(&service)
        .request_response::<ToWorld, ToRobot>()
        .max_clients(1)
        .max_servers(1)
        .max_nodes(2)
        // One request is in flight per tick, but the robot may see its response and send the
        // next request before the world has let go of the one it answered: room for that.
        .max_active_requests_per_client(4)
        .max_response_buffer_size(2)
        .max_loaned_requests(1)
        .max_borrowed_responses_per_pending_response(1)
        .enable_fire_and_forget_requests(false);
    let made = if create { builder.create().map_err(|e| format!("{e:?}")) } else { builder.open().map_err(|e| format!("{e:?}")) };
    made.map_err(|message| LinkError::Service { service: name, message })
}

fn wake_service(node: &Node<Srv>, robots: u32) -> Result<iceoryx2::service::port_factory::event::PortFactory<Srv>, LinkError> {
    let n = robots as usize;
    node.service_builder(&names::service(names::WAKE).map_err(LinkError::Setup)?)
        .event()
        .max_listeners(n.max(1))
        .max_notifiers(1)
        .max_nodes(n + 1)
        .event_id_max_value(1)
        .open_or_create()
        .map_err(|e| LinkError::Service { service: names::WAKE.into(), message: format!("{e:?}") })
}

fn reply_service(node: &Node<Srv>, robots: u32) -> Result<iceoryx2::service::port_factory::event::PortFactory<Srv>, LinkError> {
    let n = robots as usize;
    node.service_builder(&names::service(names::REPLY).map_err(LinkError::Setup)?)
        .event()
        .max_listeners(1)
        .max_notifiers(n.max(1))
        .max_nodes(n + 1)
        .event_id_max_value(n.max(1))
        .open_or_create()
        .map_err(|e| LinkError::Service { service: names::REPLY.into(), message: format!("{e:?}") })
}

/// The world's end: a server per robot, the wake notifier and the reply listener.
pub struct WorldLink {
    _cells: super::cell::CellServices,
    _node: Node<Srv>,
    servers: Vec<LinkServer>,
    held: Vec<Option<Held>>,
    wake: Notifier<Srv>,
    replies: Listener<Srv>,
    ids: Vec<usize>,
}

impl std::fmt::Debug for WorldLink {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("WorldLink").field("robots", &self.servers.len()).finish_non_exhaustive()
    }
}

/// A bounded wait slice, so a stop request is seen within this long.
const SLICE: Duration = Duration::from_millis(50);

impl WorldLink {
    /// Create every robot's link, both events and every cell's bus services. Robots may
    /// connect once this returns.
    pub fn create(ns: &RunNamespace) -> Result<WorldLink, LinkError> {
        let node = node(ns, names::world_node())?;
        let mut servers = Vec::with_capacity(ns.robots as usize);
        for r in 0..ns.robots {
            let service = link_service(&node, RobotId(r), true)?;
            let server = service.server_builder().create().map_err(|e| LinkError::Service {
                service: names::robot_link(RobotId(r)),
                message: format!("cannot create the server: {e:?}"),
            })?;
            servers.push(server);
        }
        let wake = wake_service(&node, ns.robots)?
            .notifier_builder()
            .create()
            .map_err(|e| LinkError::Service { service: names::WAKE.into(), message: format!("cannot create the notifier: {e:?}") })?;
        let replies = reply_service(&node, ns.robots)?
            .listener_builder()
            .create()
            .map_err(|e| LinkError::Service { service: names::REPLY.into(), message: format!("cannot create the listener: {e:?}") })?;
        let held = (0..ns.robots).map(|_| None).collect();
        let cells = super::cell::CellBus::new(ns.robots)
            .create_services(&node, ns.cells)
            .map_err(|e| LinkError::Service { service: e.service, message: e.message })?;
        Ok(WorldLink { _cells: cells, _node: node, servers, held, wake, replies, ids: Vec::new() })
    }

    /// Wait until every robot with `waiting[i]` has sent a request, or until `deadline`, or
    /// until `stop` is set. `on(robot, message)` sees each request as it arrives (the request
    /// is held, to be answered by `respond`), and clears `waiting[i]` by returning true; a
    /// request it rejects (false: stale or unexpected) is dropped and the robot stays awaited.
    /// Returns how many robots are still awaited.
    pub fn collect(
        &mut self,
        waiting: &mut [bool],
        mut missing: usize,
        deadline: Instant,
        stop: &AtomicBool,
        mut on: impl FnMut(RobotId, &ToWorld) -> bool,
    ) -> Result<usize, LinkError> {
        while missing > 0 {
            if stop.load(Ordering::Relaxed) {
                return Err(LinkError::Stopped);
            }
            let now = Instant::now();
            if now >= deadline {
                break;
            }
            self.ids.clear();
            let ids = &mut self.ids;
            let each = |ev: iceoryx2::port::EventActivation| {
                // One request per notification: a robot has one in flight.
                for _ in 0..ev.count.min(4) {
                    ids.push(ev.id.as_value());
                }
            };
            match self.replies.timed_wait(each, (deadline - now).min(SLICE)) {
                Ok(_) | Err(ListenerWaitError::InterruptSignal) => {}
                Err(e) => return Err(LinkError::Receive { service: names::REPLY.into(), message: format!("{e:?}") }),
            }
            for k in 0..self.ids.len() {
                let id = self.ids[k];
                let Some(server) = self.servers.get(id) else {
                    tracing::warn!(event_id = id, "reply event from an id no robot has; ignored");
                    continue;
                };
                loop {
                    let request = server
                        .receive()
                        .map_err(|e| LinkError::Receive { service: names::robot_link(RobotId(id as u32)), message: format!("{e:?}") })?;
                    let Some(request) = request else { break };
                    let message = *request.payload();
                    if on(RobotId(id as u32), &message) {
                        self.held[id] = Some(request);
                        if waiting[id] {
                            waiting[id] = false;
                            missing -= 1;
                        }
                    }
                }
            }
        }
        Ok(missing)
    }

    /// Answer robot `robot`'s held request with `message`. False when there is none to answer
    /// (the robot has not asked since its last answer).
    pub fn respond(&mut self, robot: RobotId, message: ToRobot) -> Result<bool, LinkError> {
        let Some(request) = self.held.get_mut(robot.index()).and_then(Option::take) else {
            return Ok(false);
        };
        request.send_copy(message).map_err(|e| LinkError::Send { service: names::robot_link(robot), message: format!("{e:?}") })?;
        Ok(true)
    }

    /// Whether robot `robot` has a request waiting for an answer.
    pub fn holds(&self, robot: RobotId) -> bool {
        self.held.get(robot.index()).is_some_and(Option::is_some)
    }

    /// Wake every robot: their responses are out.
    pub fn wake(&self) -> Result<(), LinkError> {
        self.wake.notify().map(|_| ()).map_err(|e| LinkError::Send { service: names::WAKE.into(), message: format!("{e:?}") })
    }
}

/// A robot's end: its link's client, the wake listener and the reply notifier.
pub struct RobotLink {
    robot: RobotId,
    node: Node<Srv>,
    client: LinkClient,
    pending: Option<Pending>,
    wake: Listener<Srv>,
    reply: Notifier<Srv>,
}

impl std::fmt::Debug for RobotLink {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("RobotLink").field("robot", &self.robot).finish_non_exhaustive()
    }
}

impl RobotLink {
    /// Open robot `robot`'s link, which the world has created.
    pub fn open(ns: &RunNamespace, robot: RobotId) -> Result<RobotLink, LinkError> {
        let node = node(ns, &names::robot_node(robot))?;
        let client = link_service(&node, robot, false)?
            .client_builder()
            .create()
            .map_err(|e| LinkError::Service { service: names::robot_link(robot), message: format!("cannot create the client: {e:?}") })?;
        let wake = wake_service(&node, ns.robots)?
            .listener_builder()
            .create()
            .map_err(|e| LinkError::Service { service: names::WAKE.into(), message: format!("cannot create the listener: {e:?}") })?;
        let reply = reply_service(&node, ns.robots)?
            .notifier_builder()
            .default_event_id(EventId::new(robot.index()))
            .create()
            .map_err(|e| LinkError::Service { service: names::REPLY.into(), message: format!("cannot create the notifier: {e:?}") })?;
        Ok(RobotLink { robot, node, client, pending: None, wake, reply })
    }

    /// The robot's iceoryx2 node, for its cell bus.
    pub fn node(&self) -> &Node<Srv> {
        &self.node
    }

    /// Send `message` to the world and tell it so. A request the server cannot take yet (it
    /// has not let go of the one it just answered, or, for the hello, it is not connected yet)
    /// is sent again until `connect` has passed.
    pub fn send(&mut self, message: ToWorld, connect: Duration) -> Result<(), LinkError> {
        let send_err = |e: String| LinkError::Send { service: names::robot_link(self.robot), message: e };
        self.pending = None;
        let started = Instant::now();
        let pending = loop {
            let pending = self.client.send_copy(message).map_err(|e| send_err(format!("{e:?}")))?;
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
        self.reply.notify().map(|_| ()).map_err(|e| LinkError::Send { service: names::REPLY.into(), message: format!("{e:?}") })
    }

    /// Wait for the world's answer to the last request. Blocks on the wake event; after each
    /// `patience` without one it asks `world_alive`, and gives up when the world is gone or
    /// `stop` is set.
    ///
    /// It waits first and looks second: the world wakes the robots only after answering them,
    /// and a robot asks again only after it has waited and read, so a wake is never left over
    /// from an answer already read, and one look per wake is enough.
    pub fn recv(&mut self, patience: Duration, stop: &AtomicBool, mut world_alive: impl FnMut() -> bool) -> Result<ToRobot, LinkError> {
        let started = Instant::now();
        loop {
            let woken = match self.wake.timed_wait(|_| {}, patience) {
                Ok(n) => n > 0,
                Err(ListenerWaitError::InterruptSignal) => false,
                Err(e) => return Err(LinkError::Receive { service: names::WAKE.into(), message: format!("{e:?}") }),
            };
            if let Some(pending) = &self.pending
                && let Some(response) = pending
                    .receive()
                    .map_err(|e| LinkError::Receive { service: names::robot_link(self.robot), message: format!("{e:?}") })?
            {
                return Ok(*response);
            }
            if stop.load(Ordering::Relaxed) {
                return Err(LinkError::Stopped);
            }
            if !woken && !world_alive() {
                return Err(LinkError::WorldGone { robot: self.robot.0, waited_ms: started.elapsed().as_millis() as u64 });
            }
        }
    }
}
