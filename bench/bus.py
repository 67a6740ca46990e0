"""`inhand bench bus`: this bus against plain zenoh-python, side by side, between two processes.

For each transport, the bench (the publisher) starts one subscriber process, then per payload
size (1 KB, 64 KB, 1 MB, 8 MB) measures

* one-way latency, p50/p99 [us]: from the publish call (a time.monotonic_ns() stamp in the
  record, taken after the payload is filled) to the subscriber holding a numpy view of it (same
  host, so both clocks are CLOCK_MONOTONIC). Closed loop: the next sample goes 1 ms after the
  subscriber acknowledged the last one (on a pipe, after its clock stopped), so no transport is
  measured with a queue in front of it; the first size starts after a 2 s warm-up;
* messages per second the subscriber receives (holds a view of) while the publisher publishes
  back to back (this bus hands out the latest record: the subscriber's own loop is the limit).

Transports: ``inhand`` (this bus, shared memory, the subscriber sleeping on its doorbell: the
event wake-up), ``inhand_spin`` (the same with ``Bus(spin=True)``: the subscriber busy-polls
its doorbell, as a node with ``realtime: spin``), ``inhand_net`` (this bus with shm=False: the
network fallback), all set up as a supervised run's (the hub on the unix socket of a private
run directory, every session authenticated with the run's secret, handed to the subscriber
process in its environment; docs/security.md), ``zenoh_tcp`` (plain zenoh-python peers over
TCP: bytes, subscriber callback in zenoh's thread), ``zenoh_shm`` (zenoh-python's SHM provider;
the subscriber copies the buffer to get numpy data), and ``iceoryx2`` (its Python binding, the
``bench`` extra: a loaned sample filled in place and sent, then an event notification; the
subscriber blocks in its event listener's wait, then takes the newest sample as a numpy view;
skipped with the reason printed when it is not installed).

``--load``: afterwards, the ``inhand`` and ``iceoryx2`` hops again at every size while the
default launch file (``inhand launch``: its five node processes and the supervisor, busy on
this machine's cores) runs beside them; figures ``<transport>_load_<size>_p50_us`` /
``_p99_us``. The 30 Hz node jitter figures of :mod:`inhand.bench.node` are merged in when that
module is present. Not with ``--hosts``.

``--hosts`` (root): the hop between two hosts instead, over a veth pair between two network
namespaces (:mod:`inhand.runtime.netns`), default sizes 1 KB and 1 MB: ``inhand_hosts`` (a
run's hub, authenticated and with the link settings of ``hosts:``, publishing to a subscriber
in another host's hub, which is how records cross between the supervisor's and an agent's
hubs) beside ``zenoh_hosts`` (plain zenoh-python peers over TCP on the same link, the sample
timed in zenoh's callback thread) and ``zenoh_hosts_recv`` (the same peers, the subscriber's
default FIFO channel read by the consuming thread with ``recv()``, as a node's own loop would
take a sample: one hand-over between threads, as this bus's network path has), one after the
other in the same run. Both namespaces share the kernel, so CLOCK_MONOTONIC stamps still
compare.
"""

from __future__ import annotations

import argparse
import contextlib
import ctypes
import gc
import json
import os
import queue
import re
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Iterator
from typing import Any

import numpy as np

from inhand.core.errors import UserError

SIZES = {"1kb": 1 << 10, "64kb": 64 << 10, "1mb": 1 << 20, "8mb": 8 << 20}
TRANSPORTS = ("inhand", "inhand_spin", "inhand_net", "zenoh_tcp", "zenoh_shm", "iceoryx2")
LOADED = ("inhand", "iceoryx2")  # the transports measured again under --load
HOST_TRANSPORTS = ("inhand_hosts", "zenoh_hosts", "zenoh_hosts_recv")
HOST_SIZES = "1kb,1mb"
_HOSTS_PORT = 7449
_SECRET_ENV = "INHAND_BENCH_SECRET"     # the hosts' secret, handed to the other side
_HEAD = 24                      # stamp i8, seq i8, phase i8 at the start of a zenoh payload
_WARM, _LAT, _THR, _END = 0, 1, 2, 3
_STARTUP = 30.0                 # s: longest wait for a child to get ready
_WARM_FIRST = 2.0               # s: warm-up before the first size (start-up transients of the
                                #    new session show as ms outliers for about 2 s)
_PACE = 0.001                   # s: idle time between latency samples
_ACK_TIMEOUT = 0.5              # s: a sample the subscriber skipped is not acknowledged
_ACK = "a\n"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--samples", type=int, default=300,
                        help="latency samples per payload size (default 300; slow transports "
                             "stop after 1.5 s with at least 20)")
    parser.add_argument("--quick", action="store_true",
                        help="60 samples per size and no jitter run (a few seconds)")
    parser.add_argument("--transports", default=",".join(TRANSPORTS),
                        help=f"comma-separated subset of {','.join(TRANSPORTS)}")
    parser.add_argument("--sizes", default=None,
                        help=f"comma-separated subset of {','.join(SIZES)} (default: all; "
                             f"with --hosts {HOST_SIZES})")
    parser.add_argument("--hosts", action="store_true",
                        help="the hop between two hosts: two network namespaces joined by a "
                             "veth pair (root), inhand against plain zenoh")
    parser.add_argument("--jitter-seconds", type=float, default=5.0,
                        help="duration of the 30 Hz node jitter run (0: skip)")
    parser.add_argument("--load", action="store_true",
                        help="also measure the inhand and iceoryx2 hops while the default "
                             "launch file runs beside them")


def run(args: argparse.Namespace) -> dict:
    samples = 60 if args.quick else int(args.samples)
    if samples < 10:
        raise UserError("--samples must be at least 10")
    if args.hosts and args.load:      # --hosts measures the link alone, never under the run
        raise UserError("--hosts and --load are separate runs: the hop between hosts is "
                        "measured without the default run beside it")
    default_sizes = HOST_SIZES if args.hosts else ",".join(SIZES)
    sizes = {k: SIZES[k] for k in _choose(args.sizes or default_sizes, tuple(SIZES), "size")}
    figures: dict[str, Any] = {"samples": samples, "load_avg_1m": round(os.getloadavg()[0], 2)}
    budget, burst = (0.5, 0.1) if args.quick else (1.5, 0.25)
    if args.hosts:
        return figures | _bench_hosts(sizes, samples, budget, burst)
    transports = _choose(args.transports, TRANSPORTS, "transport")
    try:
        import iceoryx2  # noqa: F401
        figures["iceoryx2_installed"] = 1
    except ImportError:
        figures["iceoryx2_installed"] = 0
        if "iceoryx2" in transports:
            print("bench bus: iceoryx2's Python binding is not installed (pip install -e "
                  "'.[bench]'): skipped", file=sys.stderr)
            transports.remove("iceoryx2")
    for transport in transports:
        figures.update(_bench_transport(transport, sizes, samples, budget, burst))
    if args.load:
        with _default_run() as info:
            figures["load_avg_1m_loaded"] = round(os.getloadavg()[0], 2)
            for transport in (t for t in LOADED if t in transports):
                loaded = _bench_transport(transport, sizes, samples, budget, burst)
                figures.update({k.replace(f"{transport}_", f"{transport}_load_", 1): v
                                for k, v in loaded.items()})
            figures["load_run_alive"] = int(info.poll() is None)
    figures.update(_ratios(figures, sizes))
    if not args.quick and args.jitter_seconds > 0:
        figures.update(_jitter(args.jitter_seconds))
    return figures


def _ratios(f: dict, sizes: dict[str, int]) -> dict:
    """The targets' comparisons: inhand p50 against the others' (> 1: inhand is faster), and
    8 MB against 1 KB."""
    out = {}
    for name in sizes:
        for ours, other in (("inhand", "zenoh_tcp"), ("inhand", "zenoh_shm"),
                            ("inhand", "iceoryx2"), ("inhand_spin", "iceoryx2"),
                            ("inhand_load", "iceoryx2_load")):
            mine, theirs = f.get(f"{ours}_{name}_p50_us"), f.get(f"{other}_{name}_p50_us")
            if mine and theirs:
                out[f"speedup_{ours}_vs_{other}_{name}_p50_x"] = round(theirs / mine, 2)
    for t in ("inhand", "inhand_spin", "iceoryx2"):
        if f.get(f"{t}_8mb_p50_us") and f.get(f"{t}_1kb_p50_us"):
            out[f"{t}_8mb_over_1kb_p50_x"] = round(f[f"{t}_8mb_p50_us"] / f[f"{t}_1kb_p50_us"], 2)
    return out


def _bench_hosts(sizes: dict[str, int], samples: int, budget: float, burst: float) -> dict:
    """``--hosts``: each of HOST_TRANSPORTS measured from namespace b (the publisher) to
    namespace a (the subscriber) over one veth pair; the ratios inhand / zenoh per size."""
    import secrets

    from inhand.runtime import netns

    reason = netns.unavailable()
    if reason is not None:
        raise UserError(f"bench bus --hosts: {reason}")
    out: dict[str, Any] = {}
    with netns.veth_pair() as pair:
        for transport in HOST_TRANSPORTS:
            cfg = {"role": "hosts", "transport": transport, "sizes": sizes, "samples": samples,
                   "budget": budget, "burst": burst, "ns_sub": pair.a,
                   "endpoint": (f"tcp/{pair.addr_a}:{_HOSTS_PORT}" if transport == "inhand_hosts"
                                else f"tcp/{pair.addr_b}:{_HOSTS_PORT}")}
            env = os.environ | {_SECRET_ENV: secrets.token_urlsafe(32), "INHAND_HOST_ID": "hostb"}
            done = subprocess.run(pair.run(pair.b, [sys.executable, "-P", "-m", "inhand.bench.bus",
                                                    json.dumps(cfg)]),
                                  capture_output=True, text=True, env=env, timeout=600)
            if done.returncode != 0:
                why = (done.stderr.strip().splitlines() or [f"exit {done.returncode}"])[-1]
                raise UserError(f"bench bus --hosts: {transport} failed: {why}")
            out |= json.loads(done.stdout.strip().splitlines()[-1])
    for name in sizes:
        for q in ("p50", "p99"):
            ours = out.get(f"inhand_hosts_{name}_{q}_us")
            for peer, suffix in (("zenoh_hosts", ""), ("zenoh_hosts_recv", "_recv")):
                theirs = out.get(f"{peer}_{name}_{q}_us")
                if ours and theirs:
                    out[f"hosts_{name}_{q}_inhand_over_zenoh{suffix}_x"] = round(ours / theirs, 2)
    return out


@contextlib.contextmanager
def _default_run(seconds: float = 600.0) -> Iterator[subprocess.Popen]:
    """The default launch file running (until the block ends, at most ``seconds``), its
    output discarded; yielded once its nodes run (its first status line)."""
    proc = subprocess.Popen([sys.executable, "-P", "-m", "inhand.commands.cli", "launch",
                             "--duration", str(seconds)], stdout=subprocess.DEVNULL,
                            stderr=subprocess.PIPE, text=True)
    try:
        deadline = time.monotonic() + 600.0          # a fresh checkout compiles kernels first
        for line in proc.stderr:      # a status line: "... | tracker 29.9Hz late99 ..."
            if re.search(r"\| tracker [1-9][0-9.]*Hz", line) or time.monotonic() > deadline:
                break
        if proc.poll() is not None:
            raise UserError(f"bench bus --load: the default run stopped (exit {proc.poll()})")
        threading.Thread(target=proc.stderr.read, daemon=True).start()   # keep it unblocked
        time.sleep(2.0)                              # past its start-up transients
        yield proc
    finally:
        if proc.poll() is None:
            proc.send_signal(signal.SIGINT)
            try:
                proc.wait(30)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait(10)


def _choose(text: str, valid: tuple[str, ...], what: str) -> list[str]:
    chosen = [t.strip() for t in text.split(",") if t.strip()]
    bad = [t for t in chosen if t not in valid]
    if bad or not chosen:
        raise UserError(f"unknown {what} {', '.join(bad) or '(none)'}; valid: {', '.join(valid)}")
    return chosen


def _jitter(seconds: float) -> dict:
    try:
        from inhand.bench.node import run_jitter
    except ImportError:
        print("bench bus: inhand.bench.node is missing: no jitter figures",
              file=sys.stderr)
        return {}
    return {f"node30hz_{k}": v for k, v in run_jitter(seconds=seconds).items()}


# --- the publisher side (this process) ------------------------------------------------------

def _bench_transport(transport: str, sizes: dict[str, int], samples: int, budget: float,
                     burst: float) -> dict:
    """Figures of one transport: per size up to ``samples`` latency samples within ``budget``
    seconds (at least 20), then ``burst`` seconds of back-to-back publishing."""
    from inhand.runtime.access import BusAccess

    access = BusAccess.create() if transport.startswith("inhand") else None
    try:
        return _measure(transport, sizes, samples, budget, burst, access)
    finally:
        if access is not None:
            access.remove()


def _measure(transport: str, sizes: dict[str, int], samples: int, budget: float, burst: float,
             access: Any, endpoint: str | None = None, prefix: tuple[str, ...] = (),
             env: dict | None = None) -> dict:
    """:func:`_bench_transport` with the run's access (None: not an inhand transport); the
    subscriber at ``endpoint`` (default: the publisher's), started with ``prefix`` (another
    namespace) and ``env`` added to its environment."""
    from inhand.runtime.bus import free_endpoint

    if endpoint is None:
        endpoint = access.endpoint if access is not None else free_endpoint()
    run_id = f"bench{os.getpid()}{transport.replace('_', '')}"
    cfg = {"transport": transport, "endpoint": endpoint, "run_id": run_id, "sizes": sizes}
    side = _Side(transport, endpoint, run_id, access)
    child = subprocess.Popen([*prefix, sys.executable, "-P", "-m", "inhand.bench.bus",
                              json.dumps(cfg)], stdout=subprocess.PIPE, text=True,
                             env=os.environ | (env or {}) |
                             (access.environ() if access is not None and not prefix else {}))
    lines = _Lines(child)
    out: dict[str, Any] = {}
    first = True
    try:
        for name, size in sizes.items():
            lines.expect("ready")
            pub = side.publisher(f"bench/{name}", size)
            warm_until = time.monotonic() + (_WARM_FIRST if first else 0.05)
            first = False
            while time.monotonic() < warm_until:   # start-up work, page faults, mappings
                pub.send(_WARM)
                time.sleep(_PACE)
            # closed loop: the next sample goes once the subscriber acknowledged this one (or
            # missed it), so no transport is measured with a queue in front of it
            sent, stop = 0, time.monotonic() + budget
            while sent < samples and (sent < 20 or time.monotonic() < stop):
                pub.send(_LAT)
                sent += 1
                lines.ack(_ACK_TIMEOUT)
                time.sleep(_PACE)
            time.sleep(0.05)
            end, burst_sent = time.monotonic() + burst, 0
            while burst_sent < 10 or time.monotonic() < end:        # back to back
                pub.send(_THR)
                burst_sent += 1
            while not lines.waiting(0.05):     # until the subscriber reports
                pub.send(_END)
            res = lines.expect("lat_us")
            pub.close()
            lat = np.asarray(res["lat_us"], dtype=float)
            key = f"{transport}_{name}"
            if lat.size:
                out[f"{key}_p50_us"] = round(float(np.percentile(lat, 50)), 1)
                out[f"{key}_p99_us"] = round(float(np.percentile(lat, 99)), 1)
            span = (res["thr_last_ns"] - res["thr_first_ns"]) / 1e9
            if span > 0 and res["thr_count"] > 1:
                out[f"{key}_msgs_per_s"] = round((res["thr_count"] - 1) / span, 1)
            out[f"{key}_received_pct"] = round(100.0 * lat.size / sent, 1)
    finally:
        side.close()
        if child.poll() is None:
            child.kill()
        child.wait(10)
        child.stdout.close()
    return out


class _Lines:
    """The JSON lines a child prints, read by a thread (no select on a buffered pipe)."""

    def __init__(self, child: subprocess.Popen) -> None:
        self.child = child
        self.queue: queue.Queue[str] = queue.Queue()
        self.acks: queue.Queue[str] = queue.Queue()
        threading.Thread(target=self._read, daemon=True).start()

    def _read(self) -> None:
        for line in self.child.stdout:
            (self.acks if line == _ACK else self.queue).put(line)
        self.queue.put("")

    def ack(self, timeout: float) -> bool:
        """Wait for the subscriber to acknowledge a latency sample."""
        try:
            self.acks.get(timeout=timeout)
        except queue.Empty:
            return False
        return True

    def waiting(self, timeout: float) -> bool:
        """Whether a line is there (waiting up to ``timeout`` s for one)."""
        deadline = time.monotonic() + timeout
        while self.queue.empty() and time.monotonic() < deadline:
            time.sleep(0.005)
        return not self.queue.empty()

    def expect(self, key: str) -> dict:
        try:
            line = self.queue.get(timeout=_STARTUP)
        except queue.Empty:
            line = ""
        if not line:
            raise UserError(f"bench bus: the subscriber process stopped (exit {self.child.poll()})")
        msg = json.loads(line)
        if key not in msg:
            raise UserError(f"bench bus: unexpected reply from the subscriber: {line.strip()}")
        return msg


class _Side:
    """This process's end of one transport: an inhand Bus (the hub) or a plain zenoh peer."""

    def __init__(self, transport: str, endpoint: str, run_id: str, access: Any) -> None:
        self.transport, self.run_id = transport, run_id
        if transport == "inhand_hosts":     # a hub joining another host's hub
            from inhand.runtime.bus import Bus

            self.bus = Bus(run_id, listen=access.endpoint, connect=endpoint, access=access)
        elif transport.startswith("inhand"):
            from inhand.runtime.bus import Bus

            self.bus = Bus(run_id, listen=endpoint, shm=transport != "inhand_net", access=access)
        elif transport == "iceoryx2":
            self.node = _iox_node()
        elif transport.startswith("zenoh_hosts"):
            self.session = _zenoh_session(listen=endpoint)
        else:
            self.session = _zenoh_session(listen=endpoint, shm=transport == "zenoh_shm")

    def publisher(self, topic: str, size: int) -> Any:
        if self.transport.startswith("inhand"):
            return _InhandPub(self.bus, topic, size)
        if self.transport == "iceoryx2":
            return _IoxPub(self.node, f"{self.run_id}/{topic}", size)
        return _ZenohPub(self.session, topic, size, self.transport == "zenoh_shm")

    def close(self) -> None:
        if self.transport.startswith("inhand"):
            self.bus.close()
        elif self.transport == "iceoryx2":
            self.node = None             # (iceoryx2 removes its resources on collection)
        else:
            self.session.close()


def _zenoh_session(listen: str | None = None, connect: str | None = None, shm: bool = False):
    import zenoh

    conf = zenoh.Config()
    conf.insert_json5("scouting/multicast/enabled", "false")
    conf.insert_json5("transport/shared_memory/enabled", json.dumps(shm))
    conf.insert_json5("listen/endpoints", json.dumps([listen] if listen else []))
    conf.insert_json5("connect/endpoints", json.dumps([connect] if connect else []))
    return zenoh.open(conf)


def _iox_node() -> Any:
    import iceoryx2 as iox

    iox.set_log_level(iox.LogLevel.Error)
    return iox.NodeBuilder.new().create(iox.ServiceType.Ipc)


def _iox_ports(node: Any, service: str, size: int) -> tuple[Any, Any]:
    """The publish-subscribe and event services of one payload size: the payload is a ctypes
    structure of ``size`` bytes (stamp, seq, phase, then data), one publisher, one subscriber
    that keeps the newest sample and may hold one while it receives the next."""
    import iceoryx2 as iox

    payload = type("Payload", (ctypes.Structure,), {"_fields_": [
        ("head", ctypes.c_int64 * 3), ("data", ctypes.c_uint8 * max(1, size - _HEAD))]})
    name = iox.ServiceName.new(service)
    pubsub = (node.service_builder(name).publish_subscribe(payload).max_publishers(1)
              .max_subscribers(1).history_size(0).subscriber_max_buffer_size(1)
              .subscriber_max_borrowed_samples(2).open_or_create())
    event = node.service_builder(name).event().open_or_create()
    return pubsub, event


class _IoxPub:
    def __init__(self, node: Any, service: str, size: int) -> None:
        self.pubsub, event = _iox_ports(node, service, size)
        self.pub = self.pubsub.publisher_builder().create()
        self.notifier = event.notifier_builder().create()
        self.seq = 0

    def send(self, phase: int) -> None:
        self.seq += 1
        sample = self.pub.loan_uninit()          # filled in place: only the head is written
        head = (ctypes.c_int64 * 3).from_address(sample.payload_ptr)
        head[1], head[2] = self.seq, phase
        head[0] = time.monotonic_ns()
        sample.assume_init().send()
        self.notifier.notify()

    def close(self) -> None:
        self.notifier.delete()
        self.pub.delete()


def _bench_type(size: int):
    from inhand.core import messages

    return messages.define("bench", [("phase", "<i8"), ("data", "u1", (max(0, size - _HEAD),))])


class _InhandPub:
    def __init__(self, bus, topic: str, size: int) -> None:
        self.pub = bus.publisher(topic, _bench_type(size))
        if not self.pub.wait_for_subscribers(1, _STARTUP):
            raise UserError("bench bus: the subscriber never showed up")

    def send(self, phase: int) -> None:
        rec = self.pub.loan()            # filled in place: only the phase changes
        rec["phase"] = phase
        self.pub.publish(stamp=time.monotonic_ns())

    def close(self) -> None:
        self.pub.close()


class _ZenohPub:
    def __init__(self, session, topic: str, size: int, shm: bool) -> None:
        import zenoh

        self.pub = session.declare_publisher(topic, express=True,
                                             congestion_control=zenoh.CongestionControl.BLOCK)
        deadline = time.monotonic() + _STARTUP
        while not self.pub.matching_status.matching:
            if time.monotonic() > deadline:
                raise UserError("bench bus: the zenoh subscriber never showed up")
            time.sleep(0.01)
        self.size, self.seq = size, 0
        self.buf = bytearray(size)
        self.provider = None
        if shm:
            from zenoh import shm as zshm

            self.zshm = zshm
            self.provider = zshm.ShmProvider.default_backend(max(32 << 20, 4 * size))

    def send(self, phase: int) -> None:
        self.seq += 1
        if self.provider is not None:
            z = self.zshm
            buf = self.provider.alloc(self.size, z.BlockOn(z.GarbageCollect()))
            buf[_HEAD:self.size] = self.buf[_HEAD:]      # fill (the payload), then stamp
            buf[0:_HEAD] = np.array([time.monotonic_ns(), self.seq, phase], "<i8").tobytes()
            self.pub.put(buf)
        else:
            self.buf[0:_HEAD] = np.array([time.monotonic_ns(), self.seq, phase], "<i8").tobytes()
            self.pub.put(bytes(self.buf))

    def close(self) -> None:
        self.pub.undeclare()


# --- the subscriber side (child process) ----------------------------------------------------

class _Tally:
    """What the subscriber saw in one size phase."""

    def __init__(self) -> None:
        self.lat_us: list[float] = []
        self.thr_count = 0
        self.thr_first_ns = self.thr_last_ns = 0
        self.last_seq = -1
        self.done = False

    def see(self, now: int, stamp: int, seq: int, phase: int) -> None:
        if seq == self.last_seq:
            return
        self.last_seq = seq
        if phase == _LAT:
            self.lat_us.append((now - stamp) / 1e3)
            sys.stdout.write(_ACK)
            sys.stdout.flush()
        elif phase == _THR:
            self.thr_count += 1
            self.thr_first_ns = self.thr_first_ns or now
            self.thr_last_ns = now
        elif phase == _END:
            self.done = True

    def report(self) -> None:
        print(json.dumps({"lat_us": self.lat_us, "thr_count": self.thr_count,
                          "thr_first_ns": self.thr_first_ns, "thr_last_ns": self.thr_last_ns}),
              flush=True)


def _child(cfg: dict) -> None:
    transport, sizes = cfg["transport"], cfg["sizes"]
    gc.freeze()      # start-up objects out of the collector's way (as a node host would)
    if transport == "iceoryx2":
        _iox_child(cfg["run_id"], sizes)
        return
    if transport.startswith("inhand"):
        from inhand.runtime.access import BusAccess
        from inhand.runtime.bus import Bus

        if transport == "inhand_hosts":     # the other host's hub (an agent's), on the link
            access = BusAccess.create(admits=os.environ[_SECRET_ENV])
            bus = Bus(cfg["run_id"], listen=[access.endpoint, cfg["endpoint"]], access=access)
        else:
            access = None
            bus = Bus(cfg["run_id"], connect=cfg["endpoint"], shm=transport != "inhand_net",
                      access=BusAccess.from_environ(os.environ), spin=transport == "inhand_spin")
        for name, size in sizes.items():
            sub = bus.subscriber(f"bench/{name}", _bench_type(size))
            print(json.dumps({"ready": name}), flush=True)
            tally = _Tally()
            while not tally.done:
                if sub.wait(1.0):
                    rec = sub.latest()       # the subscriber holds its view: stop the clock
                    now = time.monotonic_ns()
                    head = rec["header"]
                    tally.see(now, int(head["stamp"]), int(head["seq"]), int(rec["phase"]))
            sub.close()
            tally.report()
        bus.close()
        if access is not None:
            access.remove()
        return
    import zenoh

    session = _zenoh_session(connect=cfg["endpoint"], shm=transport == "zenoh_shm")
    if transport.startswith("zenoh_hosts"):
        time.sleep(0.5)     # (the subscriber's declaration reaches the publisher's peer)
    for name in sizes:
        tally = _Tally()
        if transport == "zenoh_hosts_recv":     # the default FIFO channel, read by this thread
            sub = session.declare_subscriber(f"bench/{name}")
            print(json.dumps({"ready": name}), flush=True)
            while not tally.done:
                _see_sample(tally, sub.recv())
            sub.undeclare()
            tally.report()
            continue
        finished = threading.Event()

        def on_sample(sample, tally=tally, finished=finished) -> None:
            _see_sample(tally, sample)
            if tally.done:
                finished.set()

        sub = session.declare_subscriber(f"bench/{name}",
                                         zenoh.handlers.Callback(on_sample, indirect=False))
        print(json.dumps({"ready": name}), flush=True)
        finished.wait()
        sub.undeclare()
        tally.report()
    session.close()


def _see_sample(tally: _Tally, sample: Any) -> None:
    """Time a zenoh sample as held by the subscriber: its bytes as a numpy view."""
    data = np.frombuffer(sample.payload.to_bytes(), dtype=np.uint8)
    now = time.monotonic_ns()
    stamp, seq, phase = data[:_HEAD].view("<i8")
    tally.see(now, int(stamp), int(seq), int(phase))


def _hosts_side(cfg: dict) -> None:
    """``--hosts``, in the publisher's namespace: measure one transport to a subscriber in the
    other namespace; print its figures as one JSON line."""
    from inhand.runtime.access import BusAccess

    access = None
    if cfg["transport"] == "inhand_hosts":
        access = BusAccess.create()
        access.join_hosts(os.environ[_SECRET_ENV], None)
    try:
        figures = _measure(cfg["transport"], cfg["sizes"], cfg["samples"], cfg["budget"],
                           cfg["burst"], access, endpoint=cfg["endpoint"],
                           prefix=("ip", "netns", "exec", cfg["ns_sub"]),
                           env={"INHAND_HOST_ID": "hosta"})
    finally:
        if access is not None:
            access.remove()
    print(json.dumps(figures), flush=True)


def _iox_child(run_id: str, sizes: dict[str, int]) -> None:
    import iceoryx2 as iox

    node = _iox_node()
    timeout = iox.Duration.from_secs(1)
    for name, size in sizes.items():
        pubsub, event = _iox_ports(node, f"{run_id}/bench/{name}", size)
        sub = pubsub.subscriber_builder().create()
        listener = event.listener_builder().create()
        print(json.dumps({"ready": name}), flush=True)
        tally, held = _Tally(), None
        while not tally.done:
            if not listener.timed_wait(timeout):
                continue
            held = newest = None         # the previous sample goes back, as a view is released
            while (sample := sub.receive()) is not None:     # by the next latest()
                newest = sample
            sample = None                # (at most two borrowed: the newest and the next)
            if newest is None:
                continue
            held, newest = newest, None
            data = np.frombuffer((ctypes.c_uint8 * size).from_address(held.payload_ptr),
                                 dtype=np.uint8)                     # a numpy view
            now = time.monotonic_ns()
            stamp, seq, phase = data[:_HEAD].view("<i8")
            tally.see(now, int(stamp), int(seq), int(phase))
        held = None
        listener.delete()
        sub.delete()
        tally.report()
    del node


if __name__ == "__main__":
    config = json.loads(sys.argv[1])
    if config.get("role") == "hosts":
        _hosts_side(config)
    else:
        _child(config)
