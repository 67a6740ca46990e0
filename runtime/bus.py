"""The bus: typed publish/subscribe over zenoh, zero-copy through shared memory on one host.

Design
------
*Transport and discovery.* Every process opens one zenoh session (scouting off, zenoh's own
SHM off). A Bus with ``listen=`` runs as a zenoh router (the supervisor's hub, on a unix socket
in the run's private directory); a Bus with ``connect=`` is a client of it (every node), so all
nodes reach each other through one hub without multicast or gossip. Who may join is the
Bus's :class:`inhand.runtime.access.BusAccess` (the run directory, the secret every session
presents, TLS; docs/security.md). Keys:
``inhand/<run_id>/<topic>`` carries whole records (the network path);
``inhand/<run_id>/@pub/<host>/<segment>/<fingerprint>/<topic>`` and
``inhand/<run_id>/@sub/<host>/<doorbell>/<topic>`` are liveliness tokens announcing publishers
and subscribers; the queryable ``inhand/<run_id>/@type/<topic>`` answers with the publisher's
``MessageType.describe()``. Different run ids share no key (and no segment name, no doorbell name),
so two runs on one host never see each other.

*Data plane (same host).* Each publisher owns a segment ``/dev/shm/inhand.<run>.<pid>.<n>``: a
ring of slots, each with a generation word (:mod:`inhand.runtime.shm`). ``loan()`` write-locks a
free slot (an OFD byte-range lock) and returns a writable numpy view of it; ``publish()`` writes
the header, sets the slot's generation to seq, records it as the segment's latest (slot and
seq: the record's descriptor, beside the data), unlocks, and rings the doorbell of every
same-host subscriber that waits (:mod:`inhand.runtime.doorbell`: a futex word in a 0600 file in
the run's private directory, which the publisher mapped when the subscriber was announced; one
system call, none for a subscriber that is not waiting). zenoh carries no part of a same-host
hop: it only announces publishers and subscribers (and carries the records of the network
path), so a subscriber blocked in ``wait()`` wakes in its own thread. A ring only says "look":
the subscriber reads its segments' latest slot (latest-value mode) or every slot newer than
what it delivered (queued mode, ``subscribe_all``), so a lost wake-up loses nothing that is
still in the ring and a late joiner gets the last value; without a ring a waiting subscriber
looks every POLL s anyway. ``Bus(spin=True)`` (``realtime: spin`` in a launch file): a
latest-value subscriber's ``wait()``/``wait_for_seq()`` busy-polls its doorbell instead of
sleeping, while all its publishers are on this host (a spinning thread holds the interpreter:
a queued subscriber's worker thread, or a record of the network path, which a zenoh callback
receives, would wait for it).

*Validity rule of a view.* A subscriber pins a slot with an OFD read lock before it hands out
a read-only numpy view of it, and the writer never acquires a pinned slot (it skips to the next
free one; a reader whose pin fails, or finds another generation, treats the slot as gone). So:
a record returned by ``Subscriber.latest()`` (or ``take()`` in latest-value mode) is a view of
shared memory that is never modified until that subscriber's next ``latest()``/``take()`` call
or its ``close()``; copy it (``rec.copy()``) to keep it longer. ``wait()`` and
``wait_for_seq()`` never invalidate it. (The slot of a view that ``latest()`` replaced is
unpinned when the subscriber next sleeps, off the path to the new view: a subscriber pins two
slots at most.) Records handed to a ``subscribe_all`` callback are valid
during the call. Queued mode copies each record once on arrival (a consumer that needs every
sample must not hold the writer's slots). Locks die with their process: a crashed reader never
blocks a writer, and a writer that dies mid-write leaves generation 0, which no reader accepts.

*Whose segment.* A subscriber maps a segment only when it is a regular file of its own user
with mode 0600 (the writer creates it so); any other is a forgery: never mapped, counted in
``forged`` (of the endpoint, and once per process of the Bus, whose ``rejected`` includes it:
the heartbeat's ``bus_rejected``); the publisher's records are then taken over the
(authenticated) network path instead. Only an announcement on zenoh names a segment.

*Fallback.* A publisher with ``shm=False`` (or no /dev/shm), a publisher on another host, or a
segment the subscriber cannot open: the subscriber subscribes to the record key; the publisher,
seeing a matching zenoh subscriber, also puts the whole record there, and the subscriber hands
out a read-only view of the received bytes. The API is the same on both paths.

*Type check.* The publisher's token and every network record carry the type's fingerprint
(and a segment's header its record size, checked against the type's). A subscriber of another
type gets :class:`TypeMismatch` from ``subscriber()`` when the publisher already runs, else
from its next ``latest()``/``take()``/``wait()``. Only a publisher announced on zenoh counts,
and only when its type query confirms the announced fingerprint: a record of another type is
dropped and counted, never an error.

*Hostile input.* Anything a subscriber receives is checked before use and, if bad, dropped
and counted in ``rejected`` (:attr:`Bus.rejected` sums them for the node heartbeat's
``bus_rejected``), with a warning at most every 5 s: a segment header that is not valid
(:class:`inhand.runtime.shm.SegmentError`); a network record
of another length than its type, or on another topic than its key; a malformed announcement.
A doorbell's value is never trusted (any value only makes its owner look at its segments); a
publisher maps a subscriber's doorbell only when it is a 0600 file of its own user of the
doorbell's size, else it counts it in ``rejected`` (that subscriber then finds the records
when it next looks).
What an endpoint keeps per publisher is bounded (``MAX_PUBLISHERS`` publishers, of which
``MAX_EARLY`` heard before their announcement, ``MAX_TOPICS`` topics for ``subscribe_all``,
``MAX_SUBSCRIBERS`` per publisher); what is beyond a cap is dropped and counted too.

*Discovery takes a moment.* Records published before a subscriber is known to the publisher
reach it only through the ring (its newest few slots); ``Publisher.wait_for_subscribers()``
waits until they are known.
"""

from __future__ import annotations

import collections
import contextlib
import json
import logging
import os
import re
import socket
import struct
import threading
import time
import weakref
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import zenoh

from inhand.core.errors import UserError
from inhand.core.messages import MessageType
from inhand.runtime import doorbell as _bell
from inhand.runtime import shm as _shm
from inhand.runtime.access import BELL_NAME_RE, BusAccess

log = logging.getLogger("inhand.bus")

TOPIC_CHUNK = r"[A-Za-z0-9_-]+"
_TOPIC_RE = re.compile(rf"{TOPIC_CHUNK}(/{TOPIC_CHUNK})*")
# magic, kind, pad, names length, fingerprint, seq, stamp, slot
_ENV = struct.Struct("<4sBBH8sQqI")
_MAGIC = b"INH1"
_INLINE = 2                             # a full record follows (1 was a same-host descriptor)
_TYPE_QUERY_TIMEOUT = 2.0               # s
_FP_RE = re.compile(r"[0-9a-f]{16}")    # a fingerprint in a key
_WHERE_RE = re.compile(r"[A-Za-z0-9]{1,32}")              # a host id or "net" in a key
# bounds of what bus input can make an endpoint keep (beyond them: dropped and counted)
MAX_PUBLISHERS = 256        # publishers one subscriber follows
MAX_EARLY = 16              # of them heard over the network before their announcement
MAX_TOPICS = 1024           # topics one subscribe_all endpoint follows
MAX_SUBSCRIBERS = 1024      # subscribers one publisher sends to
REJECT_LOG_EVERY = 5.0      # s between two warnings about dropped input of one endpoint


class TypeMismatch(UserError):  # noqa: N818 (name fixed by the interface contract)
    """A subscriber's declared type differs from the publisher's."""


def _host_id() -> str:
    """This host's id in keys: ``INHAND_HOST_ID`` when an agent set it for its processes
    (:mod:`inhand.runtime.agent`: hosts that share a kernel, e.g. network namespaces), else the
    boot id."""
    given = os.environ.get("INHAND_HOST_ID", "")
    if _WHERE_RE.fullmatch(given):
        return given
    try:
        return Path("/proc/sys/kernel/random/boot_id").read_text().strip().replace("-", "")[:16]
    except OSError:
        return f"h{os.getpid()}"


_HOST = _host_id()
_counter = iter(range(1, 1 << 62))      # unique publisher / subscriber numbers in this process


def _check_topic(topic: str) -> str:
    if not isinstance(topic, str) or not _TOPIC_RE.fullmatch(topic):
        raise UserError(f"bad topic {topic!r}: use snake_case words separated by '/'")
    return topic


def _check_queue(queue: Any) -> int:
    if isinstance(queue, bool) or not isinstance(queue, int) or queue < 0:
        raise UserError(f"queue must be an integer >= 0, got {queue!r}")
    return queue


def _pack(kind: int, fp: bytes, seq: int, stamp: int, slot: int, seg: str, topic: str) -> bytes:
    names = f"{seg}\0{topic}".encode()
    return _ENV.pack(_MAGIC, kind, 0, len(names), fp, seq, stamp, slot) + names


def _unpack(data: bytes, run_id: str) -> tuple[int, bytes, int, int, int, str, str, int]:
    """(kind, fingerprint, seq, stamp, slot, segment, topic, payload offset) of an envelope;
    ValueError unless it is one, naming a segment of run ``run_id`` and a valid topic."""
    if len(data) < _ENV.size:
        raise ValueError("shorter than an envelope")
    magic, kind, pad, n, fp, seq, stamp, slot = _ENV.unpack_from(data, 0)
    end = _ENV.size + n
    if magic != _MAGIC or kind != _INLINE or pad or end > len(data):
        raise ValueError("not an inhand envelope")
    seg, sep, topic = data[_ENV.size:end].decode("ascii").partition("\0")   # or ValueError
    parsed = _shm.parse_name(seg)
    if not sep or parsed is None or parsed[0] != run_id or not _TOPIC_RE.fullmatch(topic):
        raise ValueError("bad names in an envelope")
    return kind, fp, seq, stamp, slot, seg, topic, end


def _first_time(seen: dict[str, None], key: str) -> bool:
    """Whether ``key`` is new to ``seen`` (then added; the oldest of more than MAX_PUBLISHERS
    forgotten)."""
    if key in seen:
        return False
    seen[key] = None
    if len(seen) > MAX_PUBLISHERS:
        del seen[next(iter(seen))]
    return True


class _Rejects:
    """A count of dropped bus input, with a warning at most every REJECT_LOG_EVERY s."""

    def __init__(self, label: str) -> None:
        self.label = label
        self.count = 0
        self._next_warning = 0.0

    def __call__(self, what: str) -> None:
        self.count += 1
        now = time.monotonic()
        if now >= self._next_warning:
            self._next_warning = now + REJECT_LOG_EVERY
            log.warning("%s: dropped %s (%d bad bus items so far)", self.label, what, self.count)


def _direct(fn: Callable[[Any], None]) -> zenoh.handlers.Callback:
    """A zenoh callback run in zenoh's own thread: our callbacks only queue and nudge, and
    zenoh's default (one Python thread per callback, not a daemon) would block interpreter exit
    before atexit can close the session."""
    return zenoh.handlers.Callback(fn, indirect=False)


def _raw(rec: np.ndarray) -> np.ndarray:
    """The bytes of a contiguous 0-d record as a uint8 view (a plain memcpy to assign)."""
    return rec.reshape(1).view(np.uint8)


def _float_fields(dtype: np.dtype) -> list[str]:
    return [n for n in dtype.names if (dtype[n].base if dtype[n].shape else dtype[n]).kind == "f"]


def _all_finite(rec: np.ndarray, fields: list[str]) -> bool:
    for name in fields:
        if not np.isfinite(rec[name].sum()) and not np.isfinite(rec[name]).all():
            return False
    return True


class Bus:
    """One per process: a zenoh session plus this process's publishers and subscribers.

    ``listen=`` (an endpoint or a list) makes this bus the run's hub (zenoh router),
    ``connect=`` a client of that hub; with neither the bus only reaches buses of the same
    process. ``shm=False`` sends and receives every record over zenoh's network transport.
    ``access``: the run's (its directory, secret and TLS settings); default
    ``BusAccess.user(run_id)``: no authentication, doorbells in the user's private
    directory. ``spin``: its latest-value subscribers' waits busy-poll for news instead of
    sleeping (a process that owns a core; see the module docstring). ``forged``: segments
    its subscribers refused (another owner or mode).
    """

    def __init__(self, run_id: str, connect: str | list[str] | None = None,
                 listen: str | list[str] | None = None, shm: bool = True,
                 access: BusAccess | None = None, spin: bool = False) -> None:
        if not isinstance(run_id, str) or not _shm.RUN_ID_RE.match(run_id):
            raise UserError(f"bad run id {run_id!r}: 1-64 of A-Z a-z 0-9 _ -")
        self.run_id = run_id
        self.listen, self.connect = listen, connect
        self.shm = bool(shm) and _shm.available()
        self.spin = bool(spin)
        self.host = _HOST
        self.access = access if access is not None else BusAccess.user(run_id)
        self.forged = 0
        self._forgeries: dict[str, None] = {}   # the forged segments counted (newest, bounded)
        self._forgeries_lock = threading.Lock()
        mode = "router" if listen else "client" if connect else "peer"
        try:
            conf = zenoh.Config()
            conf.insert_json5("scouting/multicast/enabled", "false")
            conf.insert_json5("scouting/gossip/enabled", "false")
            conf.insert_json5("transport/shared_memory/enabled", "false")   # our own data plane
            conf.insert_json5("mode", json.dumps(mode))
            conf.insert_json5("listen/endpoints", json.dumps(_endpoints(listen)))
            conf.insert_json5("connect/endpoints", json.dumps(_endpoints(connect)))
            self.access.configure(conf, router=bool(listen))
            self.session = zenoh.open(conf)
            if listen:
                self.access.dictionary_read()     # zenoh holds it in memory now
        except zenoh.ZError as exc:
            text = str(exc).splitlines()[0] if str(exc) else repr(exc)
            quoted = re.search(r'msg: "([^"]*)"', text)
            reason = re.sub(r"\s*at /\S+", "", quoted.group(1) if quoted else text)   # no paths
            raise UserError(f"cannot open the bus (listen={listen!r}, connect={connect!r}): "
                            f"{reason}") from None
        self._endpoints: list[Any] = []
        self._topics: set[str] = set()
        self._rejected_closed = 0          # ``rejected`` of the endpoints closed so far
        self._closed = False
        # runs on close() or at interpreter exit, whichever comes first
        self._finalizer = weakref.finalize(self, Bus._shutdown, self._endpoints, self.session)

    def key(self, topic: str) -> str:
        """The zenoh key of a topic's records."""
        return f"inhand/{self.run_id}/{topic}"

    def publisher(self, topic: str, mtype: MessageType) -> Publisher:
        """The (one) publisher of ``topic`` in this process."""
        self._check_open()
        if _check_topic(topic) in self._topics:
            raise UserError(f"topic {topic!r} already has a publisher in this process")
        pub = Publisher(self, topic, mtype)
        self._topics.add(topic)
        self._endpoints.append(pub)
        return pub

    def subscriber(self, topic: str, mtype: MessageType, queue: int = 0) -> Subscriber:
        """A subscriber of ``topic``; ``queue`` 0 keeps the latest value only, N > 0 keeps up to
        N records for :meth:`Subscriber.take`."""
        self._check_open()
        sub = Subscriber(self, _check_topic(topic), mtype, _check_queue(queue))
        self._endpoints.append(sub)
        return sub

    def subscribe_all(self, callback: Callable[[str, MessageType, np.ndarray], None]) -> AllTopics:
        """Call ``callback(topic, mtype, record)`` for every record of every topic of the run,
        from one background thread (``record`` is valid during the call). For the recorder."""
        self._check_open()
        sub = AllTopics(self, callback)
        self._endpoints.append(sub)
        return sub

    @property
    def rejected(self) -> int:
        """Bus input this process dropped as malformed, foreign or beyond a table's bound
        (segment headers, network records, announcements, doorbells; see the module
        docstring), over its publishers and subscribers, closed ones included."""
        return self._rejected_closed + self.forged + \
            sum(ep.rejected for ep in list(self._endpoints))

    def _forged(self, seg: str) -> bool:
        """Count a forged segment once per process; whether it was new here."""
        with self._forgeries_lock:
            new = _first_time(self._forgeries, seg)
            self.forged += new
            return new

    def close(self) -> None:
        """Close every publisher and subscriber (removing this process's segments), then zenoh."""
        if not self._closed:
            self._closed = True
            self._finalizer()

    def __enter__(self) -> Bus:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def _check_open(self) -> None:
        if self._closed:
            raise UserError("the bus is closed")

    def _forget(self, endpoint: Any) -> None:
        with contextlib.suppress(ValueError):
            self._endpoints.remove(endpoint)
            self._rejected_closed += endpoint.rejected
        if isinstance(endpoint, Publisher):
            self._topics.discard(endpoint.topic)

    def _fetch_type(self, topic: str, fingerprint: bytes | None = None) -> MessageType | None:
        """The type a publisher of ``topic`` announces (with ``fingerprint``: the one of that
        fingerprint), or None if none answers (with a valid description)."""
        key = f"inhand/{self.run_id}/@type/{topic}"
        for reply in self.session.get(key, timeout=_TYPE_QUERY_TIMEOUT):
            if reply.ok is not None:
                with contextlib.suppress(ValueError, UserError, RecursionError):
                    found = MessageType.from_description(json.loads(reply.ok.payload.to_bytes()))
                    if fingerprint is None or found.fingerprint() == fingerprint.hex():
                        return found
        return None

    @staticmethod
    def _shutdown(endpoints: list, session: zenoh.Session) -> None:
        for ep in list(endpoints):
            with contextlib.suppress(Exception):
                ep.close()
        endpoints.clear()
        with contextlib.suppress(Exception):
            session.close()


def free_endpoint(host: str = "127.0.0.1") -> str:
    """A zenoh TCP endpoint on a free port of ``host`` (for the hub's ``listen=``)."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as probe:
        probe.bind((host, 0))
        return f"tcp/{host}:{probe.getsockname()[1]}"


def _endpoints(value: str | list[str] | None) -> list[str]:
    if value is None:
        return []
    return [value] if isinstance(value, str) else list(value)


def _mismatch(topic: str, mine: MessageType, theirs: MessageType | None, fp: str) -> TypeMismatch:
    if theirs is None:
        return TypeMismatch(f"topic {topic!r}: subscriber expects {mine.name} "
                            f"(fingerprint {mine.fingerprint()}) but the publisher sends "
                            f"fingerprint {fp}")
    ours = {f["name"]: f for f in mine.describe()["fields"]}
    other = {f["name"]: f for f in theirs.describe()["fields"]}
    diff = [n for n in {**ours, **other} if ours.get(n) != other.get(n)]
    return TypeMismatch(f"topic {topic!r}: subscriber expects {mine.name} ({mine.itemsize} B) but "
                        f"the publisher sends {theirs.name} ({theirs.itemsize} B); fields that "
                        f"differ: {', '.join(diff) or '(names)'}")


class Publisher:
    """Publishes records of one type on one topic. ``seq``: last published sequence number
    (0 = none yet); ``nonfinite``: records published with NaN/Inf; ``dropped``: records the
    same-host subscribers could not get because every slot was pinned; ``rejected``: malformed
    subscriber announcements, those beyond MAX_SUBSCRIBERS, and same-host subscribers'
    doorbells that are not 0600 files of this user of a doorbell's size."""

    # ring sizes by record size: room for queued readers to catch up after a burst, and for
    # up to (slots - 1) / 2 same-host latest-value readers, each pinning two slots at most (the
    # view it holds, and the one it replaced until it next sleeps), more in a steady loop
    SLOTS = ((64 << 10, 64), (1 << 20, 16), (None, 8))

    def __init__(self, bus: Bus, topic: str, mtype: MessageType) -> None:
        if not isinstance(mtype, MessageType):
            raise UserError(f"topic {topic!r}: the type must be a MessageType, got {mtype!r}")
        self.bus, self.topic, self.mtype = bus, topic, mtype
        self.seq = 0
        self.nonfinite = 0
        self.dropped = 0
        self._reject = _Rejects(f"publisher of {topic}")
        self._fp = bytes.fromhex(mtype.fingerprint())
        self._floats = _float_fields(mtype.dtype)
        index = next(_counter)
        name = _shm.segment_name(bus.run_id, os.getpid(), index)
        self._seg: _shm.WriterSegment | None = None
        if bus.shm:
            slots = next(n for size, n in self.SLOTS if size is None or mtype.itemsize <= size)
            try:
                self._seg = _shm.WriterSegment(name, mtype.itemsize, slots)
            except OSError as exc:
                log.warning("topic %s: no shared memory (%s); records go over zenoh", topic, exc)
        self._seg_name = name
        head = _pack(_INLINE, self._fp, 0, 0, 0, name, topic)
        self._head = len(head)                          # record offset in an envelope
        self._names = self._head - _ENV.size
        self._net = bytearray(self._head + mtype.itemsize)
        self._net[:self._head] = head
        self._net_view = np.frombuffer(self._net, dtype=mtype.dtype, count=1,
                                       offset=self._head).reshape(())
        self._slot: int | None = None        # acquired slot (loaned or being published)
        self._loaned: np.ndarray | None = None
        self._bells: dict[tuple[str, str], _bell.Doorbell] = {}   # same-host subscriber's
        self._peers: tuple[_bell.Doorbell, ...] = ()    # their doorbells (replaced, not changed)
        self._subs: dict[tuple[str, str], None] = {}   # every subscriber: (host | "net", name)
        self._subs_changed = threading.Condition()
        where = bus.host if self._seg is not None else "net"
        s = bus.session
        self._zpub = s.declare_publisher(bus.key(topic), express=True)
        desc = json.dumps(mtype.describe())
        self._queryable = s.declare_queryable(
            f"inhand/{bus.run_id}/@type/{topic}", _direct(lambda q: q.reply(q.key_expr, desc)))
        self._token = s.liveliness().declare_token(   # after the queryable: types resolve
            f"inhand/{bus.run_id}/@pub/{where}/{name}/{mtype.fingerprint()}/{topic}")
        self._watch = s.liveliness().declare_subscriber(
            f"inhand/{bus.run_id}/@sub/*/*/{topic}", _direct(self._on_peer), history=True)

    def _on_peer(self, sample: zenoh.Sample) -> None:
        parts = str(sample.key_expr).split("/")
        where, name = parts[3], parts[4]
        with self._subs_changed:
            if sample.kind == zenoh.SampleKind.PUT:   # a name is never a path: a doorbell's only
                if not _WHERE_RE.fullmatch(where) or not BELL_NAME_RE.fullmatch(name):
                    self._reject(f"a malformed subscriber announcement {str(sample.key_expr)!r}")
                    return
                if (where, name) not in self._subs and len(self._subs) >= MAX_SUBSCRIBERS:
                    self._reject(f"subscriber {name} (it has {MAX_SUBSCRIBERS} already)")
                    return
                self._subs[where, name] = None
                if where == self.bus.host and self._seg is not None and \
                        (where, name) not in self._bells:
                    self._open_bell(where, name)
            else:
                self._subs.pop((where, name), None)
                self._bells.pop((where, name), None)
            # a new tuple: publish() may be ringing the old one (a doorbell dropped from it is
            # unmapped once nothing refers to it, never under a ring)
            self._peers = tuple(self._bells.values())
            self._subs_changed.notify_all()

    def _open_bell(self, where: str, name: str) -> None:
        """Map a same-host subscriber's doorbell (a bad one is counted and never rung)."""
        try:
            self._bells[where, name] = _bell.Doorbell.open(self.bus.access.bell_path(name))
        except FileNotFoundError:
            pass                    # that subscriber has closed already
        except OSError as exc:      # ForeignSegmentError, SegmentError, another error
            self._reject(f"the doorbell of subscriber {name} ({exc})")

    @property
    def subscribers(self) -> int:
        """How many subscribers (of any process) this publisher knows of."""
        return len(self._subs)

    @property
    def rejected(self) -> int:
        return self._reject.count

    def wait_for_subscribers(self, n: int = 1, timeout: float = 5.0) -> bool:
        """Block up to ``timeout`` s until at least ``n`` subscribers are known (records
        published before a subscriber is known may not reach it, except the ring's last few)."""
        with self._subs_changed:
            return self._subs_changed.wait_for(lambda: len(self._subs) >= n, timeout)

    def loan(self) -> np.ndarray:
        """A writable 0-d record (in shared memory when available) to fill, then publish().
        Its header is set by publish(); other fields keep whatever the slot held before."""
        if self._loaned is None:
            self._check_open()
            self._slot = self._seg.acquire() if self._seg is not None else None
            if self._slot is not None:
                self._loaned = self._seg.view(self._slot, self.mtype.dtype)
            else:
                if self._seg is not None and self._peers:
                    self.dropped += 1
                self._loaned = self._net_view
        return self._loaned

    def publish(self, record: np.ndarray | None = None, stamp: int | None = None) -> int:
        """Publish ``record`` (one copy into the loaned slot) or, with None, the loaned record.
        ``stamp``: ns of the run clock (default: time.monotonic_ns()). Returns the new seq."""
        t = time.monotonic_ns() if stamp is None else int(stamp)
        if record is None:
            if self._loaned is None:
                self._check_open()
                raise UserError(f"topic {self.topic!r}: publish() without a record needs loan()")
            buf = self._loaned
        else:
            record = np.asarray(record)
            if record.dtype != self.mtype.dtype:
                raise UserError(f"topic {self.topic!r}: record dtype does not match "
                                f"{self.mtype.name}")
            buf = self.loan()
            _raw(buf)[:] = _raw(np.ascontiguousarray(record))
        self.seq = seq = self.seq + 1
        slot, self._slot, self._loaned = self._slot, None, None
        if slot is not None:
            self._seg.commit(slot, seq, t)
            for bell in self._peers:
                bell.ring()
        else:
            _shm.RECORD_HEAD.pack_into(self._net, self._head, t, seq)
        if self._zpub.matching_status.matching:      # a zenoh subscriber wants the bytes
            self._zpub.put(self._full(buf, t))
        if self._floats and not _all_finite(buf, self._floats):
            self.nonfinite += 1
        return self.seq

    def _check_open(self) -> None:
        if self._net_view is None:
            raise UserError(f"the publisher of {self.topic!r} is closed")

    def _full(self, buf: np.ndarray, stamp: int) -> bytes:
        """The envelope with the whole record, for the network path (one copy of the record)."""
        _ENV.pack_into(self._net, 0, _MAGIC, _INLINE, 0, self._names, self._fp, self.seq, stamp, 0)
        if buf is self._net_view:
            return bytes(self._net)
        return b"".join((memoryview(self._net)[:self._head], _raw(buf).data))

    def close(self) -> None:
        """Withdraw the publisher and remove its segment."""
        for entity in (self._watch, self._queryable, self._token, self._zpub):
            if entity is not None:
                with contextlib.suppress(Exception):
                    entity.undeclare()
        self._loaned = None
        self._net_view = None
        self._peers = ()
        self._bells.clear()
        if self._seg is not None:
            self._seg.close()
            self._seg = None
        self.bus._forget(self)


class _Endpoint:
    """What Subscriber and AllTopics share: a doorbell, announcements on zenoh, mapped
    segments, and record-key subscriptions for publishers that shared memory cannot serve.

    A ring (of a publisher after a commit, or of a zenoh callback of this process that queued
    an event or a network record) only says "look": the reader then looks at its segments
    (slot generations, the latest slot), so a lost or late wake-up loses nothing that is still
    in the ring, and records published before discovery finished are recovered.
    Bad input is dropped and counted (``rejected``, see the module docstring).
    """

    POLL = 0.05          # s: longest sleep between looks at the mapped segments

    def __init__(self, bus: Bus, backlog: int, label: str) -> None:
        self.bus = bus
        self.name = f"{os.getpid()}x{next(_counter)}"
        self.bell = _bell.Doorbell.create(bus.access.bell_path(self.name))
        self.segments: dict[str, _shm.ReaderSegment] = {}
        self.seg_topic: dict[str, tuple[str, bytes]] = {}   # segment -> (topic, fingerprint)
        self.announced: dict[str, tuple[str, bytes]] = {}   # the same, announced on zenoh
        self.delivered: dict[str, int] = {}                  # segment -> newest seq handed on
        self.unservable: set[str] = set()          # segments we cannot map: use the network path
        self.retired: set[str] = set()             # segments whose publisher has gone
        self.control: collections.deque = collections.deque()   # events from zenoh threads
        # records received over zenoh, not handled yet (the oldest go first when it is full)
        self.inline: collections.deque = collections.deque(maxlen=backlog)
        self.lost = 0                    # records overwritten before this endpoint could read them
        self.forged = 0                  # segments refused: not of this user, or not mode 0600
        self.closed = False
        self._reject = _Rejects(label)
        self._tokens: dict[str, Any] = {}
        self._net_subs: dict[str, Any] = {}
        self._early: dict[str, None] = {}    # publishers heard over zenoh, not announced yet
        self._watch: Any = None
        self._thread: threading.Thread | None = None
        self._seen = 0                       # _newest() when the last look started

    @property
    def rejected(self) -> int:
        """Bad input dropped so far (see the module docstring)."""
        return self._reject.count

    # --- called from zenoh threads: only check, queue and ring ---
    def _on_record(self, sample: zenoh.Sample) -> None:
        data = sample.payload.to_bytes()
        try:
            _, fp, seq, _, _, seg, topic, off = _unpack(data, self.bus.run_id)   # kind: _INLINE
            if str(sample.key_expr) != self.bus.key(topic):
                raise ValueError("not a record of its key")
        except ValueError:
            self.inline.append(None)         # counted by _drain
        else:
            if seg in self.segments:
                return       # served through shared memory already
            self.inline.append((topic, fp, seq, data, off, seg))
        self.bell.ring()

    def _on_publisher(self, sample: zenoh.Sample) -> None:
        parts = str(sample.key_expr).split("/")
        event = None                         # a malformed announcement, counted by _drain
        if len(parts) >= 7:
            where, seg, fp, topic = parts[3], parts[4], parts[5], "/".join(parts[6:])
            parsed = _shm.parse_name(seg)
            if _WHERE_RE.fullmatch(where) and parsed is not None and \
                    parsed[0] == self.bus.run_id and _FP_RE.fullmatch(fp) and \
                    _TOPIC_RE.fullmatch(topic):
                event = (sample.kind == zenoh.SampleKind.PUT, where, seg, bytes.fromhex(fp),
                         topic)
        self.control.append(event)
        self.bell.ring()

    # --- caller / worker thread side ---
    def _announce(self, topic: str) -> None:
        """Tell publishers of ``topic`` about this endpoint (same host: where to send wake-ups)."""
        if topic not in self._tokens:
            where = self.bus.host if self.bus.shm else "net"
            self._tokens[topic] = self.bus.session.liveliness().declare_token(
                f"inhand/{self.bus.run_id}/@sub/{where}/{self.name}/{topic}")

    def _listen_net(self, topic: str) -> None:
        """Receive full records of ``topic`` over zenoh (publishers shm cannot serve)."""
        if topic not in self._net_subs:
            self._net_subs[topic] = self.bus.session.declare_subscriber(
                self.bus.key(topic), _direct(self._on_record))

    def _map(self, seg: str, topic: str, fp: bytes) -> None:
        """Map an announced same-host publisher's segment; one that cannot be mapped is served
        over the network instead (a forged one, or one with a bad header, is also counted)."""
        if seg in self.segments or seg in self.unservable:
            return
        if len(self.segments) >= MAX_PUBLISHERS:
            self._reject(f"segment {seg} ({MAX_PUBLISHERS} segments mapped already)")
            return
        try:
            mapped = _shm.ReaderSegment(seg)
            if mapped.size != self._itemsize(fp):
                mapped.close()
                raise _shm.SegmentError(f"segment {seg!r} holds records of another size")
        except OSError as exc:
            if isinstance(exc, _shm.ForeignSegmentError):    # never mapped, never trusted
                self.forged += 1                             # once per announcement
                if self.bus._forged(seg):                    # and once per process
                    log.warning("refused a forged segment (%s)", exc)
            elif isinstance(exc, _shm.SegmentError):
                self._reject(f"segment {seg} ({exc})")
            log.info("segment %s unavailable (%s): using the network path", seg, exc)
            self.unservable.add(seg)
            self._listen_net(topic)
            return
        self.segments[seg] = mapped
        self.seg_topic[seg] = (topic, fp)

    def _publisher_event(self, alive: bool, where: str, seg: str, fp: bytes, topic: str) -> None:
        if not alive:
            self.announced.pop(seg, None)
            self.unservable.discard(seg)
            self._early.pop(seg, None)
            if seg in self.segments:
                self.retired.add(seg)      # closed once what it still holds is delivered
            else:
                self.delivered.pop(seg, None)
                self._forget_publisher(seg)
            return
        if seg not in self.announced and len(self.announced) >= MAX_PUBLISHERS:
            self._reject(f"the announcement of {seg} ({MAX_PUBLISHERS} publishers followed "
                         "already)")
            return
        if not self._follows(topic, fp):
            return
        self.announced[seg] = (topic, fp)
        self._early.pop(seg, None)
        if where == self.bus.host and self.bus.shm and self._itemsize(fp) is not None:
            self._map(seg, topic, fp)
        else:
            self._listen_net(topic)
        self._announce(topic)

    def _record_ok(self, topic: str, fp: bytes, seg: str, size: int) -> bool:
        """Whether a record received over zenoh is one to deliver; if not, it is dropped and
        counted (or, of an announced publisher whose type is unknown, counted as lost)."""
        announced = self.announced.get(seg)
        if announced is not None and announced != (topic, fp):
            self._reject(f"a network record of {seg} that contradicts its announcement")
            return False
        if not self._expects(topic, fp) and announced is not None:
            self._resolve(topic, fp)
        if not self._expects(topic, fp):
            if announced is None:
                self._reject(f"a network record on {topic!r} with fingerprint {fp.hex()}, not "
                             "one this subscriber follows")
            else:
                self.lost += 1
            return False
        if size != self._itemsize(fp):
            self._reject(f"a network record of {size} B on {topic!r} (its type has "
                         f"{self._itemsize(fp)} B)")
            return False
        return True

    def _heard(self, seg: str) -> None:
        """A first record of ``seg`` over zenoh: one not announced yet (its announcement is on
        its way) takes one of MAX_EARLY places, the oldest is forgotten when they are full."""
        if seg in self.announced or seg in self.segments:
            return
        self._early[seg] = None
        if len(self._early) > MAX_EARLY:
            oldest = next(iter(self._early))
            del self._early[oldest]
            self.delivered.pop(oldest, None)
            self._forget_publisher(oldest)

    def _drain(self) -> list[tuple[str, bytes, int, bytes, int, str]]:
        """Handle zenoh events; return the records received over zenoh since the last call as
        (topic, fingerprint, seq, data, offset, publisher's segment name)."""
        while self.control:
            event = self.control.popleft()
            if event is None:
                self._reject("a malformed publisher announcement")
            else:
                self._publisher_event(*event)
        out = []
        while self.inline:
            item = self.inline.popleft()
            if item is None:
                self._reject("a malformed network record")
                continue
            topic, fp, seq, data, off, seg = item
            if not self._record_ok(topic, fp, seg, len(data) - off):
                continue
            done = self.delivered.get(seg)
            if done is None:
                self._heard(seg)
            elif seq <= done:
                continue
            elif seq > done + 1:
                self.lost += seq - done - 1
            self.delivered[seg] = seq
            out.append(item)
        self._looked()
        return out

    def _catch_up(self, deliver: Callable[[str, bytes, np.ndarray, int, str], None]) -> None:
        """Hand every record of the mapped segments not delivered yet, oldest first, to
        ``deliver(topic, fingerprint, pinned view, seq, segment)`` (the view is valid during the
        call)."""
        for name, seg in list(self.segments.items()):
            done = self.delivered.get(name)
            if done is not None and seg.last()[1] <= done:
                continue                # nothing new: no need to look at every slot
            topic, fp = self.seg_topic[name]
            for gen, slot in seg.fresh(done or 0):
                if not seg.pin(slot, gen):
                    continue            # overwritten meanwhile; counted as a gap below
                try:
                    if done is not None and gen > done + 1:
                        self.lost += gen - done - 1
                    deliver(topic, fp, seg.view(slot, self._dtype(topic, fp)), gen, name)
                finally:
                    seg.unpin(slot)
                done = self.delivered[name] = gen
        self._reap()

    def _reap(self) -> None:
        """Unmap the segments of gone publishers once their newest record was delivered."""
        if not self.retired:
            return
        for name in list(self.retired):
            seg = self.segments.get(name)
            if seg is None or self.delivered.get(name, 0) >= seg.last()[1]:
                self.retired.discard(name)
                self.segments.pop(name, None)
                self.seg_topic.pop(name, None)
                self.delivered.pop(name, None)
                self._seen = -1     # _newest() lost its seq: never equal to it by chance
                if seg is not None:
                    self._drop_segment(seg)

    def _follows(self, topic: str, fp: bytes) -> bool:
        """Whether to follow a publisher announced with this topic and type."""
        raise NotImplementedError

    def _expects(self, topic: str, fp: bytes) -> bool:
        """Whether records of this topic and type are for us (their type is known)."""
        raise NotImplementedError

    def _resolve(self, topic: str, fp: bytes) -> None:
        """Try again to learn an announced publisher's type; overridden."""

    def _itemsize(self, fp: bytes) -> int | None:
        """The record size of a type we know by its fingerprint, else None."""
        raise NotImplementedError

    def _dtype(self, topic: str, fp: bytes) -> np.dtype:
        raise NotImplementedError

    def _drop_segment(self, seg: _shm.ReaderSegment) -> None:
        seg.close()

    def _forget_publisher(self, seg: str) -> None:
        """A publisher that was not served through shared memory has gone; overridden."""

    def _start(self, target: Callable[[], None], name: str) -> None:
        self._thread = threading.Thread(target=target, name=name, daemon=True)
        self._thread.start()

    def _looked(self) -> None:
        """Note what a look at the segments starts from (the end of :meth:`_drain`)."""
        self._seen = self._newest()

    def _newest(self) -> int:
        """The sum of the mapped segments' newest seqs: it grows with every commit."""
        return sum(seg.last()[1] for seg in self.segments.values())

    def _sleep(self, seconds: float) -> None:
        """Sleep until a ring (news since the last look) or ``seconds`` have passed. A spinning
        wait holds the interpreter, so the bus's ``spin`` applies only to a wait in the
        caller's own thread (not a queued subscriber's worker, whose spin would keep the node's
        loop from running) and only while every publisher is served through shared memory
        (a record of the network path needs a zenoh callback, another thread of the process)."""
        bell = self.bell
        spin = self.bus.spin and self._thread is None and not self._net_subs
        seen = bell.value()
        bell.arm(spin)              # from here on, every commit and every zenoh event rings
        if self.control or self.inline or self.closed or self._newest() != self._seen:
            bell.disarm()           # news since the last look, or closed: look again now
        else:
            bell.wait(seen, seconds, spin)

    def _idle(self) -> bool:
        """Sleep until a wake-up or POLL s; False once closed."""
        self._sleep(self.POLL)
        return not self.closed

    def close(self) -> None:
        if self.closed:
            return
        self.closed = True
        thread = self._thread
        if thread is not None and thread is not threading.current_thread():
            self.bell.ring()
            thread.join(timeout=2.0)
        for entity in [*self._tokens.values(), *self._net_subs.values(), self._watch]:
            if entity is not None:
                with contextlib.suppress(Exception):
                    entity.undeclare()
        for seg in self.segments.values():
            seg.close()
        self.segments.clear()
        self.bell.close()
        self.bus._forget(self)


class Subscriber(_Endpoint):
    """Receives one topic. Latest-value mode (queue 0) hands out zero-copy views of the newest
    record; queued mode (queue N) keeps copies of up to the N newest records for take().
    ``lost``: records this subscriber never got because they were overwritten first."""

    def __init__(self, bus: Bus, topic: str, mtype: MessageType, queue: int) -> None:
        if not isinstance(mtype, MessageType):
            raise UserError(f"topic {topic!r}: the type must be a MessageType, got {mtype!r}")
        super().__init__(bus, max(queue, 1), f"subscriber of {topic}")
        self.topic, self.mtype, self.queue = topic, mtype, queue
        self._fp = bytes.fromhex(mtype.fingerprint())
        self._error: TypeMismatch | None = None
        self._cur: tuple[_shm.ReaderSegment | None, int, np.ndarray] | None = None
        # the slot of the view the last latest() replaced: unpinned before this subscriber
        # sleeps (or at the next hand-out), not on the way to the new view
        self._stale: tuple[_shm.ReaderSegment, int] | None = None
        self._inline_new: np.ndarray | None = None   # newest record received over zenoh
        self._records: collections.deque = collections.deque(maxlen=max(queue, 1))
        self._last: np.ndarray | None = None
        self._queued: dict[str, int] = {}    # publisher's segment -> newest seq queued
        self._received_net = 0               # latest-value mode: records received over zenoh
        self._stored = 0                     # queued mode: records queued (under self._cond)
        self._cond = threading.Condition()
        theirs = bus._fetch_type(topic)
        if theirs is not None and theirs != mtype:
            self.close()
            raise _mismatch(topic, mtype, theirs, theirs.fingerprint())
        if not bus.shm:
            self._listen_net(topic)
        self._announce(topic)
        self._watch = bus.session.liveliness().declare_subscriber(
            f"inhand/{bus.run_id}/@pub/*/*/*/{topic}", _direct(self._on_publisher), history=True)
        if queue:
            self._start(self._pump, f"inhand-sub-{topic}")

    def _follows(self, topic: str, fp: bytes) -> bool:
        """Our type: yes. Another: a TypeMismatch when the publisher's type query confirms that
        fingerprint, else a stray announcement (dropped and counted)."""
        if fp == self._fp:
            return True
        if self._error is None:
            theirs = self.bus._fetch_type(topic, fp)
            if theirs is None:
                self._reject(f"an announcement on {topic!r} of fingerprint {fp.hex()} that no "
                             "type query confirms")
            else:
                self._error = _mismatch(self.topic, self.mtype, theirs, fp.hex())
        return False

    def _expects(self, topic: str, fp: bytes) -> bool:
        return topic == self.topic and fp == self._fp

    def _itemsize(self, fp: bytes) -> int | None:
        return self.mtype.itemsize if fp == self._fp else None

    def _dtype(self, topic: str, fp: bytes) -> np.dtype:
        return self.mtype.dtype

    def _raise(self) -> None:
        if self._error is not None:
            raise self._error
        if self.closed:
            raise UserError(f"subscriber of {self.topic!r} is closed")

    def _from_bytes(self, data: bytes, offset: int) -> np.ndarray:
        return np.frombuffer(data, dtype=self.mtype.dtype, count=1, offset=offset).reshape(())

    # --- latest-value mode: everything runs in the caller's thread ---
    def _take_inline(self) -> None:
        """Handle zenoh's events; keep the newest record received over zenoh."""
        if self.control or self.inline:
            for _, _, _, data, off, _ in self._drain():
                self._inline_new = self._from_bytes(data, off)
                self._received_net += 1

    def _poll(self) -> bool:
        """Handle zenoh's events; return whether a record newer than the one handed out
        exists."""
        self._take_inline()
        self._looked()
        fresh = self._inline_new is not None
        delivered = self.delivered
        for name, seg in self.segments.items():
            fresh = fresh or seg.last()[1] > delivered.get(name, 0)
        return fresh

    def _received(self) -> int:
        """The newest seq received from the publishers still alive (latest-value mode: what
        the segments hold; queued mode: what reached the queue, under self._cond)."""
        if self.queue:
            return max(self._queued.values(), default=0)
        seqs = [seg.last()[1] for seg in self.segments.values()]
        seqs += [seq for name, seq in self.delivered.items() if name not in self.segments]
        return max(seqs, default=0)

    def _hand_out(self, seg: _shm.ReaderSegment | None, slot: int, view: np.ndarray) -> None:
        self._release_stale()               # so a subscriber pins two slots at most
        if self._cur is not None and self._cur[0] is not None:
            self._stale = (self._cur[0], self._cur[1])
        self._cur = (seg, slot, view)

    def _release_stale(self) -> None:
        if self._stale is not None:
            self._stale[0].unpin(self._stale[1])
            self._stale = None

    def _drop_segment(self, seg: _shm.ReaderSegment) -> None:
        if self._cur is not None and self._cur[0] is seg:
            self._cur = (None, -1, self._cur[2])   # its publisher is gone: nothing overwrites it
        if self._stale is not None and self._stale[0] is seg:
            self._stale = None                     # (closing it drops its pins)
        seg.close()
        self._forget_publisher(seg.name)

    def _forget_publisher(self, seg: str) -> None:
        with self._cond:
            self._queued.pop(seg, None)   # a restarted publisher counts from 1 again

    def latest(self) -> np.ndarray | None:
        """The newest record as a read-only 0-d view (None before the first one). Valid until
        this subscriber's next latest()/take() or close() (see the module docstring)."""
        if self.queue:
            self._raise()
            with self._cond:
                return self._last
        self._take_inline()
        if self._error is not None or self.closed:
            self._raise()
        if self._inline_new is not None:
            self._hand_out(None, -1, self._inline_new)
            self._inline_new = None
        for name, seg in self.segments.items():
            for _ in range(3):          # the writer may lap us between last() and pin()
                slot, seq = seg.last()
                handed = self.delivered.get(name, 0)
                if seq <= handed:
                    break
                got = seg.pin(slot)
                if got > handed:
                    self.delivered[name] = got
                    self._hand_out(seg, slot, seg.view(slot, self.mtype.dtype))
                    break
                if got:
                    seg.unpin(slot)
        self._reap()
        return self._cur[2] if self._cur is not None else None

    # --- queued mode: a worker thread copies records as they arrive ---
    def _pump(self) -> None:
        while self._idle():
            try:
                for _, _, seq, data, off, seg in self._drain():
                    self._store(self._from_bytes(data, off), seq, seg)
                self._catch_up(lambda _t, _f, view, seq, seg: self._store(view.copy(), seq, seg))
            except Exception:                # keep receiving; a bug here must not go silent
                log.exception("subscriber of %s failed to receive", self.topic)
            with self._cond:
                self._cond.notify_all()

    def _store(self, rec: np.ndarray, seq: int, seg: str) -> None:
        rec.flags.writeable = False
        with self._cond:
            self._records.append(rec)
            self._last = rec
            self._queued[seg] = seq
            self._stored += 1

    def take(self) -> list[np.ndarray]:
        """Queued mode: every record since the last take(), oldest first (at most ``queue``).
        Latest-value mode: [the newest record] if it is new, else []."""
        self._raise()
        if not self.queue:
            before = self._cur[2] if self._cur is not None else None
            rec = self.latest()
            return [] if rec is None or rec is before else [rec]
        with self._cond:
            out = list(self._records)
            self._records.clear()
        return out

    def wait(self, timeout: float) -> bool:
        """Block up to ``timeout`` s until a record not yet handed out is available."""
        if self.queue:
            return self._wait(lambda: bool(self._records), timeout)
        deadline = time.monotonic() + max(0.0, timeout)
        while True:
            fresh = self._poll()
            if self._error is not None or self.closed:
                self._raise()
            if fresh:
                return True
            left = deadline - time.monotonic()
            if left <= 0:
                return False
            self._release_stale()
            self._sleep(min(left, self.POLL))

    def wait_for_seq(self, seq: int, timeout: float) -> bool:
        """Block up to ``timeout`` s until a record with seq >= ``seq`` has been received."""
        def reached() -> bool:
            if not self.queue:
                self._poll()
            return self._received() >= seq
        return self._wait(reached, timeout)

    def arrivals(self) -> int:
        """A number that changes whenever a record reaches this subscriber (compare two values;
        it carries no other meaning): the sum of the mapped segments' newest seqs plus the
        records received over zenoh (latest-value mode), the records queued (queued mode)."""
        if self.queue:
            with self._cond:
                return self._stored
        self._poll()
        return self._newest() + self._received_net

    def wait_arrival(self, since: int, timeout: float) -> bool:
        """Block up to ``timeout`` s until :meth:`arrivals` differs from ``since`` (a record
        arrived after that value was taken, whether or not it was handed out since)."""
        return self._wait(lambda: self.arrivals() != since, timeout)

    def _wait(self, ready: Callable[[], bool], timeout: float) -> bool:
        deadline = time.monotonic() + max(0.0, timeout)
        while True:
            self._raise()
            if self.queue:
                with self._cond:
                    if ready():
                        return True
                    left = deadline - time.monotonic()
                    if left <= 0:
                        return False
                    self._cond.wait(min(left, self.POLL))
                continue
            if ready():
                self._raise()
                return True
            left = deadline - time.monotonic()
            if left <= 0:
                return False
            self._release_stale()
            self._sleep(min(left, self.POLL))

    def close(self) -> None:
        """Release pins and withdraw the subscriber."""
        self._release_stale()
        if self._cur is not None and self._cur[0] is not None:
            self._cur[0].unpin(self._cur[1])
        self._cur = None
        super().close()
        with self._cond:
            self._cond.notify_all()


class AllTopics(_Endpoint):
    """Every topic of the run, delivered to one callback from a background thread (recorder).
    ``lost``: records overwritten before they could be delivered (or of an unknown type)."""

    BACKLOG = 4096       # records received over zenoh and not yet handed to the callback

    def __init__(self, bus: Bus, callback: Callable[[str, MessageType, np.ndarray], None]) -> None:
        super().__init__(bus, self.BACKLOG, "subscribe_all")
        self.callback = callback
        self.types: dict[bytes, MessageType] = {}
        self._watch = bus.session.liveliness().declare_subscriber(
            f"inhand/{bus.run_id}/@pub/*/*/*/**", _direct(self._on_publisher), history=True)
        self._start(self._pump, "inhand-subscribe-all")

    def _resolve(self, topic: str, fp: bytes) -> None:
        if fp not in self.types:
            found = self.bus._fetch_type(topic, fp)
            if found is not None:
                self.types[fp] = found

    def _follows(self, topic: str, fp: bytes) -> bool:
        """Every topic up to MAX_TOPICS; a type not resolved now is retried per record."""
        if topic not in self._tokens and len(self._tokens) >= MAX_TOPICS:
            self._reject(f"topic {topic!r} ({MAX_TOPICS} topics followed already)")
            return False
        self._resolve(topic, fp)
        return True

    def _expects(self, topic: str, fp: bytes) -> bool:
        return fp in self.types and topic in self._tokens

    def _itemsize(self, fp: bytes) -> int | None:
        found = self.types.get(fp)
        return None if found is None else found.itemsize

    def _dtype(self, topic: str, fp: bytes) -> np.dtype:
        return self.types[fp].dtype

    def _pump(self) -> None:
        while self._idle():
            try:
                for topic, fp, _, data, off, _ in self._drain():
                    mtype = self.types[fp]
                    self._call(topic, mtype, np.frombuffer(data, dtype=mtype.dtype, count=1,
                                                           offset=off).reshape(()))
                self._catch_up(lambda t, fp, view, _s, _n: self._call(t, self.types[fp], view))
            except Exception:                # keep receiving; a bug here must not go silent
                log.exception("subscribe_all failed to receive")

    def _call(self, topic: str, mtype: MessageType, rec: np.ndarray) -> None:
        try:
            self.callback(topic, mtype, rec)
        except Exception:
            log.exception("subscribe_all callback failed on %s", topic)
