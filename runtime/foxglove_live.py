"""Live view: a run's topics and its scene served to Foxglove over a WebSocket (foxglove-sdk).

:class:`FoxgloveNode` (``class: inhand.runtime.foxglove_live:FoxgloveNode``) starts
foxglove-sdk's WebSocket server (the optional extra ``inhand[foxglove]``) on ``host:port``,
``127.0.0.1:8765`` by default: binding another address is an explicit choice (the server has no
authentication; docs/security.md). It serves every bus topic of the run as the recorder writes
it (the CDR record channel and the pose views, :mod:`inhand.runtime.mcap_codec`) and the scene
views of the entry points ``inhand.views`` (the hand's link frames, geometry, goal ghost,
forces, plan paths: :mod:`inhand.models.foxglove_scene`), each at its topic's rate. The
geometry is sent again when a viewer subscribes to it (at the next look, every ``REFRESH`` s),
so a viewer that connects later sees the hand at once, and every ``geometry_period`` seconds.

Unwatched, it costs the run nothing but its process: it receives the run's records until every
topic has been advertised (no new topic for ``idle_after`` seconds) and then, while no viewer
subscribes to any channel, closes its bus subscription; it opens it again when a viewer
subscribes (a topic that first appears while nobody watches is advertised from then on).
It never slows the run: the bus callback copies a record into a bounded queue (``queue``
records; a full queue drops the record and counts it: ``dropped`` in the heartbeat's
``rejected``) and returns; a worker thread, every ``SEND_PERIOD`` s, encodes the queue's
records for the channels some viewer subscribes to and hands them to the server in a burst
(as :class:`LiveTap` does), which keeps at most ``backlog`` messages per viewer and drops
the oldest when a viewer reads too slowly.

Slow viewers: foxglove-sdk (0.30) exposes no count of the messages it drops for a viewer; it
only logs "outbox for client ... full" (logger :data:`SDK_OUTBOX_LOGGER`, at most once every
30 s per process). :class:`SlowViewers` counts those reports, and both live views put the
count in their heartbeat (``viewer_full``, in ``rejected``) with a warning: a lower bound of
the episodes of drops, never of the messages dropped.

:class:`LiveTap` is the cheap live view: the recorder (param ``foxglove: true``, the twin
launch file ``launch/sim_rotate_sphere_foxglove.yaml``) serves every message it writes as
written, so nothing is received from the bus or encoded a second time, and hands them to the
server in bursts, every ``SEND_PERIOD`` s; the ``foxglove`` node
is for a run whose recorder does not write the views, or a viewer of its own process.

:class:`LogServer` serves a recorded log the same way (``inhand play LOG --foxglove``): its
channels as written, with their original spacing.
"""

from __future__ import annotations

import logging
import os
import sys
import threading
import time
from collections.abc import Callable, Iterable
from typing import Any, ClassVar

import numpy as np

from inhand.core.errors import UserError
from inhand.core.messages import MessageType
from inhand.runtime.bounded_queue import BoundedQueue
from inhand.runtime.mcap_codec import record_channel, view_channels
from inhand.runtime.node import Node, NodeContext
from inhand.runtime.plugins import load_views

HOST, PORT = "127.0.0.1", 8765
QUEUE = 2000            # records waiting for the worker before drops start ...
QUEUE_BYTES = 64 * 1024 * 1024   # ... or bytes of them (a few seconds of camera images)
BACKLOG = 256           # messages the server keeps per viewer (then drops the oldest)
GEOMETRY_PERIOD = 2.0   # s between re-sent geometry messages (and at once to a new viewer)
REFRESH = 0.25          # s between looks at which channels have viewers
STOP_TIMEOUT = 1.0      # s the server's stop may take before the process exits anyway
IDLE_AFTER = 3.0        # s without a new topic and without a viewer: stop receiving
SEND_PERIOD = 1 / 30    # s between the live tap's bursts of sends (a viewer's frame rate)


SDK_OUTBOX_LOGGER = "foxglove.websocket.connected_client.send_lossy"


class _OutboxFull(logging.Handler):
    """Counts foxglove-sdk's "outbox for client ... full" log records (see the docstring)."""

    def __init__(self) -> None:
        super().__init__(logging.INFO)
        self.count = 0

    def emit(self, record: logging.LogRecord) -> None:
        if "full" in record.getMessage():
            self.count += 1


_OUTBOX_FULL = _OutboxFull()


class SlowViewers:
    """The SDK's reports of a viewer's full outbox since the last :meth:`new` (any server of
    this process: the SDK reports them per process)."""

    def __init__(self) -> None:
        self._seen = _OUTBOX_FULL.count

    def new(self) -> int:
        """Reports since the last call."""
        count = _OUTBOX_FULL.count
        n, self._seen = count - self._seen, count
        return n


def _watch_outboxes() -> None:
    """Route the SDK's log into Python's logging (once per process, before a server starts)
    and count its full-outbox reports."""
    import foxglove

    logger = logging.getLogger(SDK_OUTBOX_LOGGER)
    if _OUTBOX_FULL not in logger.handlers:
        logger.addHandler(_OUTBOX_FULL)
        sdk = logging.getLogger("foxglove")   # its lines on stderr like a node's
        handler = logging.StreamHandler(sys.stderr)
        handler.setFormatter(logging.Formatter("[foxglove-sdk] %(levelname)s: %(message)s"))
        sdk.addHandler(handler)
        sdk.setLevel(logging.INFO)
        sdk.propagate = False
        foxglove.set_log_level(logging.INFO)


def start_server(host: str, port: int, backlog: int, name: str,
                 on_subscribe: Callable[[str], None] | None = None) -> Any:
    """foxglove-sdk's WebSocket server on ``host:port``; UserError (one line) when the SDK is
    not installed or the port cannot be bound. ``on_subscribe(topic)``: called (on one of the
    SDK's threads) when a viewer subscribes to a channel, once the channel has it as a sink."""
    try:
        import foxglove
        from foxglove.websocket import ServerListener
    except ImportError:
        raise UserError("the foxglove live view needs foxglove-sdk: "
                        "pip install 'inhand[foxglove]'") from None
    _watch_outboxes()

    listener = None
    if on_subscribe is not None:
        class Listener(ServerListener):   # the SDK's no-op defaults for its other callbacks
            def on_subscribe(self, client: Any, channel: Any) -> None:
                on_subscribe(channel.topic)

        listener = Listener()
    try:
        return foxglove.start_server(name=name, host=host, port=int(port),
                                     message_backlog_size=int(backlog),
                                     server_listener=listener)
    except (RuntimeError, OSError, ValueError) as exc:
        raise UserError(f"foxglove: cannot serve on {host}:{port}: {exc}") from None


def stop_server(server: Any, timeout: float = STOP_TIMEOUT) -> None:
    """Stop the server, waiting at most ``timeout`` s: its stop waits for every viewer's
    connection to close, and a viewer that stopped reading never closes it."""
    thread = threading.Thread(target=server.stop, name="foxglove-stop", daemon=True)
    thread.start()
    thread.join(timeout)


class Subscribed:
    """An ``on_subscribe`` of :func:`start_server`: whether a viewer subscribed to one of
    ``topics`` since the last :meth:`take` (set on the SDK's thread, taken on another)."""

    def __init__(self, topics: Iterable[str]) -> None:
        self.topics = frozenset(topics)
        self._event = threading.Event()

    def __call__(self, topic: str) -> None:
        if topic in self.topics:
            self._event.set()

    def take(self) -> bool:
        """Whether one subscribed since the last call (a subscription during the call counts
        for the next, so a send after the call reaches it either way)."""
        if not self._event.is_set():
            return False
        self._event.clear()
        return True


def sdk_channel(spec: Any) -> Any:
    """A foxglove-sdk channel of a ChannelSpec-like ``spec`` (topic, schema, encodings)."""
    import foxglove

    text = spec.schema_text
    schema = foxglove.Schema(name=spec.schema_name, encoding=spec.schema_encoding,
                             data=text.encode() if isinstance(text, str) else bytes(text))
    return foxglove.Channel(spec.topic, schema=schema, message_encoding=spec.message_encoding,
                            metadata={str(k): str(v) for k, v in spec.metadata.items()})


class _Served:
    """The channels of one (topic, type): (sdk channel, spec) pairs, and whether its records
    are needed (a viewer subscribes to one of them, or one keeps state other views read)."""

    __slots__ = ("channels", "stateful", "wanted")

    def __init__(self, channels: list[tuple[Any, Any]]) -> None:
        self.channels = channels
        self.stateful = any(getattr(spec, "keeps_state", False) for _, spec in channels)
        self.wanted = True   # until the first look: the first record is encoded if watched


class FoxgloveNode(Node):
    """Serves the run live to Foxglove (see the module docstring for its parameters)."""

    period = REFRESH
    inputs: ClassVar[dict[str, str]] = {"*": "*"}   # every topic of the run, any type
    defaults: ClassVar[dict] = {
        "host": HOST,       # the address to bind: 127.0.0.1 (this host only) unless chosen
        "port": PORT,
        "queue": QUEUE,
        "backlog": BACKLOG,
        "geometry_period": GEOMETRY_PERIOD,
        "idle_after": IDLE_AFTER,
        "views": True,      # also serve the pose and scene views
    }

    def __init__(self, ctx: NodeContext) -> None:
        super().__init__(ctx)
        p = {**self.defaults, **ctx.params}
        self.wall_clock = ctx.clock.kind == "wall"
        self.views = bool(p["views"])
        self.queue_max = int(p["queue"])
        self.geometry_period = float(p["geometry_period"])
        self.idle_after = float(p["idle_after"])
        self.providers = load_views(os.environ.get("INHAND_LAUNCH", "")) if self.views else []
        views = [v.geometry_view() for v in self.providers]
        self._geometry_wanted = Subscribed(view.topic for view in views)
        self.server = start_server(str(p["host"]), int(p["port"]), int(p["backlog"]),
                                   f"inhand {ctx.run_id}", self._geometry_wanted)
        self._geometry = [(sdk_channel(view), v)
                          for view, v in zip(views, self.providers, strict=True)]
        self._served: dict[tuple[str, MessageType], _Served] = {}
        self._queue = BoundedQueue(self.queue_max, QUEUE_BYTES)
        self._stop = threading.Event()
        self.dropped = self.encode_errors = 0
        self._reported = self._reported_errors = 0
        self._error = ""   # the newest message not encodable
        self.slow_viewers = SlowViewers()
        self._next_geometry = 0.0
        self._thread = threading.Thread(target=self._run, name="foxglove-live", daemon=True)
        self._thread.start()
        self._subscription: Any = None
        self._last_new = time.monotonic()   # when a (topic, type) was last seen first
        self._listen()
        self.log.info("foxglove: serving ws://%s:%d", p["host"], self.server.port)

    def feed(self, topic: str, mtype: MessageType, record: np.ndarray) -> None:
        """The bus callback: queue a copy (never blocks; drops and counts when full)."""
        served = self._served.get((topic, mtype))
        if served is not None and not served.wanted:
            return
        if not self._queue.has_room(mtype.itemsize):
            self.dropped += 1
            return
        self._queue.offer((topic, mtype, np.array(record, copy=True)), mtype.itemsize)

    def _listen(self) -> None:
        self._subscription = self.ctx.bus.subscribe_all(self.feed)
        self._opened = time.monotonic()

    def step(self, now: int) -> None:
        watched = any(ch.has_sinks() for ch, _ in self._geometry)
        served_all = list(self._served.values())
        for served in served_all:
            served.wanted = any(ch.has_sinks() for ch, _ in served.channels)
            watched = watched or served.wanted
        for served in served_all:
            served.wanted = served.wanted or (served.stateful and watched)
        quiet = time.monotonic() - max(self._last_new, self._opened) > self.idle_after
        if self._subscription is None and watched:
            self._listen()
        elif self._subscription is not None and not watched and quiet:
            self._subscription.close()   # nobody watches: stop receiving the run's records
            self._subscription = None
        if self._geometry_wanted.take() or time.monotonic() >= self._next_geometry:
            self._next_geometry = time.monotonic() + self.geometry_period
            for channel, provider in self._geometry:
                if channel.has_sinks():
                    channel.log(provider.geometry(time.time_ns()), log_time=time.time_ns())
        self._reported = report_new(self, "dropped", self.dropped, self._reported)
        self._reported_errors = report_new(
            self, "view_errors", self.encode_errors, self._reported_errors,
            "foxglove: %d messages not encodable, the newest: %s", self._error)
        report_slow_viewers(self, self.slow_viewers)

    def _run(self) -> None:
        while not self._stop.wait(SEND_PERIOD):   # the queue in bursts (see LiveTap)
            while self._queue:
                topic, mtype, record = self._queue.take()
                try:
                    self._serve(topic, mtype, record)
                except Exception as exc:   # a view's bug or data it does not expect: skip it
                    self.encode_errors += 1
                    self._error = f"{topic}: {type(exc).__name__}: {exc}"

    def _serve(self, topic: str, mtype: MessageType, record: np.ndarray) -> None:
        served = self._served.get((topic, mtype))
        if served is None:
            served = self._served[(topic, mtype)] = _Served(
                [(sdk_channel(s), s) for s in self._specs(topic, mtype)])
            self._last_new = time.monotonic()
        stamp = int(record["header"]["stamp"])
        log_time = stamp if self.wall_clock and stamp > 0 else time.time_ns()
        for channel, spec in served.channels:
            sinks = channel.has_sinks()
            if not (sinks or getattr(spec, "keeps_state", False)):
                continue
            try:
                data = spec.encode(record)
            except Exception as exc:   # a record its view cannot draw (non-finite), a bug
                self.encode_errors += 1
                self._error = f"{spec.topic}: {type(exc).__name__}: {exc}"
                continue
            if sinks:
                channel.log(data, log_time=log_time)

    def _specs(self, topic: str, mtype: MessageType) -> list[Any]:
        specs: list[Any] = [record_channel(topic, mtype)]
        if self.views:
            specs += view_channels(topic, mtype)
            specs += [v for p in self.providers for v in p.channels(topic, mtype)]
        return specs

    def close(self) -> None:
        if self._subscription is not None:
            self._subscription.close()
        self._stop.set()
        self._thread.join(timeout=2.0)
        stop_server(self.server)
        self.log.info("foxglove: stopped (%d dropped, %d not encodable, cpu %.2f s)",
                      self.dropped, self.encode_errors, time.process_time())


def report_new(node: Node, kind: str, total: int, reported: int, warning: str = "",
               *args: Any) -> int:
    """Count in ``node``'s heartbeat (``kind``) the ``total - reported`` new ones, with the
    ``warning`` (its first ``%d`` that number, then ``args``) if any; the new ``reported``."""
    if total > reported:
        node.count(kind, total - reported)
        if warning:
            node.log.warning(warning, total - reported, *args)
    return max(total, reported)


def report_slow_viewers(node: Node, slow: SlowViewers) -> None:
    """Count (``viewer_full``) and log the SDK's new reports of a viewer's full outbox."""
    n = slow.new()
    if n:
        node.count("viewer_full", n)
        node.log.warning("foxglove: a viewer reads too slowly: the server dropped its oldest "
                         "messages (%d report(s); the SDK reports at most every 30 s)", n)


class LiveTap:
    """The recorder's live view (its param ``foxglove``): every message the recorder writes,
    served as written; the cheapest live view, since nothing is received or encoded twice.
    Called on the recorder's writer thread, it only queues a message whose channel some viewer
    subscribes to (at most ``queue`` messages and ``queue_bytes``; then it drops and counts it,
    ``dropped``); a thread of its own hands the queue to the server every ``period`` s, in one
    burst: foxglove-sdk costs
    a wake-up of its threads per send, so a burst costs a fraction of the same messages sent
    one by one (README, Benchmarks). The server keeps ``backlog`` per viewer, dropping the
    oldest. The once-written geometry is sent again in the next burst when a viewer subscribes
    to it, and every ``geometry_period`` s. :meth:`stop` sends what is still queued first."""

    def __init__(self, host: str, port: int, name: str, wall_clock: bool = True,
                 backlog: int = BACKLOG, geometry_period: float = GEOMETRY_PERIOD,
                 period: float = SEND_PERIOD, queue: int = QUEUE,
                 queue_bytes: int = QUEUE_BYTES) -> None:
        self._geometry_wanted = Subscribed(["scene/geometry"])   # (models/foxglove_scene)
        self.server = start_server(host, port, backlog, name, self._geometry_wanted)
        self.url = f"ws://{host}:{self.server.port}"
        self.slow_viewers = SlowViewers()
        self.wall_clock = wall_clock
        self.geometry_period = geometry_period
        self.period = period
        self.dropped = self.errors = 0
        self.error = ""                        # the newest message the server refused
        self._reported = self._reported_errors = 0
        self._channels: dict[int, Any] = {}    # id(spec) -> sdk channel (specs live as long)
        self._specs: list[Any] = []            # keeps the specs alive, so their ids stay theirs
        self._geometry: tuple[Any, bytes] | None = None
        self._next_geometry = 0.0
        self._pending = BoundedQueue(queue, queue_bytes)   # (channel, data, log time)
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="foxglove-tap", daemon=True)
        self._thread.start()

    def __call__(self, spec: Any, log_time: int, data: bytes) -> None:
        channel = self._channels.get(id(spec))
        if channel is None:   # advertised now, on its first message
            channel = self._channels[id(spec)] = sdk_channel(spec)
            self._specs.append(spec)
            if spec.topic in self._geometry_wanted.topics:
                self._geometry = channel, data
        if not channel.has_sinks():
            return
        stamp = log_time if self.wall_clock and log_time > 0 else time.time_ns()
        if not self._pending.offer((channel, data, stamp), len(data)):
            self.dropped += 1

    def _run(self) -> None:
        while not self._stop.wait(self.period):
            self._send()
        self._send()   # what was queued before the stop (the log has it)

    def _send(self) -> None:
        pending = self._pending
        while pending:
            channel, data, log_time = pending.take()
            self._log(channel, data, log_time)
        if self._geometry is not None and (self._geometry_wanted.take()
                                           or time.monotonic() >= self._next_geometry):
            self._next_geometry = time.monotonic() + self.geometry_period
            channel, data = self._geometry     # again, for the viewers that came later
            if channel.has_sinks():
                self._log(channel, data, time.time_ns())

    def _log(self, channel: Any, data: bytes, log_time: int) -> None:
        try:
            channel.log(data, log_time=log_time)
        except Exception as exc:   # the server refusing a message never stops the live view
            self.errors += 1
            self.error = f"{channel.topic()}: {type(exc).__name__}: {exc}"

    def report(self, node: Node) -> None:
        """Count in ``node``'s heartbeat and log what the live view lost since the last call:
        messages the tap dropped (``live_dropped``), refused by the server (``view_errors``),
        the SDK's slow-viewer reports (``viewer_full``)."""
        self._reported = report_new(
            node, "live_dropped", self.dropped, self._reported,
            "foxglove: the live view dropped %d messages (its queue full)")
        self._reported_errors = report_new(
            node, "view_errors", self.errors, self._reported_errors,
            "foxglove: %d messages not served, the newest: %s", self.error)
        report_slow_viewers(node, self.slow_viewers)

    def stop(self) -> None:
        self._stop.set()
        self._thread.join(timeout=STOP_TIMEOUT)
        stop_server(self.server)


class LogServer:
    """A recorded log served to Foxglove: every channel as written (schema and encodings)."""

    def __init__(self, channels: Iterable[Any], host: str = HOST, port: int = PORT,
                 backlog: int = BACKLOG) -> None:
        """``channels``: the log's channels (:class:`inhand.runtime.logread.Channel`)."""
        self.server = start_server(host, port, backlog, "inhand play")
        self._channels: dict[int, Any] = {}
        for ch in channels:
            if ch.schema is None:
                continue
            self._channels[ch.id] = sdk_channel(_LogSpec(ch))

    def log(self, channel_id: int, data: bytes) -> None:
        """Serve one message of the log's channel ``channel_id`` now."""
        channel = self._channels.get(channel_id)
        if channel is not None:
            channel.log(data, log_time=time.time_ns())

    def stop(self) -> None:
        stop_server(self.server)


class _LogSpec:
    """A log channel seen as a ChannelSpec (for :func:`sdk_channel`)."""

    def __init__(self, ch: Any) -> None:
        self.topic, self.metadata = ch.topic, dict(ch.metadata)
        self.schema_name, self.schema_encoding = ch.schema.name, ch.schema.encoding
        self.schema_text, self.message_encoding = ch.schema.data, ch.message_encoding
