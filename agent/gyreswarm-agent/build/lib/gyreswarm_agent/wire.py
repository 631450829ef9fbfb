"""The wire: the fixed-size layouts the world and a robot exchange, exactly as the Rust
side lays them out (`cellbus/src/ipc/wire.rs`): the same field order, sizes, padding and
iceoryx2 type names. `tests/test_wire.py` checks every size, offset and name against
`tests/vectors/wire.json`, which a Rust test writes from the Rust types themselves.

Every message carries `sent_ns`, the sender's CLOCK_MONOTONIC time at sending.
"""

import ctypes
import os
import time

#: The protocol's version (`cellbus::protocol::PROTOCOL_VERSION`). A robot says it in its
#: hello; a world refuses another.
PROTOCOL_VERSION = 3


def _type_name(name):
    """The iceoryx2 type name a Rust `#[type_name(...)]` gives the type."""

    @classmethod
    def type_name(cls):
        return name

    return type_name


class WireSample(ctypes.Structure):
    """`Sample` on the wire."""

    _fields_ = [
        ("tick", ctypes.c_uint64),
        ("sent_ns", ctypes.c_uint64),
        ("robot", ctypes.c_uint32),
        ("_pad", ctypes.c_uint32),
        ("t", ctypes.c_double),
        ("pos", ctypes.c_double * 2),
        ("flow", ctypes.c_double * 2),
    ]
    type_name = _type_name("gyreswarm::Sample/1")


class WireBid(ctypes.Structure):
    """`Bid` on the wire."""

    _fields_ = [
        ("tick", ctypes.c_uint64),
        ("sent_ns", ctypes.c_uint64),
        ("robot", ctypes.c_uint32),
        ("cell", ctypes.c_uint32),
        ("round", ctypes.c_uint64),
        ("distance", ctypes.c_double),
    ]
    type_name = _type_name("gyreswarm::Bid/1")


class WireCommand(ctypes.Structure):
    """`Command` on the wire; `mode` is a `Mode` value."""

    _fields_ = [
        ("tick", ctypes.c_uint64),
        ("sent_ns", ctypes.c_uint64),
        ("robot", ctypes.c_uint32),
        ("mode", ctypes.c_uint32),
        ("u", ctypes.c_double * 2),
    ]
    type_name = _type_name("gyreswarm::Command/1")


# What a ToRobotWire says.
TO_ROBOT_SAMPLE, TO_ROBOT_GO, TO_ROBOT_STOP, TO_ROBOT_IDLE = 1, 2, 3, 4


class ToRobotWire(ctypes.Structure):
    """World -> robot: `kind` says which; the sample's `tick` is the tick of every kind."""

    _fields_ = [("kind", ctypes.c_uint32), ("_pad", ctypes.c_uint32), ("sample", WireSample)]
    type_name = _type_name("gyreswarm::ToRobot/1")


# What a ToWorldWire says.
TO_WORLD_HELLO, TO_WORLD_READY, TO_WORLD_COMMAND = 1, 2, 3


class ToWorldWire(ctypes.Structure):
    """Robot -> world: `kind` says which; the command's `tick` and `robot` identify every
    kind; `pid` is the sending process's, so the world can tell a dead robot from a slow one."""

    _fields_ = [
        ("kind", ctypes.c_uint32),
        ("pid", ctypes.c_uint32),
        ("version", ctypes.c_uint32),
        ("_pad", ctypes.c_uint32),
        ("command", WireCommand),
    ]
    type_name = _type_name("gyreswarm::ToWorld/3")


class DownWire(ctypes.Structure):
    """The value of a robot's `down` blackboard: the world's latest answer, the `seq` of the
    request it answers, and the incarnation whose `up` blackboard a new process writes."""

    _fields_ = [("answers", ctypes.c_uint64), ("up", ctypes.c_uint32), ("_pad", ctypes.c_uint32), ("message", ToRobotWire)]
    type_name = _type_name("gyreswarm::Down/1")


class UpWire(ctypes.Structure):
    """The value of a robot's `up` blackboard: its latest request, numbered."""

    _fields_ = [("seq", ctypes.c_uint64), ("message", ToWorldWire)]
    type_name = _type_name("gyreswarm::Up/1")


#: Every layout, by its Rust name.
LAYOUTS = {
    "WireSample": WireSample,
    "WireBid": WireBid,
    "WireCommand": WireCommand,
    "ToRobotWire": ToRobotWire,
    "ToWorldWire": ToWorldWire,
    "DownWire": DownWire,
    "UpWire": UpWire,
}


def now_ns():
    """CLOCK_MONOTONIC in nanoseconds, as every message's `sent_ns` (the Rust side's `now_ns`)."""
    return time.clock_gettime_ns(time.CLOCK_MONOTONIC)


_PID = os.getpid()


def to_world(kind, robot, tick, mode=0, u=(0.0, 0.0), version=PROTOCOL_VERSION):
    """A robot's request, stamped now, from this process."""
    command = WireCommand(tick=tick, sent_ns=now_ns(), robot=robot, mode=mode)
    command.u[0], command.u[1] = u
    return ToWorldWire(kind=kind, pid=_PID, version=version, _pad=0, command=command)


def bid_wire(bid, sent_ns):
    """A `Bid` (see `side.Bid`) on the wire."""
    return WireBid(tick=bid.tick, sent_ns=sent_ns, robot=bid.robot, cell=bid.cell, round=bid.round, distance=bid.distance)
