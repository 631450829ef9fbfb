"""`python -m gyreswarm_agent --spec FILE --robot ID [--world-pid PID]`: one robot of a
multi-process swarm, started by `harness run` (an `[[agent]]` table's program), not by hand.

Exit codes, as the Rust agent's: 0 when the world ended the run (or on SIGUSR1, the
harness's `exit` fault), 3 when a signal (SIGTERM, SIGINT) ended it, 1 on any failure (the
message on stderr names the robot and what failed), 2 on a usage error.
"""

import json
import logging
import os
import select
import signal
import sys

USAGE = """usage: python -m gyreswarm_agent --spec FILE --robot ID [--world-pid PID]

One robot of a multi-process swarm, in Python, started by `harness run`, not by hand.
  --spec FILE       the run's agent spec (JSON, written by the harness)
  --robot ID        this robot's id, 0..N
  --world-pid PID   the world process, checked whenever the world is silent for a while"""


def parse(argv):
    spec = robot = world_pid = None
    it = iter(argv)
    for flag in it:
        if flag in ("-h", "--help"):
            return None
        if flag not in ("--spec", "--robot", "--world-pid", "--fork"):
            raise ValueError(f"unexpected argument `{flag}`")
        value = next(it, None)
        if value is None:
            raise ValueError(f"{flag} needs a value")
        if flag == "--spec":
            spec = value
        elif flag == "--robot":
            robot = _number(flag, value)
        elif flag == "--world-pid":
            world_pid = _number(flag, value)
        else:
            raise ValueError("--fork: the Python agent starts one robot per process; give --robot ID")
    if spec is None or robot is None:
        raise ValueError("--spec and --robot are required")
    return spec, robot, world_pid


def _number(flag, value):
    try:
        n = int(value, 10)
    except ValueError:
        raise ValueError(f"{flag}: `{value}` is not a number") from None
    if n < 0 or n >= 1 << 32:
        raise ValueError(f"{flag}: `{value}` is out of range")
    return n


class World:
    """Whether the world process still runs (a zombie does not): a pidfd, readable once it
    has exited."""

    def __init__(self, pid):
        self.fd = None
        if pid is not None:
            try:
                self.fd = os.pidfd_open(pid)
            except ProcessLookupError:
                self.fd = -1

    def alive(self):
        if self.fd is None:
            return True
        if self.fd < 0:
            return False
        readable, _, _ = select.select([self.fd], [], [], 0)
        return not readable


def main(argv=None):
    argv = sys.argv[1:] if argv is None else argv
    try:
        args = parse(argv)
    except ValueError as e:
        print(f"gyreswarm_agent: {e}\n{USAGE}", file=sys.stderr)
        return 2
    if args is None:
        print(USAGE)
        return 0
    spec_path, robot, world_pid = args
    level = os.environ.get("GYRESWARM_LOG", "warn").rsplit("=", 1)[-1].rsplit(",", 1)[-1].strip().upper()
    logging.basicConfig(level=getattr(logging, {"WARN": "WARNING"}.get(level, level), logging.WARNING), stream=sys.stderr, format="%(levelname)s gyreswarm_agent: %(message)s")
    stop = {"signalled": False, "vanish": False}

    def on_signal(signum, _frame):
        stop["signalled"] = True
        if signum == signal.SIGUSR1:
            stop["vanish"] = True

    for s in (signal.SIGINT, signal.SIGTERM, signal.SIGUSR1):
        signal.signal(s, on_signal)
    try:
        from .process import run_robot

        with open(spec_path) as f:
            try:
                spec = json.load(f)
            except json.JSONDecodeError as e:
                raise RuntimeError(f"the agent spec `{spec_path}` is malformed: {e}") from None
        if robot >= spec["robots"]:
            print(f"gyreswarm_agent: --robot {robot}: the run has robots 0..{spec['robots']} only\n{USAGE}", file=sys.stderr)
            return 2
        end = run_robot(spec, robot, World(world_pid), lambda: stop["signalled"])
    except Exception as e:  # noqa: BLE001 -- every failure is this robot's, named on stderr
        print(f"gyreswarm_agent {robot}: {type(e).__name__}: {e}", file=sys.stderr)
        return 1
    if end == "stopped" or stop["vanish"]:
        return 0
    return 3


if __name__ == "__main__":
    sys.exit(main())
