"""The run's tick clock, as `cellbus/src/ipc/clock.rs` lays it out: a 4 KiB file in the
run's private root (`clock`), mapped by the world and every robot, with three counters a
cache line apart and one "made" word per 64 robots. The world bumps the generation and wakes
every robot with one futex wake; a robot adds one to the reply count after each request and
wakes the world when that completes the count the world expects.

Python has no atomics, so the one read-modify-write a robot does, the add to the reply
count, is done by the kernel: FUTEX_WAKE_OP adds to a futex word atomically. Plain loads
and stores of aligned 32-bit words are atomic on x86-64 and, there, ordered as the Rust
side's acquire and release operations need.
"""

import ctypes
import errno
import mmap
import os
import time

LEN = 4096
GENERATION, REPLIES, TARGET, MADE = 0, 64, 128, 192
BATCH = 64
LAST_BATCH = (LEN - MADE) // 4 - 1

_SYS_FUTEX = 202  # x86-64
_FUTEX_WAIT, _FUTEX_WAKE, _FUTEX_WAKE_OP = 0, 1, 5
_FUTEX_OP_ADD = 1
_FUTEX_OP_CMP_EQ = 0

_libc = ctypes.CDLL(None, use_errno=True)
_libc.syscall.restype = ctypes.c_long


class _Timespec(ctypes.Structure):
    _fields_ = [("tv_sec", ctypes.c_long), ("tv_nsec", ctypes.c_long)]


def _futex(addr, op, val, timeout=None, addr2=None, val3=0):
    ts = None
    if isinstance(timeout, float):
        secs = max(timeout, 0.0)
        ts = ctypes.byref(_Timespec(int(secs), int((secs - int(secs)) * 1e9)))
    elif isinstance(timeout, int):
        ts = ctypes.c_void_p(timeout)  # FUTEX_WAKE_OP's val2, in the timeout's place
    r = _libc.syscall(
        ctypes.c_long(_SYS_FUTEX),
        ctypes.c_void_p(addr),
        ctypes.c_int(op),
        ctypes.c_int(val),
        ts,
        ctypes.c_void_p(addr2 or 0),
        ctypes.c_int(val3),
    )
    return r, (ctypes.get_errno() if r < 0 else 0)


# How a wait ended.
CHANGED, TIMED_OUT, INTERRUPTED = "changed", "timed-out", "interrupted"


class TickClock:
    """The clock the world created at `path`."""

    def __init__(self, path):
        fd = os.open(path, os.O_RDWR)
        try:
            if os.fstat(fd).st_size < LEN:
                raise OSError(errno.EINVAL, f"`{path}` is not a tick clock")
            self._map = mmap.mmap(fd, LEN, mmap.MAP_SHARED, mmap.PROT_READ | mmap.PROT_WRITE)
        finally:
            os.close(fd)
        self._words = {}
        base = ctypes.addressof(ctypes.c_char.from_buffer(self._map))
        self._base = base

    def _word(self, offset):
        w = self._words.get(offset)
        if w is None:
            w = ctypes.c_uint32.from_address(self._base + offset)
            self._words[offset] = w
        return w

    def _addr(self, offset):
        return self._base + offset

    def now(self):
        """The current generation."""
        return self._word(GENERATION).value

    def wait_made(self, robot, timeout):
        """Sleep until the world has made robot `robot`'s `down` blackboard, or `timeout`
        seconds pass; whether it has."""
        offset = MADE + 4 * min(robot // BATCH, LAST_BATCH)
        word = self._word(offset)
        until = time.monotonic() + timeout
        while word.value == 0:
            left = until - time.monotonic()
            if left <= 0:
                return False
            _futex(self._addr(offset), _FUTEX_WAIT, 0, min(left, 0.1))
        return True

    def wait_generation(self, seen, timeout):
        """Sleep until the generation differs from `seen`, or `timeout` seconds pass."""
        word = self._word(GENERATION)
        if word.value != seen:
            return CHANGED
        r, err = _futex(self._addr(GENERATION), _FUTEX_WAIT, seen, float(timeout))
        if r == 0 or err == errno.EAGAIN:
            return CHANGED
        if err == errno.ETIMEDOUT:
            return CHANGED if word.value != seen else TIMED_OUT
        if err == errno.EINTR:
            return INTERRUPTED
        return CHANGED

    def replied(self):
        """My request is sent: add one to the reply count (atomically, by the kernel) and wake
        the world if that completes the count it expects."""
        replies = self._addr(REPLIES)
        op = (_FUTEX_OP_ADD << 28) | (_FUTEX_OP_CMP_EQ << 24) | (1 << 12) | 0
        r, err = _futex(replies, _FUTEX_WAKE_OP, 0, 0, replies, op)
        if r < 0:
            raise OSError(err, "FUTEX_WAKE_OP on the tick clock's reply count failed")
        if self._word(REPLIES).value >= self._word(TARGET).value:
            _futex(replies, _FUTEX_WAKE, 1)

    def close(self):
        self._words.clear()
        try:
            self._map.close()
        except BufferError:
            pass
