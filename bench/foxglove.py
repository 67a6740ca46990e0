"""``inhand bench foxglove``: the CPU the live view adds to the default run.

The default run (``launch/sim_rotate_sphere.yaml``, wall clock, ``--seconds`` long) is run
``--repeats`` times without the live view and as many times with it
(``launch/sim_rotate_sphere_foxglove.yaml``) and a viewer connected that subscribes to every
channel the server advertises (``--viewer all``), or to those of docs/foxglove_layout.json
(``layout``), and reads everything (a thread of this process, so its own CPU is not counted),
or no viewer (``none``). A short run (``WARMUP`` s) comes first and is not counted. The
figures: the CPU time (user + system) of all processes of each run (start-up included), from
``getrusage(RUSAGE_CHILDREN)``, and what the live view adds to it
(the recorder serving what it writes, ``recorder.foxglove``); the messages the viewer
received; the recorder's drops and the nodes' rates and overruns (the run summary). The
run's total varies by several percent from run to run (the planner's work follows the
sphere, whose motion differs with the wall clock's timing), more than the live view costs, so
the figure to read is the recorder process's own CPU time (its log line at the end), the only
process the live view runs in: ``added_recorder_cpu_pct``, its difference with and without,
as a share of the whole run's CPU without. The target: the live view adds at most 5 % and
the recorder drops nothing.
"""

from __future__ import annotations

import argparse
import json
import re
import resource
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

from inhand.core.errors import UserError

PORT = 8765
SUBPROTOCOLS = ["foxglove.websocket.v1", "foxglove.sdk.v1"]
SUMMARY = "runs/sim_rotate_sphere-summary.json"
NODES = ("sim", "planner", "tracker")
WARMUP = 3.0   # s of the uncounted first run


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--seconds", type=float, default=30.0, help="length of each run (s)")
    parser.add_argument("--repeats", type=int, default=2, help="runs with and without")
    parser.add_argument("--port", type=int, default=PORT, help="the live view's port")
    parser.add_argument("--viewer", choices=("all", "layout", "none"), default="all",
                        help="what the viewer subscribes to: every channel, the channels of "
                        "docs/foxglove_layout.json, or no viewer (default all)")


class Viewer(threading.Thread):
    """A Foxglove WebSocket viewer that subscribes to every advertised channel and reads."""

    def __init__(self, port: int, topics: set[str] | None = None) -> None:
        """``topics``: the channels to subscribe to (None: all)."""
        super().__init__(name="viewer", daemon=True)
        self.port, self.topics, self.messages, self.bytes = port, topics, 0, 0
        self.stop = threading.Event()

    def run(self) -> None:
        from websockets.exceptions import ConnectionClosed
        from websockets.sync.client import connect

        while not self.stop.is_set():
            try:
                with connect(f"ws://127.0.0.1:{self.port}", subprotocols=SUBPROTOCOLS) as ws:
                    self._read(ws)
                return
            except (OSError, ConnectionClosed):
                time.sleep(0.2)     # the server is not up yet (or has gone)

    def _read(self, ws) -> None:
        subscribed: set[int] = set()
        while not self.stop.is_set():
            try:
                msg = ws.recv(timeout=0.5)
            except TimeoutError:
                continue
            if isinstance(msg, str):
                op = json.loads(msg)
                if op.get("op") == "advertise":
                    new = [c["id"] for c in op["channels"] if c["id"] not in subscribed
                           and (self.topics is None or c["topic"] in self.topics)]
                    subscribed.update(new)
                    ws.send(json.dumps({"op": "subscribe", "subscriptions": [
                        {"id": cid, "channelId": cid} for cid in new]}))
            elif msg[:1] == b"\x01":    # message data: opcode, subscription, time, payload
                self.messages += 1
                self.bytes += len(msg)


def layout_topics() -> set[str]:
    """The channels docs/foxglove_layout.json shows (its 3D panel's topics, its plots')."""
    path = Path(__file__).resolve().parents[1] / "docs" / "foxglove_layout.json"
    if not path.is_file():
        raise UserError(f"--viewer layout: no {path} (an installed copy has no docs/)")
    panels = json.loads(path.read_text())["configById"]
    topics = {t for panel in panels.values() for t in panel.get("topics", {})}
    topics |= {re.match(r'"([^"]+)"', p["value"]).group(1)
               for panel in panels.values() for p in panel.get("paths", [])}
    return topics | {"scene/geometry", "scene/tf", "scene/object_tf"}


def one_run(launch: str, seconds: float, port: int | None, viewer_kind: str = "all") -> dict:
    """CPU and figures of one run (``port``: the live view's, None: without it)."""
    with tempfile.TemporaryDirectory(prefix="inhand-bench-foxglove-") as tmp:
        cmd = [sys.executable, "-P", "-m", "inhand.commands.cli", "launch", launch,
               "--duration", str(seconds)]
        if port is not None:
            cmd += ["--set", f"recorder.foxglove_port={port}"]
        viewer = None
        if port is not None and viewer_kind != "none":
            viewer = Viewer(port, None if viewer_kind == "all" else layout_topics())
        before = resource.getrusage(resource.RUSAGE_CHILDREN)
        proc = subprocess.Popen(cmd, cwd=tmp, stdout=subprocess.DEVNULL,
                                stderr=subprocess.PIPE, text=True)
        if viewer is not None:
            viewer.start()
        _, err = proc.communicate()
        after = resource.getrusage(resource.RUSAGE_CHILDREN)
        if viewer is not None:
            viewer.stop.set()
            viewer.join(timeout=5)
        if proc.returncode != 0:
            raise UserError(f"bench foxglove: {launch} failed: {err.strip()[-300:]}")
        if not (Path(tmp) / SUMMARY).is_file():   # a run cut short (a start-up past --seconds)
            raise UserError(f"bench foxglove: {launch} wrote no summary: {err.strip()[-300:]}")
        summary = json.loads((Path(tmp) / SUMMARY).read_text())
        dropped = re.search(r"'dropped': (\d+)", err)
        recorder_cpu = re.search(r"recorded .*, cpu ([\d.]+) s", err)
        if recorder_cpu is None:   # the recorder did not close (killed), or its line changed
            raise UserError(f"bench foxglove: {launch}: no recorder line 'recorded ..., cpu "
                            f"N s' in the run's output: {err.strip()[-300:]}")
    out = {"cpu_s": (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime),
           "recorder_cpu_s": float(recorder_cpu.group(1)),
           "recorder_dropped": int(dropped.group(1)) if dropped else -1}
    for node in NODES:
        out[f"{node}_rate"] = summary["nodes"][node]["rate"]
        out[f"{node}_overruns"] = summary["nodes"][node]["overruns"]
    if port is not None:
        out["viewer_messages"] = viewer.messages if viewer is not None else 0
    return out


def run(args: argparse.Namespace) -> dict:
    try:
        __import__("websockets")
        __import__("foxglove")
    except ImportError as exc:
        raise UserError(f"bench foxglove needs {exc.name}: pip install 'inhand[test]'") from None
    # a short run first, not counted: the first run of a fresh install compiles and caches
    # (numba, bytecode), which made the first measured run cost several times the others
    one_run("sim_rotate_sphere", WARMUP, None)
    without, with_ = [], []
    for _ in range(max(1, args.repeats)):
        without.append(one_run("sim_rotate_sphere", args.seconds, None))
        with_.append(one_run("sim_rotate_sphere_foxglove", args.seconds, args.port,
                             args.viewer))
    base = sum(r["cpu_s"] for r in without) / len(without)
    live = sum(r["cpu_s"] for r in with_) / len(with_)
    recorder_base = sum(r["recorder_cpu_s"] for r in without) / len(without)
    recorder_live = sum(r["recorder_cpu_s"] for r in with_) / len(with_)
    figures: dict = {"seconds": args.seconds, "repeats": len(without), "viewer": args.viewer,
                     "cpu_without_s": base, "cpu_with_s": live,
                     "added_cpu_pct": 100.0 * (live - base) / base,
                     "recorder_cpu_without_s": recorder_base, "recorder_cpu_with_s": recorder_live,
                     "added_recorder_cpu_pct": 100.0 * (recorder_live - recorder_base) / base,
                     "viewer_messages": min(r["viewer_messages"] for r in with_),
                     "recorder_dropped": max(r["recorder_dropped"] for r in without + with_)}
    figures["cpu_without_runs_s"] = ", ".join(f"{r['cpu_s']:.1f}" for r in without)
    figures["cpu_with_runs_s"] = ", ".join(f"{r['cpu_s']:.1f}" for r in with_)
    figures["recorder_cpu_without_runs_s"] = ", ".join(f"{r['recorder_cpu_s']:.2f}"
                                                       for r in without)
    figures["recorder_cpu_with_runs_s"] = ", ".join(f"{r['recorder_cpu_s']:.2f}" for r in with_)
    for node_name in NODES:
        figures[f"{node_name}_rate_without"] = min(r[f"{node_name}_rate"] for r in without)
        figures[f"{node_name}_rate_with"] = min(r[f"{node_name}_rate"] for r in with_)
        figures[f"{node_name}_overruns_with"] = max(r[f"{node_name}_overruns"] for r in with_)
    return figures
