"""The robot's end of its tick link to the world (`cellbus/src/ipc/link.rs`): the run's
iceoryx2 configuration and node, its `down` blackboard (the world writes its answers, this
robot reads them) and its own `up` blackboard (this process writes its requests, the world
reads them), and the tick clock that wakes it."""

import ctypes
import os
import time

import iceoryx2 as iox2

from . import clock as tick_clock
from . import wire

Key = ctypes.c_uint64
KEY = Key(0)
BOARD_READERS, BOARD_NODES = 2, 3
#: How long a robot's process waits for the world to make its link.
OPEN_PATIENCE = 10.0
WORLD_CHECK, WORLD_CHECK_LONG = 0.1, 1.0


class WorldGone(Exception):
    pass


class NoLink(Exception):
    pass


def config(namespace, shm):
    """The iceoryx2 configuration every process of the run uses (`RunNamespace::config`)."""
    cfg = iox2.config.default()
    g = cfg.global_cfg
    g.root_path = iox2.Path.new(f"{os.path.join(shm, namespace)}/")
    g.prefix = iox2.FileName.new(f"{namespace}_")
    g.node.cleanup_dead_nodes_on_creation = False
    g.node.cleanup_dead_nodes_on_destruction = False
    g.service.cleanup_dead_nodes_on_open = False
    # Hundreds of processes open services at once on two cores.
    g.creation_timeout = iox2.Duration.from_secs(10)
    cfg.defaults.publish_subscribe.subscriber_expired_connection_buffer = 4
    return cfg


def node(cfg, name):
    return iox2.NodeBuilder.new().name(iox2.NodeName.new(name)).config(cfg).signal_handling_mode(iox2.SignalHandlingMode.Disabled).create(iox2.ServiceType.Ipc)


def down_name(robot):
    return f"gyreswarm/robot/{robot}/down"


def up_name(robot, incarnation):
    return f"gyreswarm/robot/{robot}/up/{incarnation}"


class RobotLink:
    """Robot `robot`'s link: opened once the world has made its `down` blackboard; a new
    process of a robot whose previous one died waits until the world names its incarnation."""

    def __init__(self, spec, robot):
        self.robot = robot
        self.cfg = config(spec["namespace"], spec["shm"])
        self.node = node(self.cfg, f"robot-{robot}")
        root = os.path.join(spec["shm"], spec["namespace"])
        self.clock = tick_clock.TickClock(os.path.join(root, "clock"))
        started = time.monotonic()
        if not self.clock.wait_made(robot, OPEN_PATIENCE):
            raise NoLink(f"robot {robot}'s link did not open within {OPEN_PATIENCE:.0f} s: the world did not make its blackboard")

        def retry(e):
            if time.monotonic() - started >= OPEN_PATIENCE:
                raise NoLink(f"robot {robot}'s link did not open within {OPEN_PATIENCE:.0f} s: {e}") from e
            time.sleep(0.002)

        while True:
            try:
                board = self.node.service_builder(iox2.ServiceName.new(down_name(robot))).blackboard_opener(Key).max_readers(BOARD_READERS).max_nodes(BOARD_NODES).open()
                # The reader first: the world opens our `up` once it sees it.
                self._reader = board.reader_builder().create()
                self.down = self._reader.entry(KEY, wire.DownWire)
                self._down_board = board
                break
            except Exception as e:  # noqa: BLE001 -- iceoryx2 raises its own classes
                retry(e)
        # The incarnation the world names; made again if the world named another meanwhile.
        while True:
            incarnation = self._read().up
            try:
                up_board = (
                    self.node.service_builder(iox2.ServiceName.new(up_name(robot, incarnation)))
                    .blackboard_creator(Key)
                    .max_readers(BOARD_READERS)
                    .max_nodes(BOARD_NODES)
                    .add(KEY, wire.UpWire())
                    .create()
                )
                writer = up_board.writer_builder().create()
                up = writer.entry(KEY, wire.UpWire)
            except Exception as e:  # noqa: BLE001
                retry(e)
                continue
            if self._read().up == incarnation:
                self._up_board, self._writer, self.up = up_board, writer, up
                break
            for port in (up, writer):
                port.delete()
            del up_board
        self.seq = incarnation << 32
        self.seen = self.clock.now()

    def _read(self):
        return self.down.get().decode_as(wire.DownWire)

    def send(self, message):
        """Write `message` (a ToWorldWire) for the world and count it on the clock."""
        self.seq += 1
        self.up.update_with_copy(wire.UpWire(seq=self.seq, message=message))
        self.clock.replied()

    def recv(self, patience, stopping, alive):
        """The world's answer to the last request (a ToRobotWire), or None if `stopping()`.
        Raises WorldGone when the world has not answered and its process is gone."""
        started = time.monotonic()
        check = WORLD_CHECK
        while True:
            waited = self.clock.wait_generation(self.seen, min(patience, check))
            generation = self.clock.now()
            value = self._read()
            # A signal first, also when the answer is there, as the Rust robot does.
            if stopping():
                return None
            if value.answers == self.seq:
                self.seen = generation
                return value.message
            if waited == tick_clock.CHANGED:
                self.seen = generation
            elif waited == tick_clock.TIMED_OUT:
                if not alive():
                    raise WorldGone(f"the world did not answer robot {self.robot} for {int((time.monotonic() - started) * 1000)} ms and its process is gone")
                check = min(check * 2, WORLD_CHECK_LONG)
