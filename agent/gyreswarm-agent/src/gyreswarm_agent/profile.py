"""What a profiled robot (`harness run --profile`, `harness profile`) leaves for the harness,
as the Rust robot does (`agent/src/process.rs`): its hops' histograms and its process's
costs, CPU counted from its first sample, in `<root>/latency/<robot>.json`."""

import json
import logging
import os
import resource
import time

log = logging.getLogger("gyreswarm_agent")


def _round2(ns):
    """`ns` to two significant digits, as the Rust side's histograms keep it."""
    ns = max(int(ns), 1)
    scale = 1
    while ns >= 100:
        ns //= 10
        scale *= 10
    return ns * scale


class Hop:
    def __init__(self):
        self.counts = {}

    def record(self, ns):
        v = _round2(ns)
        self.counts[v] = self.counts.get(v, 0) + 1

    def buckets(self):
        return sorted(self.counts.items())


def _status_kib(status, key):
    for line in status.splitlines():
        if line.startswith(key):
            return int(line.split()[1])
    return 0


def own():
    """This process's costs now (`ProcStats::own`)."""
    u = resource.getrusage(resource.RUSAGE_SELF)
    try:
        with open("/proc/self/status") as f:
            status = f.read()
        fds = len(os.listdir("/proc/self/fd"))
        with open("/proc/self/maps") as f:
            maps = sum(1 for _ in f)
    except OSError:
        status, fds, maps = "", 0, 0
    return {
        "user_s": u.ru_utime,
        "system_s": u.ru_stime,
        "cpu_s": time.clock_gettime(time.CLOCK_PROCESS_CPUTIME_ID),
        "peak_rss_kib": _status_kib(status, "VmHWM:"),
        "rss_kib": _status_kib(status, "VmRSS:"),
        "fds": fds,
        "maps": maps,
    }


class Profile:
    """A robot's hops and its costs from its first sample."""

    def __init__(self):
        self.hops = {name: Hop() for name in ("sample", "compute", "bid", "round")}
        self.first = None

    def first_sample(self):
        if self.first is None:
            self.first = own()

    def leave(self, spec, robot):
        now = own()
        if self.first is not None:
            for k in ("user_s", "system_s", "cpu_s"):
                now[k] = max(now[k] - self.first[k], 0.0)
        stored = {"hops": {name: hop.buckets() for name, hop in self.hops.items()}, "process": now}
        directory = os.path.join(spec["shm"], spec["namespace"], "latency")
        path = os.path.join(directory, f"{robot}.json")
        try:
            os.makedirs(directory, exist_ok=True)
            with open(path, "w") as f:
                json.dump(stored, f)
        except OSError as e:
            log.warning("robot %d cannot leave its latency histograms in %s: %s", robot, path, e)
