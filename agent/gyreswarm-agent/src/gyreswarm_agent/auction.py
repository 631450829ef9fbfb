"""The paper's auction controller (Algorithm 1 with the hybrid law of eq. (3)), written as
`agent/src/controller.rs` writes it: the same formulas in the same order of operations, so a
Python robot decides the same bits as a Rust one. Also the passive drifter, and the auction
schedule (`cellbus/protocol/src/schedule.rs`).

A policy here is any object with `decide(sample, bids) -> (Command, Bid or None)`.
"""

import math
import struct

from .cellmap import rmin
from .messages import MODE_LEAVE, MODE_OUTSIDE, MODE_PASSIVE, MODE_STAY_ACTIVE, MODE_STAY_PASSIVE, Bid, Command


def rust_round(x):
    """Rust's `f64::round`: halves away from zero."""
    r = math.floor(x)
    if x - r >= 0.5:
        r += 1
    return r if x >= 0 else -rust_round(-x)


class ScheduleError(ValueError):
    pass


class Schedule:
    """Which control ticks start an auction round and which lie in the actuation window."""

    def __init__(self, t_a, t_c, control_dt):
        ticks = t_a / control_dt
        whole = rust_round(ticks) if math.isfinite(ticks) else ticks
        if not math.isfinite(ticks) or whole < 2.0 or abs(ticks - whole) > 1e-6 * max(whole, 1.0):
            raise ScheduleError(f"T_a = {t_a} is not a whole number of at least two control periods of {control_dt}")
        if not math.isfinite(t_c) or t_c < 0.0 or t_c > t_a:
            raise ScheduleError(f"T_c = {t_c} must lie in [0, T_a = {t_a}]")
        self.ticks_per_auction = int(whole)
        self.active_ticks = min(int(rust_round(t_c / control_dt)), self.ticks_per_auction)

    def split(self, tick):
        """(round, tick within the round)."""
        return divmod(tick, self.ticks_per_auction)

    def is_auction(self, tick):
        return tick % self.ticks_per_auction == 0


def _total_key(d):
    """The key of Rust's `f64::total_cmp`."""
    bits = struct.unpack("<q", struct.pack("<d", d))[0]
    return bits ^ ((bits >> 63) & 0x7FFFFFFFFFFFFFFF)


def outward_normal(px, py, fx, fy, cx, cy, flow_floor):
    """The unit vector n of eq. (3): perpendicular to the measured flow, on the side pointing
    away from the cell's centroid; radial where the flow is slower than `flow_floor`."""
    rx, ry = px - cx, py - cy
    speed = math.sqrt(fx * fx + fy * fy)
    if speed > flow_floor and math.isfinite(speed):
        nx, ny = -fy / speed, fx / speed
        if nx * rx + ny * ry < 0.0:
            return (-nx, -ny)
        return (nx, ny)
    r = math.sqrt(rx * rx + ry * ry)
    if r > 0.0 and math.isfinite(r):
        return (rx / r, ry / r)
    return (1.0, 0.0)


_STAY, _LEAVE = 0, 1


class Auction:
    """The paper's distributed auction controller."""

    def __init__(self, robot, controller, control_dt, cellmap, desired):
        self.robot = robot
        self.c = controller["c"]
        self.d_min = controller["d_min"]
        self.flow_floor = controller["flow_floor"]
        self.schedule = Schedule(controller["T_a"], controller["T_c"], control_dt)
        self.map = cellmap
        self.desired = desired
        self.task = (_STAY, None)
        self.pending = None
        self.cell = None

    def decide(self, sample, bids):
        px, py = sample.pos
        fx, fy = sample.flow
        cell = self.map.locate_from(px, py, self.cell)
        self.cell = cell
        if self.pending is not None:
            own, self.pending = self.pending, None
            self.task = self._decide(own, bids)
        if self.task[0] == _LEAVE and cell != self.task[1]:
            self.task = (_STAY, None)
        command = Command(self.robot, sample.tick, MODE_OUTSIDE, [0.0, 0.0])
        if cell is None:
            return command, None
        distance = self.map.distance_to_boundary(px, py, cell)
        rnd, within = self.schedule.split(sample.tick)
        bid = Bid(self.robot, cell, sample.tick, rnd, distance) if within == 0 else None
        self.pending = bid
        if self.task[0] == _LEAVE:
            mode, sign = MODE_LEAVE, 1.0
        elif distance < self.d_min:
            mode, sign = MODE_STAY_ACTIVE, -1.0
        else:
            mode, sign = MODE_STAY_PASSIVE, 0.0
        command.mode = mode
        if sign != 0.0 and within < self.schedule.active_ticks:
            cx, cy = self.map.centroid(cell)
            nx, ny = outward_normal(px, py, fx, fy, cx, cy, self.flow_floor)
            k = sign * self.c
            command.u = [nx * k, ny * k]
        return command, bid

    def _decide(self, own, bids):
        """Algorithm 1 for our own cell at the round of `own`: rank the round's bids of that
        cell by distance to the boundary (nearest first, ties by robot id); if the cell holds
        more robots than desired, the first N_i - N-bar_i leave and the rest stay. Bids of
        another round or cell are ignored, a robot's duplicates count once with its nearest
        claim, and our own bid counts even if the bus did not hand it back."""
        counted = [b for b in bids if b.round == own.round and b.cell == own.cell and b.robot != own.robot and math.isfinite(b.distance)]
        counted.sort(key=lambda b: b.robot)
        own_key = (_total_key(own.distance), own.robot)
        members, ahead = 1, 0
        current = None
        for b in counted + [None]:
            if b is not None and current is not None and current[0] == b.robot:
                current = (current[0], rmin(current[1], b.distance))
                continue
            if current is not None:
                members += 1
                if (_total_key(current[1]), current[0]) < own_key:
                    ahead += 1
            current = None if b is None else (b.robot, b.distance)
        desired = self.desired[own.cell] if own.cell < len(self.desired) else 0
        surplus = max(members - desired, 0)
        return (_LEAVE, own.cell) if ahead < surplus else (_STAY, None)


class Passive:
    """A passive drifter: never actuates, never bids."""

    def __init__(self, robot):
        self.robot = robot

    def decide(self, sample, bids):
        return Command(self.robot, sample.tick, MODE_PASSIVE, [0.0, 0.0]), None


#: The policies the Python agent runs, by the name a scenario gives them.
POLICIES = ("auction", "passive")


def make_controller(robot, spec, cellmap):
    """The controller of robot `robot` for the spec's `controller.policy`."""
    controller = spec["controller"]
    policy = controller.get("policy", "auction")
    if policy == "auction":
        return Auction(robot, controller, spec["control_dt"], cellmap, spec["desired"])
    if policy == "passive":
        return Passive(robot)
    raise ValueError(f"policy `{policy}` is not one the Python agent runs ({', '.join(POLICIES)}); run it with a program that does")
