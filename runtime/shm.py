"""Shared-memory segments of the bus: one per publisher, a ring of slots guarded by range locks.

A segment is the file ``/dev/shm/inhand.<run_id>.<pid>.<n>`` (``n`` counts the publishers of the
process). Layout, all little endian::

    [0, 64)          header: magic "INHS", version u32, slots u32, pad, stride u64,
                     size u64 (record bytes), last_slot u32, pad, last_seq u64
    [64 + i*stride)  slot i: gen u64 (seq of the record it holds, 0 = empty or being written),
                     pad to 64, then the record (size bytes)

Exclusion is by open-file-description (OFD) byte-range locks on each slot's range: the writer
takes a slot with a write lock (which fails while any reader pins it) and sets its gen to 0
under that lock, a reader holds a read lock (a *pin*) while it looks at one and accepts it only
when its gen, read under the pin, is the seq it expects (never 0). Neither side ever blocks:
the writer skips pinned slots, a reader that cannot pin a slot (the writer is taking it) or
finds gen 0 (the writer is filling it) treats it as stale. Where stores become visible in
program order (x86_64) the writer releases its lock as soon as gen is 0, so its commit (the
record header, then gen, then the segment's latest) is plain stores; elsewhere it holds the lock
until the commit, whose unlock orders them. The kernel drops the locks of a process that dies,
so a crashed reader never blocks a writer and a crashed writer leaves a slot with gen 0, which
no reader accepts.

Ownership: a writer creates its segment exclusively with mode 0600; a reader maps a segment
only when it is a regular file (not a symlink, not a FIFO) owned by the reader's own user with
mode 0600 (:class:`ForeignSegmentError` otherwise), so no other user can feed it records.

A reader checks the header before it maps anything: the magic and version, 1..MAX_SLOTS slots,
the stride its record size implies, and a file at least as long as the header says; a segment
that fails is a :class:`SegmentError` (the bus drops it and counts it as bad input).
"""

from __future__ import annotations

import atexit
import errno
import fcntl
import mmap
import os
import platform
import re
import stat
import struct
from pathlib import Path

import numpy as np

SHM_DIR = Path("/dev/shm")
PREFIX = "inhand."
RUN_ID_RE = re.compile(r"^[A-Za-z0-9_-]{1,64}$")
_NAME_RE = re.compile(re.escape(PREFIX) + r"([A-Za-z0-9_-]{1,64})\.([0-9]{1,10})\.([0-9]{1,19})")

_MAGIC = b"INHS"
_VERSION = 1
# magic, version, slots, stride, size, last_slot, last_seq
_HEADER = struct.Struct("<4sII4xQQI4xQ")
HEADER_BYTES = 64
_SLOT_HEAD = 64
_GEN = struct.Struct("<Q")
RECORD_HEAD = struct.Struct("<qQ")         # a record's header (messages.HEADER): stamp, seq
_RECORD_MIN = RECORD_HEAD.size
_LAST = struct.Struct("<I4xQ")
_LAST_OFFSET = 32
_FLOCK = "hhqqi4x"                         # struct flock on Linux (x86_64, aarch64)
MAX_SLOTS = 1024                           # a header claiming more slots is not ours
# stores become visible to other cores in program order (total store order), and a locked
# instruction (a lock's acquire) orders a store before a later load: x86_64
ORDERED_STORES = platform.machine() in ("x86_64", "AMD64")

_created: set[Path] = set()                # segments this process made and has not removed
_MODE = 0o600                              # the only mode a segment may have


class ForeignSegmentError(OSError):
    """A segment that is not one of this user's (another owner, another mode, not a file)."""


def segment_name(run_id: str, pid: int, index: int) -> str:
    """The file name (in /dev/shm) of publisher ``index`` of process ``pid`` in run ``run_id``."""
    return f"{PREFIX}{run_id}.{pid}.{index}"


def parse_name(name: str) -> tuple[str, int, int] | None:
    """(run_id, pid, index) of a segment name, or None if it is not one of ours."""
    m = _NAME_RE.fullmatch(name)
    return (m.group(1), int(m.group(2)), int(m.group(3))) if m else None


def available() -> bool:
    """Whether this host offers a writable /dev/shm."""
    return SHM_DIR.is_dir() and os.access(SHM_DIR, os.W_OK | os.X_OK)


def remove_segments(run_id: str, pid: int | None = None) -> list[str]:
    """Remove the run's segments (or those of one process) from /dev/shm; return their names.

    The supervisor calls this after reaping a crashed node; readers that still map a removed
    segment keep valid memory until they unmap it. Files of other users are left alone.
    """
    if not RUN_ID_RE.match(run_id):
        return []
    removed = []
    for path in SHM_DIR.glob(f"{PREFIX}{run_id}.*"):
        parsed = parse_name(path.name)
        if parsed is None or parsed[0] != run_id or (pid is not None and parsed[1] != pid):
            continue
        try:
            if path.lstat().st_uid != os.geteuid():
                continue
            path.unlink()
        except (FileNotFoundError, PermissionError):
            continue
        _created.discard(path)
        removed.append(path.name)
    return sorted(removed)


@atexit.register
def _remove_created() -> None:
    for path in list(_created):
        path.unlink(missing_ok=True)
    _created.clear()


def _flock(kind: int, start: int, length: int) -> bytes:
    return struct.pack(_FLOCK, kind, os.SEEK_SET, start, length, 0)


def _lock(fd: int, flock: bytes) -> bool:
    """Apply a non-blocking OFD lock request (from _flock); False if it conflicts."""
    try:
        fcntl.fcntl(fd, fcntl.F_OFD_SETLK, flock)
    except (BlockingIOError, PermissionError):
        return False
    return True


def _stride(size: int) -> int:
    return _SLOT_HEAD + (size + 63) // 64 * 64


class SegmentError(OSError):
    """A file whose header is not that of an inhand segment (or claims more than the file)."""


def _check_header(name: str, head: bytes, file_size: int) -> tuple[int, int, int]:
    """(slots, stride, record size) of a segment header, checked against the file's size;
    SegmentError if it is not a valid header."""
    if len(head) < _HEADER.size:
        raise SegmentError(f"{name}: shorter than a segment header")
    magic, version, slots, stride, size, _, _ = _HEADER.unpack_from(head)
    if magic != _MAGIC or version != _VERSION:
        raise SegmentError(f"{name}: not an inhand segment")
    if not 1 <= slots <= MAX_SLOTS or size < _RECORD_MIN or stride != _stride(size):
        raise SegmentError(f"{name}: bad header ({slots} slots, stride {stride}, "
                           f"records of {size} B)")
    if HEADER_BYTES + slots * stride > file_size:
        raise SegmentError(f"{name}: header claims {HEADER_BYTES + slots * stride} B, the file "
                           f"has {file_size}")
    return slots, stride, size


class _Segment:
    """What both sides know of a segment: slot offsets, lock requests, cached record views."""

    fd: int
    mm: mmap.mmap

    def _layout(self, slots: int, stride: int, lock: int) -> None:
        self.slots, self.stride = slots, stride
        self.offsets = [HEADER_BYTES + s * stride for s in range(slots)]
        self._locks = [_flock(lock, off, stride) for off in self.offsets]
        self._unlocks = [_flock(fcntl.F_UNLCK, off, stride) for off in self.offsets]
        self._views: dict[np.dtype, list[np.ndarray]] = {}

    def view(self, slot: int, dtype: np.dtype) -> np.ndarray:
        """0-d record view of a slot (writable for the writer, read-only for readers); valid
        while the slot is acquired (writer) or pinned (reader)."""
        views = self._views.get(dtype)
        if views is None:
            views = self._views[dtype] = [
                np.frombuffer(self.mm, dtype=dtype, count=1, offset=off + _SLOT_HEAD).reshape(())
                for off in self.offsets]
        return views[slot]

    def _close(self) -> None:
        self._views.clear()
        mm = getattr(self, "mm", None)
        if mm is not None:
            try:
                mm.close()
            except BufferError:
                pass  # a view is still alive: the mapping lives on until it is collected
        if self.fd >= 0:
            os.close(self.fd)
            self.fd = -1


class WriterSegment(_Segment):
    """The publisher's side: creates the segment, hands out free slots, commits them."""

    def __init__(self, name: str, size: int, slots: int) -> None:
        self.name, self.size = name, size
        self._layout(slots, _stride(size), fcntl.F_WRLCK)
        self.path = SHM_DIR / name
        total = HEADER_BYTES + slots * self.stride
        try:
            self.fd = os.open(self.path, os.O_RDWR | os.O_CREAT | os.O_EXCL, _MODE)
        except FileExistsError:    # left by a dead process whose pid we now have
            if os.lstat(self.path).st_uid != os.geteuid():
                raise              # another user's (even root leaves it): the network path
            self.path.unlink()
            self.fd = os.open(self.path, os.O_RDWR | os.O_CREAT | os.O_EXCL, _MODE)
        _created.add(self.path)
        try:
            os.fchmod(self.fd, _MODE)          # whatever the umask: readers insist on 0600
            os.ftruncate(self.fd, total)
            self.mm = mmap.mmap(self.fd, total, mmap.MAP_SHARED, mmap.PROT_READ | mmap.PROT_WRITE)
        except OSError:
            self.close()
            raise
        _HEADER.pack_into(self.mm, 0, _MAGIC, _VERSION, slots, self.stride, size, 0, 0)
        self._next = 0

    def acquire(self) -> int | None:
        """Take the next slot no reader pins (round robin) and mark it empty (gen 0, under a
        write lock); None if all slots are pinned."""
        for k in range(self.slots):
            slot = (self._next + k) % self.slots
            if _lock(self.fd, self._locks[slot]):
                _GEN.pack_into(self.mm, self.offsets[slot], 0)
                if ORDERED_STORES:        # gen 0 is visible: no reader accepts it from now on
                    _lock(self.fd, self._unlocks[slot])
                self._next = (slot + 1) % self.slots
                return slot
        return None

    def commit(self, slot: int, seq: int, stamp: int) -> None:
        """Write the record header (stamp, seq), stamp the slot's generation with seq, make it
        the latest and release it to readers."""
        off = self.offsets[slot]
        RECORD_HEAD.pack_into(self.mm, off + _SLOT_HEAD, stamp, seq)
        _GEN.pack_into(self.mm, off, seq)
        _LAST.pack_into(self.mm, _LAST_OFFSET, slot, seq)
        if not ORDERED_STORES:
            _lock(self.fd, self._unlocks[slot])

    def close(self) -> None:
        """Unmap (if no view is alive), close and remove the segment."""
        self._close()
        self.path.unlink(missing_ok=True)
        _created.discard(self.path)


def _check_owner(fd: int, name: str) -> None:
    """ForeignSegmentError unless ``fd`` is a regular file of this user with mode 0600."""
    st = os.fstat(fd)
    mode, regular = stat.S_IMODE(st.st_mode), stat.S_ISREG(st.st_mode)
    if not regular or st.st_uid != os.geteuid() or mode != _MODE:
        raise ForeignSegmentError(f"{name}: owner uid {st.st_uid}, mode {mode:o}"
                                  f"{'' if regular else ', not a file'}")


class ReaderSegment(_Segment):
    """A subscriber's read-only mapping of a publisher's segment, with its own lock description
    (OFD locks of one description merge, so every subscriber opens the file itself)."""

    def __init__(self, name: str) -> None:
        self.name = name
        try:        # no symlink followed, no FIFO waited on
            self.fd = os.open(SHM_DIR / name, os.O_RDONLY | os.O_NOFOLLOW | os.O_NONBLOCK)
        except OSError as exc:
            if exc.errno == errno.ELOOP:
                raise ForeignSegmentError(f"{name}: a symlink") from None
            if exc.errno in (errno.EACCES, errno.EPERM):   # our own 0600 file always opens
                raise ForeignSegmentError(f"{name}: not readable by this user") from None
            raise
        try:
            _check_owner(self.fd, name)
            slots, stride, self.size = _check_header(name, os.pread(self.fd, _HEADER.size, 0),
                                                    os.fstat(self.fd).st_size)
            self.mm = mmap.mmap(self.fd, HEADER_BYTES + slots * stride, mmap.MAP_SHARED,
                                mmap.PROT_READ)
        except BaseException:
            os.close(self.fd)
            raise
        self._layout(slots, stride, fcntl.F_RDLCK)
        self.pinned: set[int] = set()

    def last(self) -> tuple[int, int]:
        """(slot, seq) of the newest committed record (seq 0: none yet)."""
        return _LAST.unpack_from(self.mm, _LAST_OFFSET)

    def fresh(self, after: int) -> list[tuple[int, int]]:
        """(seq, slot) of the committed records newer than ``after``, oldest first."""
        gens = ((_GEN.unpack_from(self.mm, off)[0], s) for s, off in enumerate(self.offsets))
        return sorted(g for g in gens if g[0] > after)

    def pin(self, slot: int, seq: int | None = None) -> int:
        """Read-lock a slot; return the seq of the record it holds, or 0 (and no pin) if the slot
        is being written, empty, or (with ``seq``) no longer holds that record."""
        if not 0 <= slot < self.slots or slot in self.pinned:
            return 0
        if not _lock(self.fd, self._locks[slot]):
            return 0
        (gen,) = _GEN.unpack_from(self.mm, self.offsets[slot])
        if gen == 0 or (seq is not None and gen != seq):
            _lock(self.fd, self._unlocks[slot])
            return 0
        self.pinned.add(slot)
        return gen

    def unpin(self, slot: int) -> None:
        if slot in self.pinned:
            self.pinned.discard(slot)
            _lock(self.fd, self._unlocks[slot])

    def close(self) -> None:
        """Drop every pin and unmap (the memory of views still alive stays mapped)."""
        for slot in list(self.pinned):
            self.unpin(slot)
        self.pinned.clear()
        self._close()
