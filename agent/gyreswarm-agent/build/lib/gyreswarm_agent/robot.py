"""A robot's loop, as `cellbus/src/ipc/robot.rs` runs it: the side's actions carried out on
the robot's link to the world and on the bus of its cell (join, claim, publish, the round's
set, when to let go of a membership), and what comes in fed back to the side."""

import logging
import time

from . import wire
from .messages import Bid, Sample

log = logging.getLogger("gyreswarm_agent")

STOPPED, SIGNALLED = "stopped", "signalled"


class UnknownMessage(Exception):
    pass


def _event(w):
    """The side's event for a `ToRobotWire`."""
    s = w.sample
    if w.kind == wire.TO_ROBOT_SAMPLE:
        return ("sample", Sample(s.robot, s.tick, s.t, (s.pos[0], s.pos[1]), (s.flow[0], s.flow[1])))
    if w.kind == wire.TO_ROBOT_GO:
        return ("go", s.tick)
    if w.kind == wire.TO_ROBOT_STOP:
        return ("stop",)
    if w.kind == wire.TO_ROBOT_IDLE:
        return ("idle", s.tick)
    raise UnknownMessage(f"the world sent a message of unknown kind {w.kind} at tick {s.tick}")


def _send(link, robot, msg):
    kind = msg[0]
    if kind == "hello":
        link.send(wire.to_world(wire.TO_WORLD_HELLO, robot, 0, version=msg[1]))
    elif kind == "ready":
        link.send(wire.to_world(wire.TO_WORLD_READY, robot, msg[1]))
    else:
        c = msg[1]
        link.send(wire.to_world(wire.TO_WORLD_COMMAND, robot, c.tick, mode=c.mode, u=(c.u[0], c.u[1])))


def run(side, link, cellmap, bus, patience, set_wait, stopping, alive, profile=None):
    """Run `side` over `link` and the cell buses of `bus` until the world stops it (STOPPED),
    `stopping()` says so (SIGNALLED), or the world is gone (an error). With `profile`, every
    hop is recorded into it."""
    robot = side.robot
    _send(link, robot, side.hello())
    member = None
    retired = None
    received_ns = bid_sent_ns = 0
    sampled = False
    while True:
        if stopping():
            return SIGNALLED
        w = link.recv(patience, stopping, alive)
        if w is None:
            return SIGNALLED
        event = _event(w)
        if event[0] == "sample":
            sampled = True
            received_ns = wire.now_ns()
            if profile is not None:
                profile.first_sample()
                profile.hops["sample"].record(received_ns - w.sample.sent_ns)
        elif event[0] == "idle":
            sampled = False
        # The membership left at the previous tick goes now: every member has read its set.
        if retired is not None:
            retired.close()
            retired = None
        while True:
            actions = side.handle(event)
            fetched = None
            for a in actions:
                kind = a[0]
                if kind == "send":
                    if sampled and profile is not None and a[1][0] == "command":
                        profile.hops["compute"].record(wire.now_ns() - received_ns)
                        sampled = False
                    _send(link, robot, a[1])
                elif kind == "fetch_set":
                    _, cell, rnd = a
                    if member is not None and member.cell == cell:
                        got, bids = member.round_set(rnd, time.monotonic() + set_wait)
                        if got and profile is not None:
                            now = wire.now_ns()
                            profile.hops["round"].record(now - bid_sent_ns)
                            for b in bids:
                                if b.robot != robot:
                                    profile.hops["bid"].record(now - b.sent_ns)
                        if not got:
                            log.warning("robot %d: no bid set from cell %d's auctioneer in time for round %d; deciding alone", robot, cell, rnd)
                        fetched = (got, [Bid(b.robot, b.cell, b.tick, b.round, b.distance) for b in bids])
                    else:
                        log.warning("robot %d: bid in cell %d without a cell bus membership", robot, cell)
                        fetched = (True, [])
                elif kind == "locate":
                    _, pos, auction = a
                    here = cellmap.locate(pos[0], pos[1])
                    if member is not None and member.cell != here:
                        # On auction ticks at once, before the barrier, so no auctioneer lets
                        # go while bids are on their way to it.
                        if auction:
                            member.close()
                            member = None
                        else:
                            retired, member = member, None
                elif kind == "quarantined":
                    pending = a[1]
                    if pending is not None and member is not None and member.cell == pending[0] and member.is_auctioneer():
                        member.round_set(pending[1], time.monotonic())
                    retired, member = member, None
                elif kind == "join":
                    cell = a[1]
                    if member is None or member.cell != cell:
                        if member is not None:
                            member.close()
                        member = bus.join(cell)
                    bus.claim(member)
                elif kind == "publish":
                    if member is not None:
                        bid_sent_ns = wire.now_ns()
                        reached = member.publish(wire.bid_wire(a[1], bid_sent_ns))
                        if reached != 1:
                            log.warning("robot %d: a bid reached no auctioneer (tick %d, cell %d, reached %d)", robot, a[1].tick, a[1].cell, reached)
                elif kind == "publish_late":
                    if member is not None and member.cell == a[1].cell:
                        member.publish(wire.bid_wire(a[1], wire.now_ns()))
                elif kind == "delay":
                    time.sleep(a[1] / 1000.0)
                elif kind == "stopped":
                    return STOPPED
            if fetched is None:
                break
            got, bids = fetched
            event = ("set", bids if got else None)
