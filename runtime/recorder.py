"""The recorder: every topic of a run (heartbeats and events included) into one MCAP file.

:class:`McapRecorder` is the plain object: ``feed(topic, mtype, record)`` may be called from
any thread (the bus's subscribe_all callback); it copies the record into a bounded queue and
returns at once. A writer thread encodes (:mod:`inhand.runtime.mcap_codec`), writes small
zstd chunks and, every ``flush_period`` seconds, closes the current chunk and hands it to
the OS, so a SIGKILL loses at most about ``flush_period`` plus what was still queued.
A full queue (``queue_max`` records or 256 MiB) drops the record and counts it; gaps in a
topic's sequence numbers are counted too (every record missing from the file: lost on the
bus or dropped here). Both go into the file's ``recorder`` metadata, the drops also into the
node's heartbeat (``rejected``, via ``Node.count("dropped")``).

Times: a message's MCAP log time is its header stamp (the run clock: Unix ns under the wall
clock, simulated ns from 0 under lockstep; an unstamped record (stamp <= 0) gets the receive
time under the wall clock, 0 under lockstep), its publish time the recorder's wall-clock
receive time.

:class:`RecorderNode` wraps it as a node (its own process, so it never slows a control loop):
default file ``runs/<launch-name>-<UTC time>.mcap`` (an existing file is never overwritten:
a numeric suffix is added, e.g. after a restart; the file is created with O_EXCL|O_NOFOLLOW,
so a symbolic link planted at its name is refused with a one-line error, exit code 2, and
nothing is written through it, and a name another process takes meanwhile is stepped over;
a symbolic link among the parent directories is followed); the resolved launch file (param
``launch``, else the environment variable ``INHAND_LAUNCH`` that the supervisor sets), the
package version and the host go in as metadata and an attachment. The launch name comes
from the param ``launch_name``, else ``INHAND_LAUNCH_NAME``, else the supervisor's run id.
"""

from __future__ import annotations

import collections
import contextlib
import datetime
import getpass
import os
import platform
import re
import socket
import sys
import threading
import time
from collections.abc import Callable, Sequence
from importlib.metadata import PackageNotFoundError, version
from pathlib import Path
from typing import Any, ClassVar

import numpy as np

from inhand.core.errors import UserError
from inhand.core.messages import MessageType
from inhand.runtime.bounded_queue import BoundedQueue
from inhand.runtime.mcap_codec import record_channel, view_channels
from inhand.runtime.mcap_writer import CHUNK_SIZE, LogWriter, PathTakenError
from inhand.runtime.node import Node, NodeContext
from inhand.runtime.plugins import load_views

FLUSH_PERIOD = 0.5  # s between forced chunk flushes (crash loses at most about this)
QUEUE_MAX = 200_000  # records waiting for the writer thread before drops start
QUEUE_BYTES = 256 * 1024 * 1024  # ... or bytes of them
TAKEN_RETRIES = 100  # names a new recorder tries when others take them as it creates its file
CLOSE_GRACE, QUIET = 1.0, 0.15  # s: on close, wait (at most) until no record came for QUIET


def package_version() -> str:
    try:
        return version("inhand")
    except PackageNotFoundError:
        return "unknown"


def host_info() -> dict[str, str]:
    """Who/where recorded: host name, OS, Python, user, pid."""
    try:
        user = getpass.getuser()
    except (KeyError, OSError):
        user = "unknown"
    return {"host": socket.gethostname(), "platform": platform.platform(),
            "python": sys.version.split()[0], "user": user, "pid": str(os.getpid())}


def log_name(directory: str | Path, launch_name: str, when: float | None = None) -> Path:
    """``<directory>/<launch-name>-<UTC time>.mcap`` (which may exist)."""
    stamp = datetime.datetime.fromtimestamp(time.time() if when is None else when,
                                            datetime.UTC).strftime("%Y%m%dT%H%M%SZ")
    return Path(directory) / f"{launch_name or 'run'}-{stamp}.mcap"


def default_path(directory: str | Path, launch_name: str, when: float | None = None) -> Path:
    """`log_name`, with a numeric suffix if it exists."""
    return unused_path(log_name(directory, launch_name, when))


def unused_path(path: str | Path) -> Path:
    """``path``, or ``<stem>-1<suffix>``, ``-2``, ... if it exists: a recorder restarted by
    the supervisor must never overwrite the file of its previous process. A symbolic link is
    not stepped over: it is returned, and the recorder refuses it (`LogWriter`)."""
    path = Path(path)
    out, k = path, 1
    while os.path.lexists(out) and not out.is_symlink():
        out, k = path.with_name(f"{path.stem}-{k}{path.suffix}"), k + 1
    return out


def new_recorder(path: str | Path, **options: Any) -> McapRecorder:
    """A `McapRecorder` (`options`) on ``unused_path(path)``. A name that another process
    creates between that look and the exclusive create is stepped over (the next free one is
    taken), so two recorders started at once never fail on, nor share, one name."""
    for _ in range(TAKEN_RETRIES):
        try:
            return McapRecorder(unused_path(path), **options)
        except PathTakenError:
            continue  # it exists now: unused_path steps over it
    raise UserError(f"recorder: every name tried for {path} was taken as it was created")


def launch_text(spec: Any) -> str:
    """A resolved LaunchSpec (after ``--set`` overrides) as launch-file YAML, for the log.

    Loading the text again gives the same nodes, periods, budgets, params and policies."""
    import dataclasses

    import yaml

    nodes = {}
    for n in spec.nodes:  # every other NodeSpec field is a launch-file key of the same name
        fields = {k: v for k, v in dataclasses.asdict(n).items()  # delayed: derived on load
                  if k not in ("name", "target", "kind", "delayed")}
        nodes[n.name] = {"class" if n.kind == "class" else "driver": n.target, **fields}
    doc = {"name": spec.name, "clock": spec.clock, "duration": spec.duration,
           "startup_timeout": spec.startup_timeout, "order": [n.name for n in spec.nodes],
           "nodes": nodes}
    return f"# resolved from {spec.source}\n" + yaml.safe_dump(doc, sort_keys=False)


def launch_name_of(run_id: str) -> str:
    """The launch name in a supervisor run id ``<name>-<yyyymmdd-hhmmss>-<6 hex>``, else the
    run id itself."""
    match = re.match(r"^(.+)-\d{8}-\d{6}-[0-9a-f]{6}$", run_id)
    return match.group(1) if match else run_id


class _Topic:
    """Per (topic, type): (channel id, spec, whether a provider's view) of its channels, and
    sequence tracking."""

    __slots__ = ("channels", "count", "gaps", "last_seq")

    def __init__(self, channels: list[tuple[int, Any, bool]]) -> None:
        self.channels = channels
        self.last_seq = 0
        self.gaps = 0
        self.count = 0


class McapRecorder:
    """Records fed bus records into ``path`` on a writer thread (see the module docstring)."""

    def __init__(self, path: str | Path, flush_period: float = FLUSH_PERIOD,
                 queue_max: int = QUEUE_MAX, views: bool = True, chunk_size: int = CHUNK_SIZE,
                 compression: str = "zstd", wall_clock: bool = False,
                 exclusive: bool = True, providers: Sequence[Any] = (),
                 tap: Callable[[Any, int, bytes], None] | None = None) -> None:
        """``wall_clock``: the run clock is Unix time, so an unstamped record (stamp <= 0) is
        logged at its receive time instead of at 1970. ``exclusive`` (the node's): the file
        must be new; False: an existing file or device is written over (never a link).
        ``providers``: view providers (:func:`inhand.runtime.plugins.load_views`, the scene
        in Foxglove's 3D panel), written beside the pose views when ``views`` is set: their
        channels of each topic, and their geometry once, at the first record's time.
        ``tap(spec, log_time, data)``: called (on the writer thread, outside the writer's
        lock) with every message written, e.g. to serve it live
        (:class:`inhand.runtime.foxglove_live.LiveTap`).

        A provider's view that fails on a record (any exception: a plug-in's bug, data it does
        not expect) is skipped and counted (``view_errors``, the newest in ``view_error``), and
        so is a failing tap (``tap_errors``): neither stops the recording."""
        self.path = Path(path)
        self.wall_clock = bool(wall_clock)
        self.flush_period = float(flush_period)
        self.queue_max = int(queue_max)
        self.views = bool(views)
        self._tap = tap
        self._all_providers = list(providers) if self.views else []
        self._providers = list(self._all_providers)   # those whose geometry is not written yet
        self._writer = LogWriter(self.path, chunk_size=chunk_size, compression=compression,
                                 exclusive=exclusive)
        self._queue = BoundedQueue(self.queue_max, QUEUE_BYTES)
        self._wake = threading.Event()
        self._stop = threading.Event()
        self._topics: dict[tuple[str, MessageType], _Topic] = {}
        self._lock = threading.Lock()  # guards the writer for metadata calls from other threads
        self.received = 0
        self.dropped = 0
        self.dropped_by_topic: collections.Counter[str] = collections.Counter()
        self.encode_errors = 0
        self.view_errors = self.tap_errors = 0
        self.view_error = ""   # the newest view or tap failure, for the node's log
        self.error: BaseException | None = None
        self.flushes = 0
        self._thread = threading.Thread(target=self._run, name="recorder-writer", daemon=True)
        self._thread.start()

    # --- any thread -----------------------------------------------------------------------

    def feed(self, topic: str, mtype: MessageType, record: np.ndarray) -> None:
        """Queue a copy of ``record`` (never blocks; drops and counts when the queue is full)."""
        self.received += 1
        if self.error is not None or not self._queue.has_room(mtype.itemsize):
            self.dropped += 1
            self.dropped_by_topic[topic] += 1
            return
        self._queue.offer((topic, mtype, np.array(record, copy=True), time.time_ns()),
                          mtype.itemsize)
        self._wake.set()

    def metadata(self, name: str, data: dict) -> None:
        with self._lock:
            self._writer.metadata(name, data)

    def attachment(self, name: str, media_type: str, data: bytes) -> None:
        with self._lock:
            self._writer.attachment(name, media_type, data, time.time_ns())

    @property
    def seq_gaps(self) -> dict[str, int]:
        return {t: s.gaps for (t, _), s in list(self._topics.items()) if s.gaps}

    @property
    def pending(self) -> int:
        return len(self._queue)

    def stats(self) -> dict[str, int]:
        return {"received": self.received, "written": self._writer.messages,
                "dropped": self.dropped, "seq_gaps": sum(self.seq_gaps.values()),
                "encode_errors": self.encode_errors, "view_errors": self.view_errors,
                "tap_errors": self.tap_errors, "flushes": self.flushes}

    def close(self) -> None:
        """Write what is queued, the final counts and the summary; close the file."""
        self._stop.set()
        self._wake.set()
        self._thread.join()
        with self._lock:
            if self.error is not None:  # the file is damaged already: close what we can
                with contextlib.suppress(OSError, ValueError):
                    self._writer.close()
                return
            stats = {k: str(v) for k, v in self.stats().items()}
            for topic, n in self.dropped_by_topic.items():
                stats[f"dropped.{topic}"] = str(n)
            for topic, n in self.seq_gaps.items():
                stats[f"seq_gaps.{topic}"] = str(n)
            self._writer.metadata("recorder", stats)
            self._writer.close()

    # --- writer thread --------------------------------------------------------------------

    def _run(self) -> None:
        next_flush = time.monotonic() + self.flush_period
        try:
            while True:
                self._wake.wait(max(0.0, min(0.05, next_flush - time.monotonic())))
                self._wake.clear()
                self._drain()
                if time.monotonic() >= next_flush or self._stop.is_set():
                    with self._lock:
                        self._writer.flush()
                    self.flushes += 1
                    next_flush = time.monotonic() + self.flush_period
                if self._stop.is_set() and not self._queue:
                    return
        except BaseException as exc:  # disk full, closed file: stop writing, keep counting
            self.error = exc
            self.dropped += self._queue.clear()

    def _drain(self) -> None:
        queue = self._queue
        while queue:
            topic, mtype, record, received = queue.take()
            entry = self._topics.get((topic, mtype))
            if entry is None:
                entry = self._register(topic, mtype)
            header = record["header"]
            stamp, seq = int(header["stamp"]), int(header["seq"])
            if entry.count and seq > entry.last_seq + 1:
                entry.gaps += seq - entry.last_seq - 1
            entry.last_seq = seq
            entry.count += 1
            log_time = stamp if stamp > 0 else (received if self.wall_clock else 0)
            if self._providers:   # their geometry, once, at the first record
                self._write_geometry(log_time)
            written = []
            with self._lock:
                for cid, spec, is_view in entry.channels:
                    try:
                        data = spec.encode(record)
                    except (ValueError, TypeError):  # a record its own type cannot encode
                        self.encode_errors += 1
                        continue
                    except Exception as exc:   # a provider's view failing: skip it, count it
                        if not is_view:
                            raise
                        self._view_failed(spec.topic, exc)
                        continue
                    self._writer.write(cid, log_time, data, received, seq)
                    written.append((spec, data))
            if self._tap is not None:
                for spec, data in written:
                    self._tapped(spec, log_time, data)

    def _view_failed(self, what: str, exc: Exception) -> None:
        self.view_errors += 1
        self.view_error = f"{what}: {type(exc).__name__}: {exc}"

    def _tapped(self, spec: Any, log_time: int, data: bytes) -> None:
        try:
            self._tap(spec, log_time, data)
        except Exception as exc:   # the live view failing never stops the recording
            self.tap_errors += 1
            self.view_error = f"live view: {type(exc).__name__}: {exc}"

    def _write_geometry(self, log_time: int) -> None:
        providers, self._providers = self._providers, []
        for provider in providers:
            try:
                spec, data = provider.geometry_view(), provider.geometry(log_time)
            except Exception as exc:
                self._view_failed("geometry", exc)
                continue
            with self._lock:
                cid = self._writer.channel(spec)
                self._writer.write(cid, log_time, data, time.time_ns())
            if self._tap is not None:
                self._tapped(spec, log_time, data)

    def _register(self, topic: str, mtype: MessageType) -> _Topic:
        specs = [(record_channel(topic, mtype), False)]
        if self.views:
            specs += [(s, False) for s in view_channels(topic, mtype)]
            for provider in self._all_providers:
                try:
                    specs += [(s, True) for s in provider.channels(topic, mtype)]
                except Exception as exc:   # its views of this topic are left out
                    self._view_failed(topic, exc)
        with self._lock:
            channels = [(self._writer.channel(s), s, is_view) for s, is_view in specs]
        entry = self._topics[(topic, mtype)] = _Topic(channels)
        return entry


class RecorderNode(Node):
    """The recorder as a node of the run (see the module docstring for its parameters)."""

    period = 0.5
    role: ClassVar[str] = "recorder"   # the supervisor stops it last
    inputs: ClassVar[dict[str, str]] = {"*": "*"}   # every topic of the run, any type
    defaults: ClassVar[dict] = {
        "path": "",  # output file; "" = <dir>/<launch_name>-<UTC time>.mcap
        "dir": "runs",
        "launch_name": "",  # "" = the run id
        "launch": "",  # the resolved launch file (YAML or JSON text), stored in the log
        "flush_period": FLUSH_PERIOD,
        "queue": QUEUE_MAX,
        "views": True,  # also write the Foxglove views (poses; the scene: entry points
                        # inhand.views, from the launch file's scene)
        "compression": "zstd",
        # serve what it writes to Foxglove live (runtime/foxglove_live.py, inhand[foxglove]):
        # the cheap live view, nothing received or encoded twice
        "foxglove": False,
        "foxglove_host": "127.0.0.1",   # this host only; another address is an explicit choice
        "foxglove_port": 8765,
    }

    def __init__(self, ctx: NodeContext) -> None:
        super().__init__(ctx)
        p = {**self.defaults, **ctx.params}
        if p["compression"] not in ("zstd", "lz4", "none"):
            raise UserError(f"recorder: compression must be zstd, lz4 or none, "
                            f"got {p['compression']!r}")
        name = p["launch_name"] or os.environ.get("INHAND_LAUNCH_NAME") or \
            launch_name_of(ctx.run_id)
        launch = p["launch"] or os.environ.get("INHAND_LAUNCH", "")
        providers: list[Any] = []
        if p["views"]:
            try:
                providers = load_views(launch)
            except UserError as exc:   # the log without the scene, never no log
                self.count("views")
                self.log.warning("recorder: no scene views: %s", exc)
        self.live: Any = None
        if p["foxglove"]:
            from inhand.runtime.foxglove_live import LiveTap

            try:
                self.live = LiveTap(str(p["foxglove_host"]), int(p["foxglove_port"]),
                                    f"inhand {ctx.run_id}", wall_clock=ctx.clock.kind == "wall")
            except UserError as exc:   # no SDK, port taken: the log without the live view
                self.count("foxglove")
                self.log.warning("recorder: no live view: %s", exc)
            else:
                self.log.info("recorder: live view on %s", self.live.url)
        recorder = None
        try:
            recorder = self.recorder = new_recorder(
                p["path"] or log_name(p["dir"], name), flush_period=p["flush_period"],
                queue_max=p["queue"], views=p["views"], compression=p["compression"],
                wall_clock=ctx.clock.kind == "wall", providers=providers, tap=self.live)
            path = self.recorder.path
            self.recorder.metadata("run", {
                "run_id": ctx.run_id, "launch_name": name, "clock": ctx.clock.kind,
                "inhand_version": package_version(),
                "start_utc": datetime.datetime.now(datetime.UTC).isoformat(), **host_info()})
            if launch:
                self.recorder.attachment("launch.yaml", "application/yaml", launch.encode())
            self._reported_drops = self._reported_view_errors = 0
            self._subscription = ctx.bus.subscribe_all(self.recorder.feed)
        except BaseException:   # a start that failed or was cut short (the node host's
            if recorder is not None:        # StartInterrupted): a complete file, no server
                recorder.close()
            if self.live is not None:
                self.live.stop()
            raise
        self.log.info("recording to %s", path)

    def step(self, now: int) -> None:
        if self.live is not None:
            self.live.report(self)
        drops = self.recorder.dropped + int(getattr(self._subscription, "lost", 0))
        if drops > self._reported_drops:
            self.count("dropped", drops - self._reported_drops)
            self.log.warning("recorder dropped %d records (%d in total)",
                             drops - self._reported_drops, drops)
            self._reported_drops = drops
        view_errors = self.recorder.view_errors + self.recorder.tap_errors
        if view_errors > self._reported_view_errors:
            self.count("view_errors", view_errors - self._reported_view_errors)
            self.log.warning("recorder: %d view messages skipped (%d in total), the newest: %s",
                             view_errors - self._reported_view_errors, view_errors,
                             self.recorder.view_error)
            self._reported_view_errors = view_errors
        if self.recorder.error is not None:
            raise RuntimeError(f"recorder cannot write {self.recorder.path}: "
                               f"{self.recorder.error}")

    def close(self) -> None:
        # records still in flight when the run stops: wait until the bus is quiet (bounded)
        deadline, last = time.monotonic() + CLOSE_GRACE, -1
        while time.monotonic() < deadline and self.recorder.received != last:
            last = self.recorder.received
            time.sleep(QUIET)
        self._subscription.close()
        lost = int(getattr(self._subscription, "lost", 0))
        if lost:
            self.recorder.metadata("bus", {"lost": str(lost)})
        self.recorder.close()
        if self.live is not None:
            self.live.stop()
            self.live.report(self)   # its losses since the last heartbeat: warned at least
        self.log.info("recorded %s: %s, cpu %.2f s", self.recorder.path, self.recorder.stats(),
                      time.process_time())   # the process's, its threads' (bench foxglove)
