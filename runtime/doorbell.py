"""A subscriber's doorbell: one futex word in a small shared file that its publishers ring.

The bus's same-host wake-up (:mod:`inhand.runtime.bus`). Every subscriber endpoint owns a
doorbell, the file ``<run directory>/<prefix><name>`` (the private directory of the run, mode
0700, so no other user can reach it), created exclusively with mode 0600 (removed by the
endpoint's close, or at the process's exit if nothing closed it). A publisher maps the
doorbells of its same-host subscribers and, after each commit to its segment, rings them: one
``FUTEX_WAKE_OP`` system call that atomically adds 1 to the word and wakes whoever waits on it.
The subscriber takes the word's value, then says it is about to wait (the second word, the
*flag*: 1 sleeping, 2 spinning), then looks at its segments, and sleeps in ``FUTEX_WAIT`` only
while the word still holds that value, so a ring between its look and its sleep is never lost.
A ringer reads the flag after its commit and makes the system call only when the subscriber
sleeps (it bumps the word with a plain store when it spins, and does nothing when it is
busy: it looks at its segments before it waits again), so a subscriber that never waits (a
node reading ``latest()`` at its tick) costs its publishers nothing. Both sides put a full
memory barrier (:func:`fence`) between their store and their load, so one of them always sees
the other's (a subscriber that misses the record is rung). That holds on x86_64 only (see
:func:`fence`); elsewhere a ringer does not trust the flag: it makes the system call on every
ring (``FUTEX_WAKE_OP``'s atomic add is a full barrier in the kernel), so a sleeping subscriber
is still woken at once.
The word carries no data: whatever value it holds (another process of the user may write
anything there) only makes the subscriber look at its segments, whose headers it checks
anyway; the descriptor of a record is its segment's header (latest slot and seq).

``spin``: a subscriber that owns a core polls the word instead of sleeping (``realtime: spin``
in a launch file; a wake-up then costs no scheduler hop, and the core is busy all the time).

A ringer maps a doorbell only when it is a regular file (not a symlink, not a FIFO) of its own
user with mode 0600 and of the doorbell's size (:class:`inhand.runtime.shm.ForeignSegmentError`
or :class:`inhand.runtime.shm.SegmentError` otherwise). The futex system call is used by a
64-bit Python on Linux on x86_64 and aarch64 (its number; a 32-bit userland on a 64-bit kernel
reports the kernel's machine but has other numbers); elsewhere (:func:`available` False) a
waiter polls the word every 0.5 ms.
"""

from __future__ import annotations

import atexit
import contextlib
import ctypes
import errno
import mmap
import os
import platform
import stat
import threading
import time

from inhand.runtime.shm import ORDERED_STORES, ForeignSegmentError, SegmentError

BELL_BYTES = 64                 # the file: the word, the flag, padding to a cache line
IDLE, SLEEPING, SPINNING = 0, 1, 2          # the flag
_MODE = 0o600
_SYS_FUTEX = ({"x86_64": 202, "aarch64": 98}.get(platform.machine())
              if ctypes.sizeof(ctypes.c_void_p) == 8 else None)
_FUTEX_WAIT, _FUTEX_WAKE_OP = 0, 5          # shared (not FUTEX_PRIVATE_FLAG): across processes
# FUTEX_WAKE_OP's op: *uaddr2 += 1 (FUTEX_OP_ADD 1 << 28, oparg 1 << 12), compare with 0 (unused)
_ADD_ONE = (1 << 28) | (1 << 12)
_WAKE_ALL = 0x7FFFFFFF

if _SYS_FUTEX is not None:
    _libc = ctypes.CDLL(None, use_errno=True)       # CDLL: the GIL is released during a call
    _syscall = _libc.syscall
    _syscall.restype = ctypes.c_long


class _Timespec(ctypes.Structure):
    _fields_ = [("tv_sec", ctypes.c_long), ("tv_nsec", ctypes.c_long)]


_barrier = threading.Lock()
_created: set[str] = set()      # doorbells this process made and has not removed


@atexit.register
def _remove_created() -> None:
    """At exit, the doorbells of endpoints never closed (an exception, or a node host's
    StartInterrupted, between a doorbell's creation and its endpoint's registration with the
    Bus): the node host ends with os._exit after the atexit handlers, and an agent's directory
    outlives the run, so nothing else would remove them."""
    for path in list(_created):
        with contextlib.suppress(OSError):
            os.unlink(path)
    _created.clear()


def fence() -> None:
    """A memory barrier between a store and a later load on x86_64: acquiring a lock is an
    atomic read-modify-write, a locked instruction there, which is a full barrier. (Elsewhere,
    e.g. aarch64, a lock's acquire and release do not order a store before a later load, so
    :meth:`Doorbell.ring` does not rely on it and always makes the system call.)"""
    _barrier.acquire()
    _barrier.release()


_POLL_STEP = 0.0005              # s: how often a waiter looks at the word without the futex


def available() -> bool:
    """Whether this platform has the futex doorbell (else waiters poll the word)."""
    return _SYS_FUTEX is not None


class Doorbell:
    """One doorbell mapped read-write: :meth:`create` (the subscriber's own) or :meth:`open`
    (a publisher's view of a subscriber's)."""

    def __init__(self, path: str, fd: int, owner: bool) -> None:
        self.path, self._owner = path, owner
        try:
            self._mm = mmap.mmap(fd, BELL_BYTES, mmap.MAP_SHARED,
                                 mmap.PROT_READ | mmap.PROT_WRITE)
        finally:
            os.close(fd)
        self._word = ctypes.c_uint32.from_buffer(self._mm)
        self._flag = ctypes.c_uint32.from_buffer(self._mm, 4)
        self._addr = ctypes.c_void_p(ctypes.addressof(self._word))
        self._op = ctypes.c_int(_FUTEX_WAKE_OP)
        self._all = ctypes.c_int(_WAKE_ALL)
        self._ts = _Timespec()
        self._ts_ref = ctypes.byref(self._ts)

    @classmethod
    def create(cls, path: str) -> Doorbell:
        """The endpoint's own doorbell at ``path`` (a stale file of ours there is replaced)."""
        try:
            fd = os.open(path, os.O_RDWR | os.O_CREAT | os.O_EXCL | os.O_NOFOLLOW | os.O_CLOEXEC,
                         _MODE)
        except FileExistsError:    # left by a dead process that had our pid
            os.unlink(path)
            fd = os.open(path, os.O_RDWR | os.O_CREAT | os.O_EXCL | os.O_NOFOLLOW | os.O_CLOEXEC,
                         _MODE)
        try:
            os.fchmod(fd, _MODE)
            os.ftruncate(fd, BELL_BYTES)
        except OSError:
            os.close(fd)
            os.unlink(path)
            raise
        _created.add(path)
        return cls(path, fd, owner=True)

    @classmethod
    def open(cls, path: str) -> Doorbell:
        """Another endpoint's doorbell; ForeignSegmentError unless it is a regular file of this
        user with mode 0600, SegmentError unless it has the doorbell's size."""
        try:
            fd = os.open(path, os.O_RDWR | os.O_NOFOLLOW | os.O_NONBLOCK | os.O_CLOEXEC)
        except OSError as exc:
            if exc.errno == errno.ELOOP:
                raise ForeignSegmentError(f"{path}: a symlink") from None
            if exc.errno in (errno.EACCES, errno.EPERM):
                raise ForeignSegmentError(f"{path}: not writable by this user") from None
            raise
        st = os.fstat(fd)
        mode = stat.S_IMODE(st.st_mode)
        if not stat.S_ISREG(st.st_mode) or st.st_uid != os.geteuid() or mode != _MODE:
            os.close(fd)
            raise ForeignSegmentError(f"{path}: owner uid {st.st_uid}, mode {mode:o}"
                                      f"{'' if stat.S_ISREG(st.st_mode) else ', not a file'}")
        if st.st_size != BELL_BYTES:
            os.close(fd)
            raise SegmentError(f"{path}: {st.st_size} B, a doorbell has {BELL_BYTES}")
        return cls(path, fd, owner=False)

    def value(self) -> int:
        """The word now: take it before looking for news, then :meth:`wait` on it."""
        return self._word.value

    def arm(self, spin: bool = False) -> None:
        """Say that the owner is about to wait (then look for news once more, then
        :meth:`wait`)."""
        self._flag.value = SPINNING if spin else SLEEPING
        fence()

    def disarm(self) -> None:
        """The owner will not wait after all (it found news)."""
        self._flag.value = IDLE

    def ring(self) -> None:
        """After a commit: wake the owner if it waits (add 1 to the word and wake every waiter,
        atomically, in one system call; a plain increment if it spins). Where the flag cannot
        be trusted (not x86_64) every ring is the system call."""
        fence()
        flag = self._flag.value
        if _SYS_FUTEX is not None and (flag == SLEEPING or not ORDERED_STORES):
            _syscall(_SYS_FUTEX, self._addr, self._op, self._all, None, self._addr, _ADD_ONE)
        elif flag:                  # spinning, or a value another process wrote: bump it
            self._word.value += 1

    def wait(self, seen: int, timeout: float, spin: bool = False) -> None:
        """Return once the word differs from ``seen`` (a ring since it was taken), or after
        ``timeout`` s, or spuriously (callers look again either way); the flag is cleared.
        ``spin``: poll the word instead of sleeping."""
        try:
            self._wait(seen, timeout, spin)
        finally:
            self.disarm()

    def _wait(self, seen: int, timeout: float, spin: bool) -> None:
        if spin or _SYS_FUTEX is None:
            word, deadline = self._word, time.monotonic() + timeout
            while word.value == seen and time.monotonic() < deadline:
                if not spin:
                    time.sleep(_POLL_STEP)
            return
        sec = max(0.0, timeout)
        self._ts.tv_sec = int(sec)
        self._ts.tv_nsec = int((sec - int(sec)) * 1e9)
        _syscall(_SYS_FUTEX, self._addr, _FUTEX_WAIT, ctypes.c_uint32(seen), self._ts_ref,
                 None, 0)

    def close(self) -> None:
        """The owner removes the file. The mapping goes with the last reference to this object,
        so a thread still ringing it (a zenoh callback, a publisher) never touches unmapped
        memory."""
        if self._owner:
            _created.discard(self.path)
            try:
                os.unlink(self.path)
            except FileNotFoundError:
                pass
