"""The supervisor's side of other hosts: their agents, and the nodes it runs through them.

A launch file's ``hosts:`` names machines whose ``inhand agent`` (:mod:`inhand.runtime.agent`)
listens at an endpoint; the run's hub connects to each (presenting the hosts' secret), and
:class:`Hosts` then

* checks every agent before anything starts (:meth:`Hosts.check`): reachable, admitting the
  credentials, the same code version, every node placed there loadable there (its class or
  driver plugin); any failure is one UserError naming the host and its nodes,
* measures each host's clock offset (:meth:`Hosts.clock_offsets`: the round trip of the
  fastest of CLOCK_SAMPLES ``clock`` queries), which the supervisor logs,
* spawns the nodes placed on a host through its agent (:meth:`Hosts.spawner`), as
  :class:`RemoteProc` objects the supervisor watches like its own processes (``poll``,
  ``send_signal``, ``kill``, ``wait``): the same policies, heartbeats, safe stop and ordered
  shutdown,
* beats to each agent from a thread of its own (every quarter of the shortest period of the
  host's nodes) and takes the agent's beats (its nodes' exit codes): a host silent for two
  periods of its fastest node is lost, its nodes count as exited (``LINK_LOST``), and the
  supervisor applies their ``on_crash`` policies; once the host is back, its agent's journal
  (what it saw meanwhile) goes into the run's events, and stray processes of nodes the
  supervisor gave up are stopped.

Requests, replies and beats are sealed with the hosts' secret (:func:`inhand.runtime.agent.seal`):
what is not, or is not the answer to this request, or a beat played again, is ignored.
"""

from __future__ import annotations

import contextlib
import itertools
import secrets
import signal
import socket
import subprocess
import threading
import time
from collections.abc import Callable
from typing import Any

from inhand.core.errors import UserError
from inhand.runtime import agent
from inhand.runtime.agent import beat_key, beat_period, code_version, rpc_key, sup_key
from inhand.runtime.launchfile import HostSpec, LaunchSpec, NodeSpec

LINK_LOST = 255          # the exit code of a node whose host was lost
RPC_TIMEOUT = 2.0        # s for an agent to answer
HELLO_TIMEOUT = 3.0      # s for an agent to answer first (the hub connects meanwhile)
CLOCK_SAMPLES = 8
PREPARE_TIMEOUT = 120.0  # s for an agent to import the node classes placed on it (heavy ones)
END_TIMEOUT = 12.0       # s for an agent to stop what still runs (3 groups, SIGKILL after 3 s)
SETTLE_TIMEOUT = 5.0     # s the supervisor waits, at the end, for a lost host to come back


class RemoteHost:
    """One host of the run: its agent's endpoint, its nodes, what its beats say."""

    def __init__(self, spec: HostSpec, session: Any, run_id: str, nodes: list[NodeSpec],
                 secret: str) -> None:
        self.spec, self.session, self.run_id, self.nodes = spec, session, run_id, nodes
        self.secret = secret                 # the hosts' (seals requests, replies and beats)
        self.agent_session: str | None = None    # the challenge of the agent's hello
        self._seq = itertools.count(1)       # of the requests in that session
        self._sup_count = itertools.count(1)  # of this side's beats
        self._beat_count = 0                 # the counter of the agent's last beat
        self.period = min(n.period for n in nodes)
        self.last_beat = time.monotonic()
        self.exits: dict[int, int] = {}
        self.pids: set[int] = set()
        self.journal_len = 0
        self.journal_seen = 0
        self.beats = 0                       # of this run, received
        self.lost_at: float | None = None
        self.mine: set[int] = set()          # pids of the RemoteProcs that still count
        self.given_up: set[int] = set()      # pids of strays told to stop
        self._sub = session.declare_subscriber(beat_key(spec.name), self._on_beat)
        self._sup = session.declare_publisher(sup_key(spec.name))

    @property
    def name(self) -> str:
        return self.spec.name

    def where(self) -> str:
        names = ", ".join(n.name for n in self.nodes)
        return f"host {self.name!r} ({self.spec.endpoint}; nodes {names})"

    def _on_beat(self, sample: Any) -> None:
        with contextlib.suppress(ValueError, TypeError, AttributeError, KeyError):
            beat = agent.unseal(self.secret, sample.payload.to_bytes())
            if beat is None or beat["run"] != self.run_id or int(beat["n"]) <= self._beat_count:
                return
            self._beat_count = int(beat["n"])
            self.exits = {int(k): int(v) for k, v in beat["exits"].items()}
            self.pids = {int(p) for p in beat["pids"]}
            self.journal_len = int(beat["journal"])
            self.last_beat = time.monotonic()
            self.beats += 1

    def lost(self, now: float) -> bool:
        """Whether the host has been silent for two periods of its fastest node."""
        return now - self.last_beat > 2 * self.period

    def beat(self) -> None:
        self._sup.put(agent.seal(self.secret, {"run": self.run_id, "n": next(self._sup_count)}))

    def rpc(self, op: str, timeout: float = RPC_TIMEOUT, **fields: Any) -> dict | None:
        """The agent's answer to ``op`` (None: no answer within ``timeout``, or no session:
        ``hello`` opens one)."""
        if op != "hello" and self.agent_session is None:
            return None
        nonce = secrets.token_hex(8)
        request = {"op": op, "run_id": self.run_id, "nonce": nonce, **fields}
        if op != "hello":
            request |= {"session": self.agent_session, "seq": next(self._seq)}
        payload = agent.seal(self.secret, request)
        for reply in self.session.get(rpc_key(self.name), payload=payload, timeout=timeout):
            if reply.ok is not None:
                answer = agent.unseal(self.secret, reply.ok.payload.to_bytes())
                if answer is not None and answer.get("nonce") == nonce:
                    if op == "hello" and isinstance(answer.get("session"), str):
                        self.agent_session, self._seq = answer["session"], itertools.count(1)
                    return answer
        return None

    def close(self) -> None:
        with contextlib.suppress(Exception):
            self._sub.undeclare()
            self._sup.undeclare()


class RemoteProc:
    """A node process on another host, as the supervisor sees it (Popen's interface)."""

    local = False

    def __init__(self, host: RemoteHost, pid: int, error: str | None = None) -> None:
        self.host, self.pid = host, pid
        self.error = error                   # why the agent did not start it (pid 0)
        self.how: str | None = None          # why it ended, when not an exit code
        self.returncode: int | None = None
        if pid > 0:
            host.mine.add(pid)

    def poll(self) -> int | None:
        if self.returncode is None:
            if self.pid in self.host.exits:
                self.returncode = self.host.exits[self.pid]
            elif self.error is not None:
                self.how = f"host {self.host.name!r} did not start it: {self.error}"
                self.returncode = LINK_LOST
            elif self.pid <= 0 or self.host.lost(time.monotonic()):
                silent = time.monotonic() - self.host.last_beat
                self.how = f"link to host {self.host.name!r} lost (no beat for {silent:.2f} s)"
                self.returncode = LINK_LOST
            if self.returncode is not None:
                self.host.mine.discard(self.pid)
        return self.returncode

    def send_signal(self, sig: int) -> None:
        if self.poll() is None:
            self.host.rpc("signal", pid=self.pid, signal=int(sig))

    def kill(self) -> None:
        self.send_signal(signal.SIGKILL)

    def wait(self, timeout: float | None = None) -> int:
        deadline = None if timeout is None else time.monotonic() + timeout
        while self.poll() is None:
            if deadline is not None and time.monotonic() >= deadline:
                raise subprocess.TimeoutExpired(f"{self.host.name}:{self.pid}", timeout or 0)
            time.sleep(0.005)
        return self.returncode


class Hosts:
    """The other hosts of a run (the launch file's ``hosts:``), over the hub ``bus``."""

    def __init__(self, launch: LaunchSpec, bus: Any, run_id: str, launch_text: str,
                 secret: str, shm: bool = True) -> None:
        """``secret``: the hosts' (``hosts.NAME.secret_file``)."""
        self.launch, self.run_id, self.launch_text, self.shm = launch, run_id, launch_text, shm
        placed = {h.name: [n for n in launch.nodes if n.host == h.name] for h in launch.hosts}
        self.hosts = {h.name: RemoteHost(h, bus.session, run_id, placed[h.name], secret)
                      for h in launch.hosts if placed[h.name]}
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._beat, name="inhand-host-beat", daemon=True)
        self._thread.start()

    def _beat(self) -> None:
        period = beat_period([h.period for h in self.hosts.values()])
        while not self._stop.wait(period):
            for host in self.hosts.values():
                with contextlib.suppress(Exception):
                    host.beat()

    # --- before the start --------------------------------------------------------------------
    def check(self) -> None:
        """Every agent answers, admits the run, runs this code version and can load every
        node placed on it; else UserError naming the host and its nodes (nothing started)."""
        version = code_version()
        for host in self.hosts.values():
            deadline = time.monotonic() + HELLO_TIMEOUT
            hello = None
            while hello is None and time.monotonic() < deadline:
                hello = host.rpc("hello", timeout=0.5)
            if hello is None:
                raise UserError(f"{host.where()}: {_unreachable(host.spec.endpoint)}")
            if hello.get("version") != version:
                raise UserError(f"{host.where()}: version mismatch: the agent runs inhand "
                                f"{hello.get('version')}, this supervisor {version}")
            answer = host.rpc("prepare", timeout=PREPARE_TIMEOUT, version=version,
                              clock=self.launch.clock, shm=self.shm,
                              launch_text=self.launch_text,
                              nodes=[n.to_json() for n in host.nodes])
            if answer is None or "error" in answer:
                why = "no answer" if answer is None else answer["error"]
                raise UserError(f"{host.where()}: {why}")
            deadline = time.monotonic() + HELLO_TIMEOUT     # its beats run before any spawn
            while host.beats == 0 and time.monotonic() < deadline:
                time.sleep(0.005)
            if host.beats == 0:
                raise UserError(f"{host.where()}: the agent's beats do not arrive")

    def clock_offsets(self) -> list[str]:
        """Each host's clock offset [ms] against this one's (the fastest of CLOCK_SAMPLES
        queries: the offset at its mid-point, +- half its round trip), as event texts."""
        texts = []
        for host in self.hosts.values():
            best: tuple[float, float] | None = None
            for _ in range(CLOCK_SAMPLES):
                t0 = time.time_ns()
                answer = host.rpc("clock")
                t1 = time.time_ns()
                if answer is None:
                    continue
                rtt, offset = (t1 - t0) * 1e-6, (int(answer["now"]) - (t0 + t1) / 2) * 1e-6
                if best is None or rtt < best[0]:
                    best = (rtt, offset)
            if best is not None:
                texts.append(f"host {host.name}: clock offset {best[1]:+.3f} ms (round trip "
                             f"{best[0]:.3f} ms)")
        return texts

    # --- during the run ----------------------------------------------------------------------
    def spawner(self, local: Callable[[NodeSpec], Any]) -> Callable[[NodeSpec], Any]:
        """A spawner that runs the nodes placed on a host through its agent, others with
        ``local``."""
        def spawn(spec: NodeSpec) -> Any:
            host = self.hosts.get(spec.host)
            if host is None:
                return local(spec)
            answer = None if host.lost(time.monotonic()) else host.rpc("spawn", name=spec.name)
            if answer is not None and "pid" in answer:
                return RemoteProc(host, int(answer["pid"]))
            return RemoteProc(host, 0, answer.get("error", "no pid") if answer else None)
        return spawn

    def news(self, now: float) -> list[tuple[str, str]]:
        """(kind, text) events since the last call: links lost and back, the agents' journals
        once they are back; stray processes of a host that is not lost are stopped."""
        out = []
        for host in self.hosts.values():
            if host.lost(now):
                if host.lost_at is None:
                    host.lost_at = host.last_beat
                    out.append(("link_lost", f"host {host.name}: no beat for "
                                f"{now - host.last_beat:.2f} s"))
                continue
            if host.lost_at is not None:
                out.append(("link_back", f"host {host.name}: back after "
                            f"{now - host.lost_at:.2f} s"))
                host.lost_at = None
            # strays: nodes the supervisor gave up (a lost link, a spawn whose answer was lost)
            for pid in host.pids - host.mine - host.given_up:
                host.given_up.add(pid)
                host.rpc("signal", pid=pid, signal=int(signal.SIGTERM))
            if host.journal_len > host.journal_seen:
                answer = host.rpc("journal", since=host.journal_seen)
                if answer is not None:
                    for stamp, text in answer.get("journal", []):
                        when = time.strftime("%H:%M:%S", time.localtime(stamp * 1e-9))
                        out.append(("agent", f"host {host.name} at {when}."
                                    f"{stamp // 1_000_000 % 1000:03d}: {text}"))
                        host.journal_seen += 1
        return out

    def settle(self, publish: Callable[[str, str], None]) -> None:
        """At the end of the run: wait (at most SETTLE_TIMEOUT) for lost hosts to come back,
        publishing what comes in, so both sides are in the log."""
        deadline = time.monotonic() + SETTLE_TIMEOUT
        while True:
            now = time.monotonic()
            for kind, text in self.news(now):
                publish(kind, text)
            pending = [h for h in self.hosts.values()
                       if h.lost(now) or h.journal_len > h.journal_seen]
            if not pending or now >= deadline:
                return
            time.sleep(0.05)

    def close(self) -> None:
        """End the run on every agent (it stops what still runs) and stop beating."""
        for host in self.hosts.values():
            if not host.lost(time.monotonic()):     # (the agent stops what still runs)
                host.rpc("end", timeout=END_TIMEOUT)
        self._stop.set()
        self._thread.join()
        for host in self.hosts.values():
            host.close()


def _unreachable(endpoint: str) -> str:
    """Why an agent at ``endpoint`` did not answer: no connection at all, or one that the
    agent closed (refused credentials, or no inhand agent there)."""
    if endpoint.startswith("quic/"):
        return ("the agent did not answer: unreachable, or it refused this run's credentials "
                "(check hosts.secret_file against the agent's --secret-file)")
    address = endpoint.split("/", 1)[1]
    hostname, _, port = address.rpartition(":")
    try:
        with socket.create_connection((hostname.strip("[]"), int(port)), timeout=1.0):
            pass
    except OSError as exc:
        return f"agent unreachable ({exc.strerror or exc}): is `inhand agent` running there?"
    return ("the agent refused this run's credentials (check hosts.secret_file against the "
            "agent's --secret-file) or is no inhand agent")
