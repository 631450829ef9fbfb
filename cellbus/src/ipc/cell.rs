//! The cell bus: how the robots of a cell exchange their bids, peer to peer, with the
//! semantics of `local` (at the tick after round r every robot of cell i holds exactly the
//! round-r bids of cell i, sorted by robot id).
//!
//! A full mesh (every member publishes to every member) costs P^2 connections and files for a
//! cell of P robots: 250,000 files for the paper's Case III with 500 robots in one cell. Here
//! one member of each cell holds the **auctioneer** role instead, so a cell costs O(P):
//! - `bids/<cell>`: every member publishes its bid; the auctioneer is the one subscriber;
//! - `set/<cell>`: the auctioneer publishes the round's bid set, sorted by robot id; every
//!   member subscribes;
//! - `set-ready/<cell>`: the auctioneer notifies when the set is out; members listen.
//!
//! The role is a claim: the bid service admits one subscriber, so creating it is atomic and
//! exactly one of several racing members succeeds; the others see "exceeds max subscribers"
//! and know an auctioneer exists. The protocol, per auction round r at tick k:
//! 1. (tick k, before the barrier) every robot leaves the bus of a cell it is no longer in,
//!    the auctioneer role with it, and tells the world it is ready;
//! 2. (the world's `Go`, once every robot is ready) every robot joins the bus of its cell if it
//!    is not a member, claims the role if nobody holds it, and publishes its bid;
//! 3. (tick k + 1) the auctioneer drains the bids (all are there: each robot published before
//!    its command, and the world sent tick k + 1 only after every command), publishes the set
//!    and notifies; every member waits for the set, then decides, then may leave.
//!
//! The barrier in 1-2 is what makes it exact: no auctioneer can let go while a bid is on its
//! way to it. A robot is a member of at most one cell bus, the one of the cell it bid in, and
//! leaves it at the first tick it is elsewhere (after deciding, on the tick after an auction).
//! A member makes its bid publisher only once the role is settled (its claim returned): a
//! publisher made then connects to the auctioneer's subscriber, which is registered by then,
//! so its bids reach it.
//!
//! Cost. Every service is sized for N, since any cell may hold every robot, but what a join,
//! a claim and a round cost must grow with the P members of the cell, not with N, and a
//! racing claim must cost little: in the first auction every robot joins at once, and on two
//! cores one process's work is slowed by the number of runnable processes.
//! - The set publisher's pool holds `SET_SAMPLES` sets of up to N bids in one fixed segment.
//!   iceoryx2's default for N subscribers, 2N + 1 samples in up to 255 growing segments, gave
//!   every member's connection a megabyte of bookkeeping at N = 2000: making the publisher
//!   with 125 members took 128 ms, now 3 ms.
//! - A claim that loses a race has built a whole bids subscriber, which connects to every bid
//!   publisher there is. With the publishers made at join that was 8 ms per racer in a cell
//!   of 125, a second of CPU per cell in the first auction; made after the claim, the racers
//!   of a first auction find next to none.
//!
//! What remains is about 0.5 ms of CPU per join (three service opens, a subscriber and a
//! listener, independent of N and P) and, for the auctioneer, some 40 us per member.

use std::time::{Duration, Instant};

use cellmap::CellId;
use iceoryx2::port::LoanError;
use iceoryx2::port::listener::{Listener, ListenerWaitError};
use iceoryx2::port::notifier::Notifier;
use iceoryx2::port::publisher::{Publisher, PublisherCreateError};
use iceoryx2::port::subscriber::{Subscriber, SubscriberCreateError};
use iceoryx2::prelude::*;

use super::names;
use super::run::Cause;
use super::wire::WireBid as Bid;
use crate::ids::RobotId;

type Srv = ipc::Service;
type BidsFactory = iceoryx2::service::port_factory::publish_subscribe::PortFactory<Srv, Bid, ()>;
type SetFactory = iceoryx2::service::port_factory::publish_subscribe::PortFactory<Srv, [Bid], ()>;
type EventFactory = iceoryx2::service::port_factory::event::PortFactory<Srv>;

/// A cell-bus failure: the service, what could not be done, and iceoryx2's error.
#[derive(Debug, thiserror::Error)]
#[error("cell bus `{service}`: {action}")]
pub struct CellError {
    pub service: String,
    pub action: String,
    #[source]
    pub source: Option<Cause>,
}

/// The error for `action` on `service`, from the cause it gets.
fn fail<E: std::error::Error + Send + Sync + 'static>(service: &str, action: impl Into<String>) -> impl FnOnce(E) -> CellError {
    let (service, action) = (service.to_string(), action.into());
    move |e| CellError { service, action, source: Some(Box::new(e)) }
}

/// Samples in the auctioneer's set pool. iceoryx2 would reserve the worst case, two per
/// subscriber (one queued, one read), 2N + 1 in all, and every member's connection carries a
/// used-chunk list of that length per segment. Here every set goes to every member and
/// replaces the one queued there, so all queues hold the same, latest set; besides it only the
/// loan and a set some member is reading at that moment (a few microseconds after a set came)
/// are in use. Should members still hold them all, the auctioneer renews its publisher
/// (`round_set`).
const SET_SAMPLES: usize = 8;

/// The auctioneer's set publisher: one segment of `SET_SAMPLES` sets of up to `robots` bids
/// each, so it never grows (a cell holds at most every robot).
fn set_publisher(set: &SetFactory, robots: usize) -> Result<Publisher<Srv, [Bid], ()>, PublisherCreateError> {
    set.publisher_builder()
        .initial_max_slice_len(robots)
        .allocation_strategy(AllocationStrategy::Static)
        .override_sample_preallocation(|_| SET_SAMPLES)
        .max_loaned_samples(1)
        .create()
}

/// Publish `out` as round `round`'s set of `cell` through the role in `role`, and notify the
/// members. Should members still hold every set of the pool (see `SET_SAMPLES`), the role's
/// publisher is renewed: a new one has a new pool and connects to every member as it is made,
/// and the sets members hold stay mapped for them. The old publisher goes first (the service
/// admits one); `role` is None afterwards only if the new one cannot be made.
fn send_set(role: &mut Option<Auctioneer>, set: &SetFactory, cell: CellId, round: u64, out: &[Bid]) -> Result<(), CellError> {
    let svc = names::cell_set(cell);
    let lost = || CellError { service: svc.clone(), action: "the role was lost while renewing the set publisher".into(), source: None };
    let a = role.as_mut().ok_or_else(lost)?;
    let sample = match a.set_out.loan_slice_uninit(out.len()) {
        Ok(sample) => sample,
        Err(LoanError::OutOfMemory) => {
            tracing::warn!(cell = cell.0, round, "members hold every set of the pool; renewing the set publisher");
            if let Some(Auctioneer { set_out, set_ready, bids_in, set_len, senders }) = role.take() {
                drop(set_out);
                let set_out = set_publisher(set, set_len).map_err(fail(&svc, "cannot create the publisher"))?;
                *role = Some(Auctioneer { set_out, set_ready, bids_in, set_len, senders });
            }
            let a = role.as_mut().ok_or_else(lost)?;
            a.set_out.loan_slice_uninit(out.len()).map_err(fail(&svc, format!("cannot loan {} bids", out.len())))?
        }
        Err(x) => return Err(fail(&svc, format!("cannot loan {} bids", out.len()))(x)),
    };
    sample.write_from_slice(out).send().map_err(fail(&svc, "cannot send"))?;
    if let Some(a) = role.as_ref() {
        a.set_ready.notify().map_err(fail(&names::cell_set_ready(cell), "cannot notify"))?;
    }
    Ok(())
}

/// Every cell's auctioneer role, held for the run by a host's gateway in a run across
/// machines, where a cell's members may be on several hosts. The robots on this host find
/// the role taken, as they would a cell-mate's, and publish their bids to it; the gateway
/// gathers them (`drain`), the world's side merges every host's bids into each cell's set,
/// and each host's gateway publishes that same set to its members (`publish`). Made before
/// any robot joins a bus, so no robot ever holds a role.
pub struct CellGateway {
    cells: Vec<(SetFactory, Option<Auctioneer>, BidsFactory)>,
}

impl std::fmt::Debug for CellGateway {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("CellGateway").field("cells", &self.cells.len()).finish()
    }
}

impl CellGateway {
    /// Every bid published to this host's roles since the last call, cell by cell, each
    /// cell's in the order they came.
    pub fn drain(&mut self, out: &mut Vec<crate::msg::Bid>) -> Result<(), CellError> {
        for (c, (_, role, bids)) in self.cells.iter_mut().enumerate() {
            let Some(a) = role.as_mut() else { continue };
            let cell = CellId(c as u32);
            while let Some(sample) = a.bids_in.receive().map_err(fail(&names::cell_bids(cell), "cannot receive"))? {
                let bid = *sample.payload();
                let from = sender(&mut a.senders, bids, sample.header().publisher_id());
                match wrong(&bid, cell, from, a.set_len) {
                    None => out.push(bid.bid()),
                    Some(why) => tracing::warn!(cell = c, round = bid.round, robot = bid.robot, "dropped a bid: {why}"),
                }
            }
        }
        Ok(())
    }

    /// Publish `bids` (round `round`'s set of `cell`, sorted by robot id) to this host's
    /// members of `cell`.
    pub fn publish(&mut self, cell: CellId, round: u64, bids: &[crate::msg::Bid]) -> Result<(), CellError> {
        let Some((set, role, _)) = self.cells.get_mut(cell.index()) else {
            return Err(CellError { service: names::cell_set(cell), action: "no such cell".into(), source: None });
        };
        let sent_ns = super::run::now_ns();
        let wire: Vec<Bid> = bids.iter().map(|b| Bid::new(b, sent_ns)).collect();
        send_set(role, set, cell, round, &wire)
    }
}

/// How to reach a cell's bus; sized for a swarm of `robots`, since every robot may crowd into
/// one cell.
#[derive(Debug, Clone, Copy)]
pub struct CellBus {
    robots: usize,
}

/// Every cell's services, kept open for the run by the world.
pub struct CellServices {
    _held: Vec<(BidsFactory, SetFactory, EventFactory)>,
}

impl std::fmt::Debug for CellServices {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("CellServices").field("cells", &self._held.len()).finish()
    }
}

/// A robot's membership of one cell's bus, and the auctioneer role if it holds it.
pub struct Membership {
    cell: CellId,
    /// The member's robot: its bid publisher is named after it.
    robot: RobotId,
    // The cell's services, opened once at join (an open costs far more than a port).
    bids: BidsFactory,
    set: SetFactory,
    ready: EventFactory,
    // Made once the role is settled (see the module's "Cost").
    bids_out: std::cell::OnceCell<Publisher<Srv, Bid, ()>>,
    set_in: Subscriber<Srv, [Bid], ()>,
    set_ready: Listener<Srv>,
    auctioneer: Option<Auctioneer>,
}

/// The role's ports. Fields drop in order: the set's publisher and notifier go before the
/// bids' subscriber, which is the claim itself, so the next member to claim the role never
/// finds the set's one publisher still taken.
struct Auctioneer {
    set_out: Publisher<Srv, [Bid], ()>,
    set_ready: Notifier<Srv>,
    bids_in: Subscriber<Srv, Bid, ()>,
    /// The most bids a set can hold: N.
    set_len: usize,
    /// Which robot each bid publisher is (its port name, `robot-K`), learnt as bids come.
    senders: std::collections::HashMap<iceoryx2::identifiers::UniquePublisherId, Option<u32>>,
}

/// The name of robot `robot`'s bid publisher: what an auctioneer takes a bid for that robot
/// from (the Python agent names its node so too).
fn publisher_name(robot: RobotId) -> String {
    format!("robot-{}", robot.0)
}

/// Which robot published a bid: the one its publisher's name says (`robot-K`), found on the
/// bids service (once per publisher), or None for a publisher named otherwise.
fn sender(
    senders: &mut std::collections::HashMap<iceoryx2::identifiers::UniquePublisherId, Option<u32>>,
    bids: &BidsFactory,
    id: iceoryx2::identifiers::UniquePublisherId,
) -> Option<u32> {
    use iceoryx2::service::port_factory::PortFactory as _;
    if let Some(robot) = senders.get(&id) {
        return *robot;
    }
    bids.dynamic_config().list_publishers(|d| {
        let robot = d.publisher_name.as_str().strip_prefix("robot-").and_then(|k| k.parse::<u32>().ok());
        senders.insert(d.publisher_id, robot);
        iceoryx2::prelude::CallbackProgression::Continue
    });
    *senders.entry(id).or_insert(None)
}

/// Why a bid of the round may not count (None: it may), checked where it arrives, so that a
/// lying robot cannot poison its cell: under another robot's id than its publisher's, for
/// another cell, for a robot beyond the swarm, or with a non-finite distance.
fn wrong(bid: &Bid, cell: CellId, from: Option<u32>, robots: usize) -> Option<String> {
    if bid.robot as usize >= robots {
        return Some(format!("robot ids run 0..{robots}"));
    }
    if from != Some(bid.robot) {
        return Some(match from {
            Some(r) => format!("it came from robot {r}'s publisher under another robot's id"),
            None => "it came from a publisher that is no robot's (named `robot-K`)".to_string(),
        });
    }
    if bid.cell != cell.0 {
        return Some(format!("it is for cell {}, not this one", bid.cell));
    }
    if !bid.distance.is_finite() {
        return Some(format!("its distance {} is not finite", bid.distance));
    }
    None
}

impl std::fmt::Debug for Membership {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Membership").field("cell", &self.cell).field("auctioneer", &self.auctioneer.is_some()).finish_non_exhaustive()
    }
}

impl CellBus {
    pub fn new(robots: u32) -> CellBus {
        CellBus { robots: robots.max(1) as usize }
    }

    fn bids(
        &self,
        node: &Node<Srv>,
        cell: CellId,
    ) -> Result<iceoryx2::service::port_factory::publish_subscribe::PortFactory<Srv, Bid, ()>, CellError> {
        let name = names::cell_bids(cell);
        node.service_builder(&names::service(&name).map_err(|e| CellError {
            service: name.clone(),
            action: e.to_string(),
            source: None,
        })?)
        .publish_subscribe::<Bid>()
        .max_publishers(self.robots)
        .max_subscribers(1)
        .max_nodes(self.robots + 1)
        .subscriber_max_buffer_size(2)
        .subscriber_max_borrowed_samples(1)
        .history_size(0)
        .enable_safe_overflow(true)
        .open_or_create()
        .map_err(fail(&name, "cannot open or create the service"))
    }

    fn set(
        &self,
        node: &Node<Srv>,
        cell: CellId,
    ) -> Result<iceoryx2::service::port_factory::publish_subscribe::PortFactory<Srv, [Bid], ()>, CellError> {
        let name = names::cell_set(cell);
        node.service_builder(&names::service(&name).map_err(|e| CellError {
            service: name.clone(),
            action: e.to_string(),
            source: None,
        })?)
        .publish_subscribe::<[Bid]>()
        .max_publishers(1)
        .max_subscribers(self.robots)
        .max_nodes(self.robots + 1)
        .subscriber_max_buffer_size(1)
        .subscriber_max_borrowed_samples(1)
        .history_size(0)
        .enable_safe_overflow(true)
        .open_or_create()
        .map_err(fail(&name, "cannot open or create the service"))
    }

    fn set_ready(&self, node: &Node<Srv>, cell: CellId) -> Result<EventFactory, CellError> {
        let name = names::cell_set_ready(cell);
        node.service_builder(&names::service(&name).map_err(|e| CellError {
            service: name.clone(),
            action: e.to_string(),
            source: None,
        })?)
        .event()
        .max_listeners(self.robots)
        .max_notifiers(2)
        .max_nodes(self.robots + 1)
        .event_id_max_value(1)
        .open_or_create()
        .map_err(fail(&name, "cannot open or create the service"))
    }

    /// Create every cell's services (the world does, once, before any robot starts, so
    /// robots only open them and never race to create one). The returned handles keep them
    /// for the run; they hold no ports.
    pub fn create_services(&self, node: &Node<Srv>, cells: u32) -> Result<CellServices, CellError> {
        let mut held = Vec::with_capacity(cells as usize);
        for c in 0..cells {
            let cell = CellId(c);
            held.push((self.bids(node, cell)?, self.set(node, cell)?, self.set_ready(node, cell)?));
        }
        Ok(CellServices { _held: held })
    }

    /// Take every cell's auctioneer role for a host's gateway (`CellGateway`). Fails, naming
    /// the cell, where a role is taken already.
    pub fn gateway(&self, node: &Node<Srv>, cells: u32) -> Result<CellGateway, CellError> {
        let mut held = Vec::with_capacity(cells as usize);
        for c in 0..cells {
            let cell = CellId(c);
            let taken = |what: &str| CellError {
                service: what.to_string(),
                action: "another process holds the cell's auctioneer role: a gateway must take every role before any robot joins".into(),
                source: None,
            };
            let bids_factory = self.bids(node, cell)?;
            let bids_in = match bids_factory.subscriber_builder().create() {
                Ok(s) => s,
                Err(SubscriberCreateError::ExceedsMaxSupportedSubscribers) => return Err(taken(&names::cell_bids(cell))),
                Err(x) => return Err(fail(&names::cell_bids(cell), "cannot create the subscriber")(x)),
            };
            let set = self.set(node, cell)?;
            let set_out = match set_publisher(&set, self.robots) {
                Ok(p) => p,
                Err(PublisherCreateError::ExceedsMaxSupportedPublishers) => return Err(taken(&names::cell_set(cell))),
                Err(e) => return Err(fail(&names::cell_set(cell), "cannot create the publisher")(e)),
            };
            let set_ready = self
                .set_ready(node, cell)?
                .notifier_builder()
                .create()
                .map_err(fail(&names::cell_set_ready(cell), "cannot create the notifier"))?;
            held.push((
                set,
                Some(Auctioneer { set_out, set_ready, bids_in, set_len: self.robots, senders: Default::default() }),
                bids_factory,
            ));
        }
        Ok(CellGateway { cells: held })
    }

    /// Join `cell`'s bus as robot `robot`'s membership: subscriber of sets and listener of
    /// set-ready. Its bid publisher (named after the robot) comes with `claim` (or the first
    /// `publish`), once the role is settled.
    pub fn join(&self, node: &Node<Srv>, cell: CellId, robot: RobotId) -> Result<Membership, CellError> {
        let bids = self.bids(node, cell)?;
        let set = self.set(node, cell)?;
        let ready = self.set_ready(node, cell)?;
        let set_in = set.subscriber_builder().create().map_err(fail(&names::cell_set(cell), "cannot create the subscriber"))?;
        let set_ready = ready.listener_builder().create().map_err(fail(&names::cell_set_ready(cell), "cannot create the listener"))?;
        Ok(Membership { cell, robot, bids, set, ready, bids_out: std::cell::OnceCell::new(), set_in, set_ready, auctioneer: None })
    }

    /// Take `member`'s cell's auctioneer role unless another member holds it. True when
    /// `member` holds it afterwards. Either way the cell's auctioneer then takes `member`'s
    /// bids.
    pub fn claim(&self, member: &mut Membership) -> Result<bool, CellError> {
        let holds = self.take_role(member)?;
        member.bids_out()?;
        Ok(holds)
    }

    fn take_role(&self, member: &mut Membership) -> Result<bool, CellError> {
        use iceoryx2::service::port_factory::PortFactory as _;
        if member.auctioneer.is_some() {
            return Ok(true);
        }
        // Cheap look first (a read of the service's shared state); the creation below is the
        // atomic claim that settles a race.
        if member.bids.dynamic_config().number_of_subscribers() > 0 {
            return Ok(false);
        }
        let cell = member.cell;
        let bids_in = match member.bids.subscriber_builder().create() {
            Ok(s) => s,
            Err(SubscriberCreateError::ExceedsMaxSupportedSubscribers) => return Ok(false),
            Err(x) => return Err(fail(&names::cell_bids(cell), "cannot create the subscriber")(x)),
        };
        let set_out = match set_publisher(&member.set, self.robots) {
            Ok(p) => p,
            // A holder that is letting go still has the set's one publisher (its process was
            // put aside between its ports' drops, or it died holding them): not ours yet.
            // Dropping `bids_in` gives the claim back.
            Err(PublisherCreateError::ExceedsMaxSupportedPublishers) => return Ok(false),
            Err(e) => return Err(fail(&names::cell_set(cell), "cannot create the publisher")(e)),
        };
        let set_ready =
            member.ready.notifier_builder().create().map_err(fail(&names::cell_set_ready(cell), "cannot create the notifier"))?;
        member.auctioneer = Some(Auctioneer { set_out, set_ready, bids_in, set_len: self.robots, senders: Default::default() });
        Ok(true)
    }
}

impl Membership {
    pub fn cell(&self) -> CellId {
        self.cell
    }

    pub fn is_auctioneer(&self) -> bool {
        self.auctioneer.is_some()
    }

    /// The bid publisher, made at the first call.
    fn bids_out(&self) -> Result<&Publisher<Srv, Bid, ()>, CellError> {
        if let Some(p) = self.bids_out.get() {
            return Ok(p);
        }
        let name = publisher_name(self.robot);
        let name = iceoryx2::prelude::PortName::new(&name)
            .map_err(fail(&names::cell_bids(self.cell), format!("cannot name the publisher `{name}`")))?;
        let p = self
            .bids
            .publisher_builder()
            .name(&name)
            .max_loaned_samples(1)
            .create()
            .map_err(fail(&names::cell_bids(self.cell), "cannot create the publisher"))?;
        Ok(self.bids_out.get_or_init(|| p))
    }

    /// Publish this robot's bid; returns how many auctioneers it reached (1 when all is well).
    pub fn publish(&self, bid: &Bid) -> Result<usize, CellError> {
        self.bids_out()?.send_copy(*bid).map_err(fail(&names::cell_bids(self.cell), "cannot send"))
    }

    /// Round `round`'s bid set of this cell, into `out` (cleared first), sorted by robot id.
    /// The auctioneer gathers and publishes it; a member waits for it until `deadline`. False
    /// when it did not come in time (the set is then empty).
    pub fn round_set(&mut self, round: u64, deadline: Instant, out: &mut Vec<Bid>) -> Result<bool, CellError> {
        out.clear();
        let cell = self.cell;
        if let Some(a) = self.auctioneer.as_mut() {
            while let Some(sample) = a.bids_in.receive().map_err(fail(&names::cell_bids(cell), "cannot receive"))? {
                let bid = *sample.payload();
                if bid.round != round {
                    // Stale (a delayed bid of a past round) or early: no harm, not this round's.
                    continue;
                }
                let from = sender(&mut a.senders, &self.bids, sample.header().publisher_id());
                match wrong(&bid, cell, from, a.set_len) {
                    None => out.push(bid),
                    Some(why) => tracing::warn!(cell = cell.0, round, robot = bid.robot, "dropped a bid: {why}"),
                }
            }
            out.sort_by_key(|b| b.robot);
            out.dedup_by_key(|b| b.robot);
            send_set(&mut self.auctioneer, &self.set, cell, round, out)?;
            return Ok(true);
        }
        let svc = names::cell_set(cell);
        loop {
            while let Some(sample) = self.set_in.receive().map_err(fail(&svc, "cannot receive"))? {
                let bids = sample.payload();
                if bids.first().is_some_and(|b| b.round == round && b.cell == cell.0) {
                    out.extend_from_slice(bids);
                    return Ok(true);
                }
            }
            let now = Instant::now();
            if now >= deadline {
                return Ok(false);
            }
            match self.set_ready.timed_wait(|_| {}, (deadline - now).min(Duration::from_millis(50))) {
                Ok(_) | Err(ListenerWaitError::InterruptSignal) => {}
                Err(x) => return Err(fail(&names::cell_set_ready(cell), "cannot wait")(x)),
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use std::sync::{Arc, Condvar, Mutex};

    use super::*;
    use crate::ipc::testutil::scratch;

    /// A barrier that gives up (panics) after 10 s, so a failing thread cannot hang the test.
    struct Gate {
        parties: usize,
        state: Mutex<(usize, usize)>,
        turned: Condvar,
    }

    impl Gate {
        fn new(parties: usize) -> Gate {
            Gate { parties, state: Mutex::new((0, 0)), turned: Condvar::new() }
        }

        fn wait(&self) {
            let mut s = self.state.lock().expect("gate");
            let generation = s.1;
            s.0 += 1;
            if s.0 == self.parties {
                *s = (0, generation + 1);
                self.turned.notify_all();
                return;
            }
            let (s, timeout) = self.turned.wait_timeout_while(s, Duration::from_secs(10), |s| s.1 == generation).expect("gate");
            assert!(!timeout.timed_out() || s.1 != generation, "a peer thread never reached the gate");
        }
    }

    fn bid(robot: u32, round: u64) -> Bid {
        Bid { tick: round * 100, sent_ns: 0, robot, cell: 0, round, distance: f64::from(robot) }
    }

    #[test]
    fn racing_members_elect_one_auctioneer_and_all_receive_the_same_sorted_round_set() {
        const P: usize = 8;
        let ns = scratch("race", 16, 1);
        let barrier = Arc::new(Gate::new(P));
        let threads: Vec<_> = (0..P)
            .map(|i| {
                let ns = ns.0.clone();
                let barrier = Arc::clone(&barrier);
                std::thread::spawn(move || {
                    // iceoryx2 ports are per thread: each "robot" has its own node.
                    let node = crate::ipc::link::node(&ns, &format!("t{i}")).expect("node");
                    let bus = CellBus::new(16);
                    let robot = (P - 1 - i) as u32;
                    let mut member = bus.join(&node, CellId(0), RobotId(robot)).expect("join");
                    barrier.wait();
                    let auctioneer = bus.claim(&mut member).expect("claim");
                    barrier.wait();
                    if i == 0 {
                        member.publish(&bid(robot, 2)).expect("stale bid");
                    }
                    assert_eq!(member.publish(&bid(robot, 3)).expect("bid"), 1, "each bid reaches the one auctioneer");
                    barrier.wait();
                    let mut set = Vec::new();
                    let got = member.round_set(3, Instant::now() + Duration::from_secs(5), &mut set).expect("set");
                    // As in a run, nobody lets go of the bus before every member has the set.
                    barrier.wait();
                    assert!(got, "member {i} got no set");
                    (auctioneer, set)
                })
            })
            .collect();
        let results: Vec<(bool, Vec<Bid>)> = threads.into_iter().map(|t| t.join().expect("thread")).collect();
        assert_eq!(results.iter().filter(|(a, _)| *a).count(), 1, "exactly one auctioneer");
        let expected: Vec<Bid> = (0..P as u32).map(|r| bid(r, 3)).collect();
        for (_, set) in &results {
            assert_eq!(set, &expected, "every member sees the round's bids, sorted, without the stale one");
        }
    }

    #[test]
    fn the_auctioneer_keeps_publishing_while_members_hold_on_to_old_sets() {
        // Members each holding a set of a different round, more sets than the pool has:
        // the auctioneer still publishes every round, and every set stays readable.
        let ns = scratch("hold", 16, 1);
        let node = crate::ipc::link::node(&ns.0, "n").expect("node");
        let bus = CellBus::new(16);
        let mut auctioneer = bus.join(&node, CellId(0), RobotId(0)).expect("join");
        assert!(bus.claim(&mut auctioneer).expect("claim"));
        let holders: Vec<Membership> =
            (0..SET_SAMPLES + 2).map(|k| bus.join(&node, CellId(0), RobotId(2 + k as u32)).expect("join")).collect();
        let mut reader = bus.join(&node, CellId(0), RobotId(1)).expect("join");
        assert!(!bus.claim(&mut reader).expect("claim"));
        let mut held = Vec::new();
        let mut set = Vec::new();
        for (round, holder) in (1u64..).zip(&holders) {
            auctioneer.publish(&bid(0, round)).expect("bid");
            assert!(auctioneer.round_set(round, Instant::now(), &mut set).expect("publish"), "round {round}");
            // A renewed publisher's first set may come after the old one's last.
            let sample = std::iter::from_fn(|| holder.set_in.receive().expect("receive"))
                .find(|s| s.payload().first().is_some_and(|b| b.round == round))
                .expect("the round's set");
            held.push((round, sample));
            assert!(reader.round_set(round, Instant::now() + Duration::from_secs(5), &mut set).expect("set"), "round {round}");
            assert_eq!(set, vec![bid(0, round)]);
        }
        for (round, sample) in &held {
            assert_eq!(sample.payload(), &[bid(0, *round)][..], "a held set is intact");
        }
    }

    #[test]
    fn a_claim_while_the_set_publisher_is_still_taken_is_no_claim() {
        // The state a holder leaves for a moment if it lets go of the claim before its set
        // publisher (or dies between the two): the next member must not fail, nor keep a
        // half-made role.
        let ns = scratch("half", 4, 1);
        let node = crate::ipc::link::node(&ns.0, "n").expect("node");
        let bus = CellBus::new(4);
        let mut a = bus.join(&node, CellId(0), RobotId(0)).expect("join");
        let leftover = set_publisher(&a.set, 4).expect("the set's one publisher");
        assert!(!bus.claim(&mut a).expect("no error"), "not the auctioneer while the publisher is taken");
        assert!(!a.is_auctioneer());
        drop(leftover);
        assert!(bus.claim(&mut a).expect("claim"), "the role is free once the publisher is gone");
    }

    #[test]
    fn a_gateway_holds_every_role_takes_every_bid_and_publishes_the_sets_it_is_given() {
        let ns = scratch("gate", 8, 2);
        let node = crate::ipc::link::node(&ns.0, "n").expect("node");
        let bus = CellBus::new(8);
        let _services = bus.create_services(&node, 2).expect("services");
        let mut gateway = bus.gateway(&node, 2).expect("every role");
        let e = bus.gateway(&node, 2).expect_err("the roles are taken");
        assert!(e.to_string().contains("auctioneer role"), "{e}");
        let mut a = bus.join(&node, CellId(1), RobotId(3)).expect("join");
        assert!(!bus.claim(&mut a).expect("claim"), "a member never holds a role the gateway holds");
        assert_eq!(a.publish(&bid(3, 5)).expect("bid"), 1, "the bid reaches the gateway");
        let mut drained = Vec::new();
        gateway.drain(&mut drained).expect("drain");
        // `bid` says cell 0; a bid for another cell than its bus's is no bid of that cell.
        assert!(drained.is_empty(), "{drained:?}");
        let mut own = bid(3, 5);
        own.cell = 1;
        a.publish(&own).expect("bid");
        gateway.drain(&mut drained).expect("drain");
        assert_eq!(drained, vec![own.bid()]);
        let set = [own.bid(), Bid { robot: 6, ..own }.bid()];
        gateway.publish(CellId(1), 5, &set).expect("publish");
        let mut got = Vec::new();
        assert!(a.round_set(5, Instant::now() + Duration::from_secs(5), &mut got).expect("set"));
        assert_eq!(got.iter().map(Bid::bid).collect::<Vec<_>>(), set.to_vec(), "the member gets the set as given");
    }

    #[test]
    fn bids_under_another_robots_id_for_another_cell_or_with_a_non_finite_distance_are_dropped_where_they_arrive() {
        let ns = scratch("liar", 8, 1);
        let node = crate::ipc::link::node(&ns.0, "n").expect("node");
        let bus = CellBus::new(8);
        let mut auctioneer = bus.join(&node, CellId(0), RobotId(0)).expect("join");
        assert!(bus.claim(&mut auctioneer).expect("claim"));
        let honest = bus.join(&node, CellId(0), RobotId(1)).expect("join");
        let liar = bus.join(&node, CellId(0), RobotId(2)).expect("join");
        auctioneer.publish(&bid(0, 4)).expect("bid");
        honest.publish(&bid(1, 4)).expect("bid");
        // Robot 2 bids under robot 5's id, for cell 3, and with a NaN distance, then honestly.
        liar.publish(&bid(5, 4)).expect("bid");
        liar.publish(&Bid { cell: 3, ..bid(2, 4) }).expect("bid");
        liar.publish(&Bid { distance: f64::NAN, ..bid(2, 4) }).expect("bid");
        liar.publish(&Bid { robot: 9, ..bid(2, 4) }).expect("bid");
        let mut set = Vec::new();
        assert!(auctioneer.round_set(4, Instant::now(), &mut set).expect("set"));
        assert_eq!(set, vec![bid(0, 4), bid(1, 4)], "only the honest bids count");
        liar.publish(&bid(2, 5)).expect("bid");
        assert!(auctioneer.round_set(5, Instant::now(), &mut set).expect("set"));
        assert_eq!(set, vec![bid(2, 5)], "the liar's honest bid counts");
    }

    #[test]
    fn the_role_is_free_again_once_its_holder_leaves() {
        let ns = scratch("free", 4, 1);
        let node = crate::ipc::link::node(&ns.0, "n").expect("node");
        let bus = CellBus::new(4);
        let mut a = bus.join(&node, CellId(0), RobotId(0)).expect("join");
        let mut b = bus.join(&node, CellId(0), RobotId(1)).expect("join");
        assert!(bus.claim(&mut a).expect("claim"));
        assert!(!bus.claim(&mut b).expect("claim"), "taken");
        drop(a);
        assert!(bus.claim(&mut b).expect("claim"), "free after the holder left");
        assert!(b.is_auctioneer());
    }
}
