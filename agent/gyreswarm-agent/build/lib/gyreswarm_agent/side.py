"""A robot's side of the tick protocol around its controller, as
`cellbus/protocol/src/tick.rs`'s `RobotSide` plays it: events in (a message of the world, or
the bid set asked for), actions out, in order, with the message faults applied at the sender.
It knows what a robot may know: its id, the cell map, the barrier schedule and the faults
that hit it.

Events: ("sample", Sample), ("idle", tick), ("go", tick), ("stop",), ("set", bids or None).
Actions: ("send", msg) with msg ("hello", version) / ("ready", tick) / ("command", Command);
("fetch_set", cell, round); ("locate", (x, y), auction); ("quarantined", pending);
("join", cell); ("publish", Bid); ("publish_late", Bid); ("delay", ms); ("stopped",).
"""

import logging

from . import faults as fates
from .messages import Command
from .wire import PROTOCOL_VERSION

log = logging.getLogger("gyreswarm_agent")

_WAITING, _SET, _GO, _IDLE_GO, _STOPPED = range(5)


class ProtocolError(Exception):
    def __init__(self, robot, tick, got, expected):
        super().__init__(f"robot {robot} got {got} at tick {tick} while it waited for {expected}")


def _tick_of(event):
    kind = event[0]
    if kind == "sample":
        return event[1].tick
    if kind in ("idle", "go"):
        return event[1]
    return 0


class RobotSide:
    def __init__(self, robot, controller, cellmap, schedule, faults):
        self.robot = robot
        self.controller = controller
        self.map = cellmap
        self.schedule = schedule
        self.faults = faults
        self.phase = (_WAITING, None)
        self.pending = None
        self.bids = []
        self.held = fates.Held()
        self.last_bid = None
        self.actions = []

    def hello(self):
        return ("hello", PROTOCOL_VERSION)

    def handle(self, event):
        """Take `event`; the actions to carry out, in order."""
        self.actions = []
        self._take(event)
        return self.actions

    def _is_auction(self, tick):
        return self.schedule is not None and self.schedule.is_auction(tick)

    def _take(self, event):
        phase, self.phase = self.phase, (_WAITING, None)
        kind = event[0]
        state, held = phase
        if state == _STOPPED:
            self.phase = phase
            return
        if kind == "stop":
            self.phase = (_STOPPED, None)
            self.actions.append(("stopped",))
            return
        if state == _WAITING and kind == "sample":
            sample = event[1]
            self.bids = []
            if self.pending is not None:
                cell, rnd = self.pending
                self.pending = None
                self.phase = (_SET, sample)
                self.actions.append(("fetch_set", cell, rnd))
            else:
                self._after_set(sample)
            return
        if state == _WAITING and kind == "idle":
            tick = event[1]
            pending, self.pending = self.pending, None
            self.actions.append(("quarantined", pending))
            if self._is_auction(tick):
                self.actions.append(("send", ("ready", tick)))
                self.phase = (_IDLE_GO, tick)
            else:
                self.actions.append(("send", ("command", Command.quiet(self.robot, tick))))
            return
        if state == _SET and kind == "set":
            if event[1] is not None:
                self.bids.extend(event[1])
            self._after_set(held)
            return
        if state == _GO and kind == "go":
            self._step(held)
            return
        if state == _IDLE_GO and kind == "go":
            self.actions.append(("send", ("command", Command.quiet(self.robot, held))))
            return
        if state == _GO and kind in ("sample", "idle"):
            log.warning("robot %d missed the auction barrier at tick %d; skipping to tick %d", self.robot, held.tick, _tick_of(event))
            self._take(event)
            return
        if state == _IDLE_GO and kind in ("sample", "idle"):
            self._take(event)
            return
        if kind == "set":
            # A set nobody asked for: nothing to do with it.
            self.phase = phase
            return
        self.phase = phase
        expected = "go" if state in (_GO, _IDLE_GO) else "a sample"
        raise ProtocolError(self.robot, _tick_of(event), kind, expected)

    def _after_set(self, sample):
        """The set is in hand: leave stale buses, then the barrier on auction ticks, else step."""
        auction = self._is_auction(sample.tick)
        self.actions.append(("locate", sample.pos, auction))
        if auction:
            self.actions.append(("send", ("ready", sample.tick)))
            self.phase = (_GO, sample)
        else:
            self._step(sample)

    def _step(self, sample):
        command, bid = self.controller.decide(sample, self.bids)
        self._finish(sample, command, bid)

    def _finish(self, sample, command, bid):
        tick = sample.tick
        for late in self.held.take_due(tick):
            self.actions.append(("publish_late", late))
        if bid is not None and not self.faults.partitioned(bid.cell, tick):
            self.actions.append(("join", bid.cell))
            fate, k = self.faults.bid(self.robot, bid.cell, tick)
            if fate == fates.DELAY:
                self.held.hold(bid, tick + k)
                copies = 0
            else:
                copies = {fates.DROP: 0, fates.DUPLICATE: 2}.get(fate, 1)
            for _ in range(copies):
                self.actions.append(("publish", bid))
            if fate == fates.REORDER and self.last_bid is not None:
                self.actions.append(("publish", self.last_bid))
            self.last_bid = bid
            self.pending = (bid.cell, bid.round)
        here = None if self.faults.is_empty() else self.map.locate(sample.pos[0], sample.pos[1])
        fate, ms = self.faults.command(self.robot, here, tick)
        if fate == fates.SPOIL:
            # It reaches the world unusable (a past tick): a miss.
            command.tick = (tick - 1) & ((1 << 64) - 1)
        elif fate == fates.DELAY:
            self.actions.append(("delay", ms))
        self.actions.append(("send", ("command", command)))
