"""The cell bus (`cellbus/src/ipc/cell.rs`): how the robots of a cell exchange their bids
through an auctioneer role one member holds. `bids/<cell>`: every member publishes, the
auctioneer is the one subscriber (creating that subscriber is the claim); `set/<cell>`: the
auctioneer publishes the round's bid set, sorted by robot id, every member subscribes;
`set-ready/<cell>`: the auctioneer notifies when the set is out. Every service has the Rust
side's settings, so a Python robot and a Rust one share a cell as two Rust robots do."""

import ctypes
import logging
import math
import time

import iceoryx2 as iox2

from .wire import WireBid

log = logging.getLogger("gyreswarm_agent")

#: Sets in the auctioneer's pool (`SET_SAMPLES`).
SET_SAMPLES = 8


def _names(cell):
    return f"gyreswarm/cell/{cell}/bids", f"gyreswarm/cell/{cell}/set", f"gyreswarm/cell/{cell}/set-ready"


def _is(e, variant):
    return str(e).strip("'\"") == variant or variant in str(e)


class CellBus:
    """How to reach a cell's bus, sized for a swarm of `robots` (a cell may hold them all),
    for robot `robot`, whose node is `node` in the run's configuration `cfg`."""

    def __init__(self, node, cfg, robots, robot):
        self.node = node
        self.cfg = cfg
        self.robots = max(robots, 1)
        self.robot = robot
        # Which robot each node is (its name, `robot-K`), by node id: learnt as bids come.
        self.node_robot = {}

    def join(self, cell):
        """Join `cell`'s bus as a member: subscriber of sets and listener of set-ready."""
        return Membership(self, cell)

    def robot_of(self, node_id):
        """The robot whose node has id `node_id` (its name `robot-K`), or None."""
        key = node_id.value
        if key not in self.node_robot:
            for state in iox2.Node.list(iox2.ServiceType.Ipc, self.cfg):
                view = getattr(state, "_0", None)
                details = getattr(view, "details", None) if view is not None else None
                if details is None:
                    continue
                name = details.name.as_str() if hasattr(details.name, "as_str") else str(details.name)
                robot = int(name[6:]) if name.startswith("robot-") and name[6:].isdigit() else None
                self.node_robot[view.id.value] = robot
            self.node_robot.setdefault(key, None)
        return self.node_robot[key]

    def claim(self, member):
        """Take the member's cell's auctioneer role unless another member holds it; either way
        the cell's auctioneer then takes the member's bids."""
        holds = member.take_role()
        member.bids_publisher()
        return holds


class Membership:
    def __init__(self, bus, cell):
        n = bus.robots
        bids, sets, ready = _names(cell)
        sb = lambda name: bus.node.service_builder(iox2.ServiceName.new(name))  # noqa: E731
        self.cell = cell
        self.robots = n
        self.bus = bus
        self.bids = (
            sb(bids)
            .publish_subscribe(WireBid)
            .max_publishers(n)
            .max_subscribers(1)
            .max_nodes(n + 1)
            .subscriber_max_buffer_size(2)
            .subscriber_max_borrowed_samples(1)
            .history_size(0)
            .enable_safe_overflow(True)
            .open_or_create()
        )
        self.set = (
            sb(sets)
            .publish_subscribe(iox2.Slice[WireBid])
            .max_publishers(1)
            .max_subscribers(n)
            .max_nodes(n + 1)
            .subscriber_max_buffer_size(1)
            .subscriber_max_borrowed_samples(1)
            .history_size(0)
            .enable_safe_overflow(True)
            .open_or_create()
        )
        self.ready = sb(ready).event().max_listeners(n).max_notifiers(2).max_nodes(n + 1).event_id_max_value(1).open_or_create()
        self.set_in = self.set.subscriber_builder().create()
        self.set_ready = self.ready.listener_builder().create()
        self.bids_out = None
        # The role's ports: the set's publisher, the notifier, the bids' subscriber (the claim).
        self.role = None

    def is_auctioneer(self):
        return self.role is not None

    def _set_publisher(self):
        return (
            self.set.publisher_builder()
            .initial_max_slice_len(self.robots)
            .allocation_strategy(iox2.AllocationStrategy.Static)
            .override_sample_preallocation(SET_SAMPLES)
            .max_loaned_samples(1)
            .create()
        )

    def take_role(self):
        if self.role is not None:
            return True
        # A cheap look first; the creation below is the atomic claim that settles a race.
        if self.bids.dynamic_config.number_of_subscribers > 0:
            return False
        try:
            bids_in = self.bids.subscriber_builder().create()
        except iox2.SubscriberCreateError as e:
            if _is(e, "ExceedsMaxSupportedSubscribers"):
                return False
            raise
        try:
            set_out = self._set_publisher()
        except iox2.PublisherCreateError as e:
            # A holder letting go still has the set's one publisher: not ours yet.
            bids_in.delete()
            if _is(e, "ExceedsMaxSupportedPublishers"):
                return False
            raise
        notifier = self.ready.notifier_builder().create()
        self.role = [set_out, notifier, bids_in]
        return True

    def bids_publisher(self):
        if self.bids_out is None:
            name = iox2.PortName.new(f"robot-{self.bus.robot}")
            self.bids_out = self.bids.publisher_builder().name(name).max_loaned_samples(1).create()
        return self.bids_out

    def publish(self, bid):
        """Publish this robot's bid (a WireBid); how many auctioneers it reached."""
        return self.bids_publisher().send_copy(bid)

    def _send_set(self, out):
        set_out = self.role[0]
        try:
            sample = set_out.loan_slice_uninit(len(out))
        except iox2.LoanError as e:
            if not _is(e, "OutOfMemory"):
                raise
            log.warning("cell %d: members hold every set of the pool; renewing the set publisher", self.cell)
            set_out.delete()
            set_out = self.role[0] = self._set_publisher()
            sample = set_out.loan_slice_uninit(len(out))
        if out:
            arr = (WireBid * len(out)).from_address(sample.payload_ptr)
            for i, b in enumerate(out):
                arr[i] = b
        sample.assume_init().send()
        self.role[1].notify()

    def _wrong(self, b, sender):
        """Why a bid of this round may not count (None: it may): checked where it arrives, so
        a lying robot cannot poison its cell."""
        if b.robot >= self.robots:
            return f"robot ids run 0..{self.robots}"
        if sender != b.robot:
            return "it came under another robot's id"
        if b.cell != self.cell:
            return f"it is for cell {b.cell}, not this one"
        if not math.isfinite(b.distance):
            return f"its distance {b.distance} is not finite"
        return None

    def round_set(self, rnd, deadline):
        """Round `rnd`'s bid set of this cell, sorted by robot id: (got, bids). The auctioneer
        gathers and publishes it; a member waits for it until `deadline` (time.monotonic())."""
        if self.role is not None:
            bids_in = self.role[2]
            got = {}
            while True:
                s = bids_in.receive()
                if s is None:
                    break
                b = WireBid.from_buffer_copy(s.payload().contents)
                sender = self.bus.robot_of(s.header.node_id)
                s.delete()
                if b.round != rnd:
                    continue  # stale (a delayed bid of a past round): no harm
                why = self._wrong(b, sender)
                if why is not None:
                    log.warning("cell %d, round %d: dropped a bid for robot %d from %s: %s", self.cell, rnd, b.robot, "robot %s" % sender if sender is not None else "a node that is no robot's", why)
                    continue
                if b.robot not in got:
                    got[b.robot] = b
            out = [got[r] for r in sorted(got)]
            self._send_set(out)
            return True, out
        while True:
            while True:
                s = self.set_in.receive()
                if s is None:
                    break
                n = s.header.number_of_elements
                bids = [WireBid.from_buffer_copy(x) for x in (WireBid * n).from_address(s.payload().as_ptr())] if n else []
                s.delete()
                if bids and bids[0].round == rnd and bids[0].cell == self.cell:
                    return True, bids
            now = time.monotonic()
            if now >= deadline:
                return False, []
            self.set_ready.timed_wait(iox2.Duration.from_secs_f64(min(deadline - now, 0.05)))

    def close(self):
        """Leave: the role's ports first (the set's publisher, the notifier, the claim), then
        the member's."""
        ports = (self.role or []) + [self.bids_out, self.set_in, self.set_ready]
        self.role = None
        self.bids_out = self.set_in = self.set_ready = None
        for p in ports:
            if p is not None:
                p.delete()
