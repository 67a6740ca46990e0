"""The live view (runtime/foxglove_live.py): a WebSocket client written here, speaking
Foxglove's protocol (subprotocol negotiation, advertise, subscribe, binary message data),
watches a live run (served by its recorder, or by the ``foxglove`` node); a client that never
reads does not slow the run; ``inhand play LOG --foxglove`` serves a log the same way."""

from __future__ import annotations

import json
import logging
import signal
import socket
import struct
import subprocess
import threading
import time

import pytest
from foxglove_check import check_json

from inhand.runtime.logread import open_log

websockets = pytest.importorskip("websockets.sync.client",
                                 reason="websockets (test extra) is not installed")
pytest.importorskip("foxglove", reason="foxglove-sdk (test extra) is not installed")

# foxglove-sdk >= 0.15 names the protocol foxglove.sdk.v1 (the same messages as the older
# foxglove.websocket.v1, which desktop Foxglove still offers too): offer both, as Foxglove does
SUBPROTOCOLS = ["foxglove.websocket.v1", "foxglove.sdk.v1"]
MESSAGE_DATA = 0x01            # binary opcode: u32 subscription id, u64 log time, payload
RATE = 60.0                    # Hz, the simulation's joint states


def free_tcp_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class Client:
    """A minimal Foxglove WebSocket client."""

    def __init__(self, port: int, timeout: float = 60.0, **options) -> None:
        deadline = time.monotonic() + timeout
        while True:
            try:
                self.ws = websockets.connect(f"ws://127.0.0.1:{port}", subprotocols=SUBPROTOCOLS,
                                             open_timeout=5, close_timeout=1,
                                             **options).__enter__()
                break
            except OSError:
                assert time.monotonic() < deadline, f"no server on port {port}"
                time.sleep(0.2)
        self.channels: dict[str, dict] = {}
        self.server_info: dict | None = None

    def handle_text(self, text: str) -> None:
        msg = json.loads(text)
        if msg["op"] == "serverInfo":
            self.server_info = msg
        elif msg["op"] == "advertise":
            self.channels.update({c["topic"]: c for c in msg["channels"]})

    def wait_for(self, topics: list[str], timeout: float = 60.0) -> None:
        deadline = time.monotonic() + timeout
        while not set(topics) <= set(self.channels):
            missing = set(topics) - set(self.channels)
            assert time.monotonic() < deadline, f"not advertised: {missing}"
            msg = self.ws.recv(timeout=deadline - time.monotonic())
            if isinstance(msg, str):
                self.handle_text(msg)

    def subscribe(self, topics: list[str]) -> dict[int, str]:
        subs = {i: t for i, t in enumerate(topics)}
        self.ws.send(json.dumps({"op": "subscribe", "subscriptions": [
            {"id": i, "channelId": self.channels[t]["id"]} for i, t in subs.items()]}))
        return subs

    def collect(self, subs: dict[int, str], seconds: float) -> dict[str, list[tuple[int, bytes]]]:
        got: dict[str, list[tuple[int, bytes]]] = {t: [] for t in subs.values()}
        deadline = time.monotonic() + seconds
        while time.monotonic() < deadline:
            try:
                msg = self.ws.recv(timeout=max(0.01, deadline - time.monotonic()))
            except TimeoutError:
                break
            if isinstance(msg, str):
                self.handle_text(msg)
            elif msg[0] == MESSAGE_DATA:
                sid, log_time = struct.unpack_from("<IQ", msg, 1)
                got[subs[sid]].append((log_time, msg[13:]))
        return got


@pytest.fixture
def clients():
    """Opens :class:`Client`s; closes them after the test (their keep-alive threads would
    otherwise outlive it and log the server's absence into later tests)."""
    opened: list[Client] = []

    def connect(port: int, **options) -> Client:
        opened.append(Client(port, **options))
        return opened[-1]

    yield connect
    for client in opened:
        client.ws.close()


def _launch(tmp_path, port: int, duration: float, server: str) -> str:
    """A simulation and a recorder; the live view: the recorder's (``server`` "recorder") or
    the ``foxglove`` node ("node")."""
    node = f"""
  foxglove:
    class: inhand.runtime.foxglove_live:FoxgloveNode
    rate: 4
    params: {{port: {port}, backlog: 64}}""" if server == "node" else ""
    live = f", foxglove: true, foxglove_port: {port}" if server == "recorder" else ""
    path = tmp_path / "live.yaml"
    path.write_text(f"""
name: live
clock: wall
duration: {duration}
nodes:
  sim: {{driver: mujoco, rate: {RATE}, role: actuator, params: {{scene: rotate_sphere}}}}{node}
  recorder:
    class: inhand.runtime.recorder:RecorderNode
    rate: 2
    params: {{path: {tmp_path / 'live.mcap'}{live}}}
""")
    return str(path)


@pytest.mark.slow
@pytest.mark.parametrize("server", ["recorder", "node"])
def test_a_foxglove_client_watches_a_live_run(tmp_path, inhand_cmd, server, clients) -> None:
    port = free_tcp_port()
    # a long run, stopped (Ctrl-C) once the stalled viewer's drops were reported: how long the
    # server's socket buffers take to fill before its outbox drops depends on the machine's load
    proc = subprocess.Popen([*inhand_cmd, "launch", _launch(tmp_path, port, 90, server)],
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True,
                            cwd=tmp_path)
    lines: list[str] = []
    drain = threading.Thread(target=lambda: lines.extend(proc.stderr), daemon=True)
    drain.start()
    try:
        fast = clients(port)
        assert fast.ws.subprotocol in SUBPROTOCOLS
        watched = ["scene/tf", "joint_state/joints", "joint_state", "scene/geometry"]
        fast.wait_for(watched)
        assert fast.server_info is not None
        # a viewer that subscribes to everything and never reads: a 4 KB receive buffer (set
        # before connecting, so the window stays small) fills at once, then the server's
        # outbox of the viewer
        sock = socket.socket()
        sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4096)
        sock.connect(("127.0.0.1", port))
        slow = clients(port, max_queue=1, sock=sock)
        slow.wait_for(watched)
        slow.subscribe(sorted(slow.channels))
        subs = fast.subscribe(watched)
        got = fast.collect(subs, 4.0)
        deadline = time.monotonic() + 60
        while not any("a viewer reads too slowly" in line for line in lines):
            if proc.poll() is not None or time.monotonic() > deadline:
                break
            fast.collect(subs, 0.5)          # the fast viewer keeps reading meanwhile
    finally:
        if proc.poll() is None:
            proc.send_signal(signal.SIGINT)
        proc.wait(timeout=120)
        drain.join(10)
    err = "".join(lines)
    assert proc.returncode == 0, err[-2000:]
    assert "a viewer reads too slowly" in err, "the stalled viewer's drops were not reported"
    for topic in ("scene/tf", "joint_state/joints", "joint_state"):
        times = [t for t, _ in got[topic]]
        span = (times[-1] - times[0]) * 1e-9
        assert (len(times) - 1) / span == pytest.approx(RATE, rel=0.15), topic
    channel = fast.channels["scene/tf"]
    assert (channel["encoding"], channel["schemaEncoding"]) == ("json", "jsonschema")
    for topic in ("scene/tf", "joint_state/joints", "scene/geometry"):
        ch = fast.channels[topic]
        payloads = [p for _, p in got[topic]]
        for payload in payloads[::max(1, len(payloads) // 10)]:   # every message: the log's
            check_json(ch["schemaName"], ch["schema"], payload)      # test (jsonschema is slow)
    assert got["scene/geometry"], "the geometry is sent again for viewers that come later"
    frames = {t["child_frame_id"] for t in json.loads(got["scene/tf"][0][1])["transforms"]}
    assert {"palm", "ff_distal", "th_distal"} <= frames
    # the run was not slowed: the simulation kept its rate, the recorder dropped nothing
    reader = open_log(tmp_path / "live.mcap")
    _, status, _ = reader.decode("status/sim")
    assert status[-1]["rate"] == pytest.approx(RATE, rel=0.03)
    assert reader.metadata["recorder"]["dropped"] == "0"
    counts = {t: sum(c.count for c in chans) for t, chans in reader.topics().items()}
    assert counts["scene/tf"] == counts["joint_state"] > 4 * RATE


@pytest.mark.slow
def test_play_serves_a_log_to_foxglove(tmp_path, inhand_cmd, clients) -> None:
    from inhand.core import messages
    from inhand.models import load_scene
    from inhand.models.foxglove_scene import SceneViews
    from inhand.runtime.recorder import McapRecorder

    scene = load_scene("rotate_sphere")
    log = tmp_path / "short.mcap"
    rec = McapRecorder(log, providers=[SceneViews(scene)])
    js_type = messages.joint_state(scene.nq_a)
    for k in range(30):
        js = js_type.zeros()
        js["header"]["stamp"], js["header"]["seq"] = 1_000_000_000 + k * 10_000_000, k + 1
        js["q"] = scene.x_init()[scene.nq_u:]
        rec.feed("joint_state", js_type, js)
    rec.close()
    port = free_tcp_port()
    proc = subprocess.Popen([*inhand_cmd, "play", str(log), "--foxglove", "--foxglove-port",
                             str(port), "--loop"], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)
    try:
        client = clients(port)
        client.wait_for(["scene/tf", "scene/geometry", "joint_state"])
        subs = client.subscribe(["scene/tf", "scene/geometry"])
        got = client.collect(subs, 1.0)
    finally:
        proc.terminate()
        proc.communicate(timeout=30)
    assert len(got["scene/tf"]) >= 30      # a loop of 0.3 s played more than once
    ch = client.channels["scene/tf"]
    for _, payload in got["scene/tf"]:
        check_json(ch["schemaName"], ch["schema"], payload)


def test_a_viewer_that_stops_reading_is_reported(clients) -> None:
    """foxglove-sdk drops a slow viewer's oldest messages without a count; its report of the
    full outbox is counted (the heartbeat's viewer_full), and the tap never blocks."""
    from inhand.core import messages
    from inhand.runtime.foxglove_live import LiveTap, SlowViewers
    from inhand.runtime.mcap_codec import record_channel

    mtype = messages.define("big", [("data", "u1", (100_000,))])
    spec = record_channel("big", mtype)
    tap = LiveTap("127.0.0.1", free_tcp_port(), "test", backlog=4)
    slow_viewers = SlowViewers()
    try:
        client = clients(tap.server.port, max_queue=1)    # reads one message, then no more
        tap(spec, 1, spec.encode(mtype.zeros()))           # advertised once first logged
        client.wait_for(["big"])
        client.subscribe(["big"])
        data = spec.encode(mtype.zeros())
        deadline = time.monotonic() + 20
        while not slow_viewers.new() and time.monotonic() < deadline:
            for k in range(200):
                tap(spec, 2 + k, data)
            time.sleep(0.05)   # the SDK's log reaches Python's logging on its own thread
        assert time.monotonic() < deadline, "the full outbox was never reported"
    finally:
        tap.stop()


def test_the_tap_queues_what_a_viewer_watches_and_drops_past_its_queue(clients, caplog) -> None:
    """The recorder's tap never blocks: it queues a watched channel's messages for its sender
    thread (here: never due) and drops and counts those past ``queue``, in the recorder's
    heartbeat (``live_dropped``); an unwatched channel's messages are not queued."""
    from inhand.core import messages
    from inhand.runtime.clock import make_clock
    from inhand.runtime.foxglove_live import LiveTap
    from inhand.runtime.mcap_codec import record_channel
    from inhand.runtime.node import Node, NodeContext

    mtype = messages.define("small", [("data", "f8", (4,))])
    watched, unwatched = record_channel("watched", mtype), record_channel("unwatched", mtype)
    data = watched.encode(mtype.zeros())
    tap = LiveTap("127.0.0.1", free_tcp_port(), "test", period=3600.0, queue=10)
    try:
        client = clients(tap.server.port)
        tap(watched, 1, data)
        tap(unwatched, 1, data)
        client.wait_for(["watched", "unwatched"])
        client.subscribe(["watched"])
        deadline = time.monotonic() + 20
        while not tap._channels[id(watched)].has_sinks():
            assert time.monotonic() < deadline, "the subscription never reached the server"
            time.sleep(0.02)
        for k in range(25):
            tap(watched, 2 + k, data)
            tap(unwatched, 2 + k, data)
        assert tap.dropped == 15
        recorder = Node(NodeContext(name="recorder", run_id="t", params={}, bus=None,
                                    clock=make_clock("wall"), log=logging.getLogger("test.tap")))
        with caplog.at_level(logging.WARNING, logger="test.tap"):
            tap.report(recorder)
            tap.report(recorder)            # counted once
        assert recorder.counters["live_dropped"] == 15
        assert "the live view dropped 15 messages" in caplog.text
    finally:
        tap.stop()


def _watched_tap(clients, topic: str, **options):
    """A LiveTap serving ``topic`` and a viewer subscribed to it (the server knows it)."""
    from inhand.core import messages
    from inhand.runtime.foxglove_live import LiveTap
    from inhand.runtime.mcap_codec import record_channel

    mtype = messages.define("small", [("data", "f8", (4,))])
    spec = record_channel(topic, mtype)
    record = mtype.zeros()
    record["data"] = [1.0, 2.0, 3.0, 4.0]
    data = spec.encode(record)
    tap = LiveTap("127.0.0.1", free_tcp_port(), "test", **options)
    client = clients(tap.server.port)
    tap(spec, 1, data)                                 # advertised once first logged
    client.wait_for([topic])
    subs = client.subscribe([topic])
    deadline = time.monotonic() + 20
    while not tap._channels[id(spec)].has_sinks():
        assert time.monotonic() < deadline, "the subscription never reached the server"
        time.sleep(0.02)
    return tap, spec, data, client, subs


def test_the_tap_sends_what_it_queued_at_its_stop_with_the_records_times(clients) -> None:
    """Messages still queued when the recorder stops reach the viewer (the log has them),
    each stamped with its record's time."""
    tap, spec, data, client, _ = _watched_tap(clients, "watched", period=3600.0)
    try:
        for k in range(5):
            tap(spec, 1_000 + k, data)
    finally:
        tap.stop()
    from websockets.exceptions import ConnectionClosed

    got = []
    with pytest.raises(ConnectionClosed):   # the server closes the connection when it stops
        while True:                          # after the messages it was handed
            msg = client.ws.recv(timeout=20)
            if isinstance(msg, bytes) and msg[0] == MESSAGE_DATA:
                got.append((struct.unpack_from("<Q", msg, 5)[0], msg[13:]))
    assert got == [(1_000 + k, data) for k in range(5)]


def test_the_tap_queue_is_bounded_in_bytes_too(clients) -> None:
    """Large messages (camera images) fill the tap's byte bound before its count bound."""
    tap, spec, data, _client, _ = _watched_tap(clients, "watched", period=3600.0,
                                               queue_bytes=200)
    try:
        fit = 200 // len(data)
        assert 0 < fit < 10, len(data)            # the bound is the bytes, not the count
        for k in range(10):
            tap(spec, 2 + k, data)
        assert tap.dropped == 10 - fit
    finally:
        tap.stop()


def test_a_message_the_server_refuses_is_counted_and_the_tap_keeps_sending(clients) -> None:
    tap, spec, data, client, subs = _watched_tap(clients, "watched")
    try:
        tap(spec, 5, {})            # not bytes: foxglove-sdk's log raises TypeError
        tap(spec, 6, data)
        deadline = time.monotonic() + 20
        got: list = []
        while not got and time.monotonic() < deadline:
            got += client.collect(subs, 0.5)["watched"]
        assert got == [(6, data)]
        assert tap.errors == 1 and "watched: TypeError" in tap.error
        assert tap._thread.is_alive()
    finally:
        tap.stop()


def test_a_viewer_that_subscribes_later_gets_the_geometry_at_once(clients) -> None:
    """The geometry, written once, is sent again when a viewer subscribes to it (here its
    periodic re-send is never due after the first)."""
    tap, _, data, first, subs = _watched_tap(clients, "scene/geometry",
                                             geometry_period=3600.0)
    try:
        for viewer in (first, clients(tap.server.port)):   # the second comes mid-run
            if viewer is not first:
                viewer.wait_for(["scene/geometry"])
                subs = viewer.subscribe(["scene/geometry"])
            deadline = time.monotonic() + 20
            got: list = []
            while not got and time.monotonic() < deadline:
                got += viewer.collect(subs, 0.5)["scene/geometry"]
            assert got and got[0][1] == data, "the geometry never reached the viewer"
    finally:
        tap.stop()
