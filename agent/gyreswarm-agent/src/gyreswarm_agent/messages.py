"""The protocol's domain messages (`cellbus/protocol/src/msg.rs`), as plain objects."""

# `Mode` values, as the wire carries them.
MODE_PASSIVE, MODE_STAY_PASSIVE, MODE_STAY_ACTIVE, MODE_LEAVE, MODE_OUTSIDE, MODE_TRANSIT, MODE_HOLD = range(7)


class Sample:
    """What the world tells one robot each tick: its own position and the fluid velocity there."""

    __slots__ = ("robot", "tick", "t", "pos", "flow")

    def __init__(self, robot, tick, t, pos, flow):
        self.robot, self.tick, self.t, self.pos, self.flow = robot, tick, t, pos, flow


class Command:
    """The control a robot holds over the next control period, with its mode."""

    __slots__ = ("robot", "tick", "mode", "u")

    def __init__(self, robot, tick, mode, u):
        self.robot, self.tick, self.mode, self.u = robot, tick, mode, u

    @staticmethod
    def quiet(robot, tick):
        return Command(robot, tick, MODE_PASSIVE, [0.0, 0.0])


class Bid:
    """A robot's bid in its cell's auction round: its distance to the cell's boundary."""

    __slots__ = ("robot", "cell", "tick", "round", "distance")

    def __init__(self, robot, cell, tick, round, distance):
        self.robot, self.cell, self.tick, self.round, self.distance = robot, cell, tick, round, distance

    def __eq__(self, other):
        return isinstance(other, Bid) and (self.robot, self.cell, self.tick, self.round, self.distance) == (
            other.robot,
            other.cell,
            other.tick,
            other.round,
            other.distance,
        )

    def __repr__(self):
        return f"Bid(robot={self.robot}, cell={self.cell}, tick={self.tick}, round={self.round}, distance={self.distance!r})"
