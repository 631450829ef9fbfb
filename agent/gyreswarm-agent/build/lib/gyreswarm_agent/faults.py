"""Message faults, as the Rust robot plays them (`cellbus/protocol/src/fault.rs`): what
becomes of a robot's bids and commands while a fault of the scenario is active. Every chance
is a hash of (seed, fault, robot, tick), so the same seed loses the same messages in every
mode and in every language; `tests/test_faults.py` checks the fates against the Rust
function's on many inputs (`tests/vectors/faults.json`).
"""

from bisect import bisect_left

_M64 = (1 << 64) - 1

# Fates of a bid: (kind, ticks) with kind one of these.
SEND, DROP, DELAY, DUPLICATE, REORDER = "send", "drop", "delay", "duplicate", "reorder"
# Fates of a command: SEND, SPOIL or (DELAY, ms).
SPOIL = "spoil"


def _mix(z):
    """SplitMix64's finaliser."""
    z = (z + 0x9E3779B97F4A7C15) & _M64
    z = ((z ^ (z >> 30)) * 0xBF58476D1CE4E5B9) & _M64
    z = ((z ^ (z >> 27)) * 0x94D049BB133111EB) & _M64
    return z ^ (z >> 31)


def chance(seed, fault, robot, tick):
    """A uniform number in [0, 1) from (seed, fault, robot, tick)."""
    key = _mix(_mix(_mix(_mix(seed) ^ fault) ^ robot) ^ tick)
    return (key >> 11) / float(1 << 53)


class MessageFault:
    """One fault, resolved for the robots: active over ticks [from, until)."""

    __slots__ = ("kind", "index", "start", "until", "robots", "cell", "p", "delay")

    def __init__(self, d):
        self.kind = d["kind"]
        self.index = d["index"]
        self.start = d["from"]
        self.until = d["until"]
        self.robots = list(d.get("robots") or [])
        self.cell = d.get("cell")
        self.p = d.get("p", 1.0)
        self.delay = d.get("delay", 0)

    def hits(self, robot, cell, tick):
        if not (self.start <= tick < self.until):
            return False
        if self.cell is not None:
            return cell == self.cell
        i = bisect_left(self.robots, robot)
        return i < len(self.robots) and self.robots[i] == robot


class MessageFaults:
    """The message faults of a run (the spec's `message_faults`), with their seed."""

    def __init__(self, d=None):
        d = d or {}
        self.seed = d.get("seed", 0)
        self.faults = [MessageFault(f) for f in d.get("faults", [])]

    def is_empty(self):
        return not self.faults

    def partitioned(self, cell, tick):
        """Whether `cell` is cut off at `tick`: its robots neither send bids nor wait for a set."""
        return any(f.kind == "partition" and f.cell == cell and f.start <= tick < f.until for f in self.faults)

    def bid(self, robot, cell, tick):
        """The fate of `robot`'s bid in `cell` at `tick`: (kind, ticks) for the first active
        fault that takes it."""
        for f in self.faults:
            if not f.hits(robot, cell, tick):
                continue
            if f.kind == "partition":
                return (DROP, 0)
            if f.kind in ("drop-bids", "delay-bids", "duplicate-bids", "reorder-bids") and chance(self.seed, f.index, robot, tick) < f.p:
                if f.kind == "drop-bids":
                    return (DROP, 0)
                if f.kind == "delay-bids":
                    return (DELAY, max(f.delay, 1))
                if f.kind == "duplicate-bids":
                    return (DUPLICATE, 0)
                return (REORDER, 0)
        return (SEND, 0)

    def command(self, robot, cell, tick):
        """The fate of `robot`'s command at `tick`, sent from `cell` (None: outside every
        cell): (kind, ms)."""
        for f in self.faults:
            if not f.hits(robot, cell, tick):
                continue
            if f.kind == "drop-commands" and chance(self.seed, f.index, robot, tick) < f.p:
                return (SPOIL, 0)
            if f.kind == "delay-commands" and chance(self.seed, f.index, robot, tick) < f.p:
                return (DELAY, f.delay)
        return (SEND, 0)


class Held:
    """Bids held back by `delay-bids`, with the tick each is due."""

    def __init__(self):
        self.due = []

    def hold(self, bid, until):
        self.due.append((until, bid))

    def is_empty(self):
        return not self.due

    def take_due(self, tick):
        """The held bids due at `tick` or before, in the order they were held."""
        if not self.due:
            return []
        out = [b for (t, b) in self.due if t <= tick]
        self.due = [(t, b) for (t, b) in self.due if t > tick]
        return out
