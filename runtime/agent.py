"""The agent: runs the nodes a launch file places on this host, for a supervisor elsewhere.

``inhand agent NAME --listen tcp/0.0.0.0:7448 --secret-file hosts.secret`` (a user starts it
on each machine besides the supervisor's, or a systemd unit does; README "Two hosts") opens
a zenoh router of its own: on that endpoint for supervisors (which present user ``remote``
with the secret file's secret; tls/quic endpoints need ``--tls-certificate``/``--tls-key``),
and on a unix socket in its private directory for the node processes it starts (which
present a secret of the agent's, as a run's nodes do to their supervisor's hub). A
supervisor whose launch file names this host connects to it (``hosts:``): zenoh routes the
run's records between the two hubs, so each record crosses the link once; on this host the
nodes' shared-memory path serves their local subscribers as on the supervisor's.

Nothing is assumed shared: no ssh, no common file system. The supervisor speaks to the agent
with zenoh queries on ``inhand/@agent/<NAME>/rpc`` (JSON, :data:`OPS`): ``hello`` (the code
version: a mismatch is one error before anything starts), ``prepare`` (the run id, the
clock, the launch text and the node specs placed here: the agent builds nothing yet but
checks that every node's class or driver plugin loads here), ``spawn``, ``signal``,
``clock`` (this host's ``time_ns``, for the offset the supervisor logs), ``journal`` (what
the agent saw meanwhile) and ``end``. Both sides beat: the supervisor on
``inhand/@agent/<NAME>/sup``, the agent on ``inhand/@agent/<NAME>/beat`` with the exit codes
of its nodes and their pids, every quarter of the shortest period of its nodes.

Every request, reply and beat is sealed (:func:`seal`: HMAC-SHA256 under the hosts' secret),
because zenoh routes between the two hubs whatever any session of either network sends: a
node on another host that joined the supervisor's run with the ``bus:`` secret (not the
hosts') can reach these keys, and must not start, signal or stop anything here, nor fake a
beat. A request other than ``hello`` names the session ``hello`` opened (a random challenge)
and a sequence number above the last of that session's, so a request seen on the way cannot
be played again; a reply carries its request's nonce; beats carry a counter that only grows.

Faults: the agent's nodes are its children, so the same rule as a supervisor's nodes holds
(a node whose parent dies stops and cleans up after it): an agent that dies takes its nodes
down. A link silent for two periods of the fastest node here is lost: the agent writes it in
its journal, the nodes run on (an actuator holds on its own when its commands go stale), and
when the supervisor is back the journal goes to it (its log). No supervisor for
ORPHAN_TIMEOUT: the agent stops the nodes itself, in order (others, actuators, recorders).

The nodes tell their host apart by ``INHAND_HOST_ID`` (this host's boot id hashed with the
agent's name), so hosts sharing one kernel (the tests' network namespaces) never take each
other's segments for local ones.
"""

from __future__ import annotations

import hashlib
import hmac
import json
import os
import secrets
import signal
import subprocess
import sys
import time
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from typing import Any

from inhand.core.errors import UserError

OPS = ("hello", "prepare", "spawn", "signal", "clock", "journal", "end")
ORPHAN_TIMEOUT = 10.0    # s without a supervisor before the agent stops the run's nodes
LOOP = 0.002             # s between two rounds of the agent's loop while it serves a run
IDLE_LOOP = 0.05         # s between two rounds with no run (a hello waits that long)
BEAT_MIN, BEAT_MAX = 0.005, 0.05   # s: bounds of the beat period (a quarter of a period)
ROLE_ORDER = ("node", "actuator", "recorder")   # the order nodes stop in
MAX_SESSIONS = 16        # sessions (hello challenges) an agent keeps; the oldest go first
_PACKAGES = ("core", "runtime", "models", "planners", "controllers", "drivers", "tasks",
             "evals", "bench", "commands", "launch")


def rpc_key(host: str) -> str:
    return f"inhand/@agent/{host}/rpc"


def beat_key(host: str) -> str:
    return f"inhand/@agent/{host}/beat"


def sup_key(host: str) -> str:
    return f"inhand/@agent/{host}/sup"


def seal(secret: str, message: dict) -> str:
    """``message`` as JSON with its HMAC-SHA256 under the hosts' ``secret``."""
    body = json.dumps(message, sort_keys=True)
    mac = hmac.new(secret.encode(), body.encode(), hashlib.sha256).hexdigest()
    return json.dumps({"body": body, "mac": mac})


def unseal(secret: str, data: bytes) -> dict | None:
    """The message :func:`seal` made of ``data`` with ``secret``; None when ``data`` is not one
    (malformed, or sealed with another secret)."""
    try:
        outer = json.loads(data)
        body, mac = outer["body"], outer["mac"]
        expected = hmac.new(secret.encode(), body.encode(), hashlib.sha256).hexdigest()
        if not (isinstance(mac, str) and hmac.compare_digest(mac, expected)):
            return None
        message = json.loads(body)
    except (ValueError, TypeError, KeyError, AttributeError):
        return None
    return message if isinstance(message, dict) else None


def beat_period(periods: list[float]) -> float:
    """The beat period of a host running nodes of these periods [s]: a quarter of the
    shortest, within [BEAT_MIN, BEAT_MAX]."""
    return min(BEAT_MAX, max(BEAT_MIN, min(periods, default=1.0) / 4))


def code_version() -> str:
    """The package version and a digest of its source (``*.py``, ``*.yaml``): two hosts run a
    run together only with the same."""
    from inhand.runtime.recorder import package_version

    digest = hashlib.sha256()
    for package in _PACKAGES:
        folder = Path(str(resources.files(f"inhand.{package}")))
        for path in sorted(p for p in folder.rglob("*") if p.suffix in (".py", ".yaml")):
            if "__pycache__" not in path.parts:
                digest.update(f"{package}/{path.relative_to(folder)}".encode())
                digest.update(path.read_bytes())
    return f"{package_version()} ({digest.hexdigest()[:12]})"


def host_id(name: str) -> str:
    """The host id of an agent's processes: this machine's boot id hashed with its name."""
    try:
        boot = Path("/proc/sys/kernel/random/boot_id").read_text().strip()
    except OSError:
        boot = str(os.getpid())
    return hashlib.sha256(f"{boot}:{name}".encode()).hexdigest()[:16]


@dataclass
class _Run:
    """The run an agent serves: its nodes' specs, processes and what became of them."""

    run_id: str
    specs: dict[str, Any]                  # name -> NodeSpec
    spawner: Any                           # a ProcessSpawner on this host
    period: float                          # s: the shortest period of its nodes
    procs: dict[int, tuple[str, Any]] = field(default_factory=dict)   # pid -> (name, Popen)
    exits: dict[int, int] = field(default_factory=dict)               # pid -> exit code
    last_sup: float = 0.0                  # monotonic s of the supervisor's last beat
    sup_count: int = 0                     # the counter of the supervisor's last beat
    lost_at: float | None = None           # when the link was found lost


class Agent:
    """One host's agent; :meth:`serve` runs until ``stop()`` (SIGTERM/SIGINT)."""

    def __init__(self, name: str, listen: str, secret: str, tls: Any = None) -> None:
        os.environ["INHAND_HOST_ID"] = host_id(name)    # before the bus module reads it
        from inhand.runtime.access import BusAccess
        from inhand.runtime.bus import Bus

        self.name, self.version, self.secret = name, code_version(), secret
        self.access = BusAccess.create(admits=secret)
        try:
            if tls is not None:
                self.access.tls = tls.listen_config()
            self.bus = Bus(f"agent-{name}", listen=[self.access.endpoint, listen],
                           access=self.access)
        except BaseException:
            self.access.remove()
            raise
        session = self.bus.session
        self.rpc = session.declare_queryable(rpc_key(name))
        self.sup = session.declare_subscriber(sup_key(name))
        self.beat = session.declare_publisher(beat_key(name))
        self.run: _Run | None = None
        self.journal: list[tuple[int, str]] = []   # (time_ns, text) for the supervisor's log
        self.sessions: dict[str, int] = {}   # hello's challenge -> its last request's seq
        self._stop = False
        self._next_beat = 0.0
        self._beats = 0

    def stop(self) -> None:
        self._stop = True

    def note(self, text: str) -> None:
        """Write ``text`` in the journal (and print it)."""
        self.journal.append((time.time_ns(), text))
        print(f"inhand agent {self.name}: {text}", file=sys.stderr, flush=True)

    def serve(self) -> None:
        print(f"inhand agent {self.name}: ready ({self.version})", file=sys.stderr, flush=True)
        try:
            while not self._stop:
                self.step(time.monotonic())
                time.sleep(LOOP if self.run is not None else IDLE_LOOP)
        finally:
            self.end_run("the agent stops")
            self.bus.close()
            self.access.remove()

    def step(self, now: float) -> None:
        """One round: answer queries, take the supervisor's beats, watch the nodes, beat."""
        while (query := self.rpc.try_recv()) is not None:
            self._answer(query)
            now = time.monotonic()
        run = self.run
        while (sample := self.sup.try_recv()) is not None:
            beat = unseal(self.secret, sample.payload.to_bytes())
            if run is not None and beat is not None and beat.get("run") == run.run_id and \
                    isinstance(beat.get("n"), int) and beat["n"] > run.sup_count:
                run.sup_count = beat["n"]
                self._heard(run, now)
        if run is None:
            return
        for pid, (name, proc) in list(run.procs.items()):
            rc = proc.poll()
            if rc is not None:
                run.exits[pid] = rc
                del run.procs[pid]
                self._clean_up(run, pid)
                self.note(f"{name} (pid {pid}) exited with code {rc}")
        silent = now - run.last_sup
        if run.lost_at is None and silent > 2 * run.period:
            run.lost_at = now - silent
            self.note(f"link to the supervisor lost (no beat for {silent:.2f} s); "
                      f"{len(run.procs)} nodes run on (actuators hold on their own)")
        elif run.lost_at is not None and now - run.lost_at > ORPHAN_TIMEOUT:
            self.end_run(f"no supervisor for {ORPHAN_TIMEOUT:g} s")
            return
        if now >= self._next_beat:
            self._next_beat = now + beat_period([run.period])
            self._beats += 1
            self.beat.put(seal(self.secret, {"run": run.run_id, "n": self._beats,
                                             "exits": run.exits, "pids": sorted(run.procs),
                                             "journal": len(self.journal)}))

    # --- the supervisor's requests -----------------------------------------------------------
    def _answer(self, query: Any) -> None:
        request = unseal(self.secret, query.payload.to_bytes() if query.payload is not None
                         else b"")
        if request is None:                # not a supervisor's: told so, unsealed
            query.reply(rpc_key(self.name), json.dumps({"error": "request not sealed with "
                                                        "the hosts' secret: refused"}))
            return
        op = request.get("op")
        try:
            if op not in OPS:
                raise UserError(f"unknown request {op!r}")
            if op != "hello":
                self._admit(request)
            reply = getattr(self, f"_op_{op}")(request)
        except UserError as exc:
            reply = {"error": str(exc)}
        except (ValueError, TypeError, KeyError) as exc:
            reply = {"error": f"malformed request: {exc}"}
        except OSError as exc:             # e.g. a node process that cannot be started
            reply = {"error": f"{op}: {exc}"}
        reply["nonce"] = request.get("nonce")
        query.reply(rpc_key(self.name), seal(self.secret, reply))

    def _admit(self, request: dict) -> None:
        """A request of a session ``hello`` opened, numbered above its last (no replay)."""
        session, seq = request.get("session"), request.get("seq")
        last = self.sessions.get(session) if isinstance(session, str) else None
        if last is None or not isinstance(seq, int) or seq <= last:
            raise UserError("request refused: not of an open session, or played again")
        self.sessions[session] = seq

    def _op_hello(self, request: dict) -> dict:
        challenge = secrets.token_hex(16)
        self.sessions[challenge] = 0
        while len(self.sessions) > MAX_SESSIONS:
            del self.sessions[next(iter(self.sessions))]
        return {"version": self.version, "host": self.name, "session": challenge}

    def _op_clock(self, request: dict) -> dict:
        return {"now": time.time_ns()}

    def _op_prepare(self, request: dict) -> dict:
        """Check a run's nodes here (version, classes, plugins) and make it this agent's."""
        from inhand.runtime.launchfile import CLOCKS, NodeSpec
        from inhand.runtime.shm import RUN_ID_RE
        from inhand.runtime.supervisor import ProcessSpawner

        if request["version"] != self.version:
            raise UserError(f"version mismatch: the agent runs inhand {self.version}, the "
                            f"supervisor {request['version']}")
        run_id, clock = request["run_id"], request["clock"]
        if not (isinstance(run_id, str) and RUN_ID_RE.match(run_id)) or clock not in CLOCKS:
            raise UserError(f"bad run id {run_id!r} or clock {clock!r}")
        if self.run is not None and self.run.run_id != run_id:
            raise UserError(f"busy with run {self.run.run_id}")
        specs = {}
        for text in request["nodes"]:
            spec = NodeSpec.from_json(text)
            try:
                spec.node_class()
            except UserError as exc:
                raise UserError(f"node {spec.name!r}: {exc}") from None
            except Exception as exc:     # a module that fails here on import: the agent lives on
                raise UserError(f"node {spec.name!r}: {spec.target} does not load here "
                                f"({type(exc).__name__}: {exc})") from None
            specs[spec.name] = spec
        if not specs:
            raise UserError("no nodes placed here")
        self.end_run("a new run")
        spawner = ProcessSpawner(run_id, self.access.endpoint, clock, shm=bool(request["shm"]),
                                 launch_text=str(request["launch_text"]), access=self.access)
        spawner.env["INHAND_HOST_ID"] = os.environ["INHAND_HOST_ID"]
        self.run = _Run(run_id, specs, spawner, min(s.period for s in specs.values()),
                        last_sup=time.monotonic())
        self.journal.clear()
        self.note(f"run {run_id}: {', '.join(specs)} placed here")
        return {"ok": True}

    def _heard(self, run: _Run, now: float) -> None:
        """The supervisor of ``run`` was heard (a beat, or a request, verified): the link is
        up; if it was lost, the journal says it is back (a supervisor that stopped its run while
        the link was down sends no beat any more, only its requests for the journal)."""
        if run.lost_at is not None:
            self.note(f"link to the supervisor back after {now - run.lost_at:.2f} s")
            run.lost_at = None
        run.last_sup = now

    def _current(self, request: dict) -> _Run:
        if self.run is None or self.run.run_id != request.get("run_id"):
            raise UserError(f"not serving run {request.get('run_id')!r}")
        self._heard(self.run, time.monotonic())
        return self.run

    def _op_spawn(self, request: dict) -> dict:
        run = self._current(request)
        spec = run.specs[request["name"]]
        proc = run.spawner(spec)
        run.procs[proc.pid] = (spec.name, proc)
        return {"pid": proc.pid}

    def _op_signal(self, request: dict) -> dict:
        run = self._current(request)
        entry = run.procs.get(int(request["pid"]))
        if entry is not None:
            entry[1].send_signal(int(request["signal"]))
        return {"ok": True}

    def _op_journal(self, request: dict) -> dict:
        self._current(request)
        return {"journal": self.journal[int(request.get("since", 0)):]}

    def _op_end(self, request: dict) -> dict:
        self._current(request)
        self.end_run("the run ended")
        return {"ok": True}

    def end_run(self, why: str) -> None:
        """Stop the run's nodes still running, in order (SIGTERM, SIGKILL after the
        supervisor's TERM_TIMEOUT), and forget the run."""
        from inhand.runtime.supervisor import TERM_TIMEOUT

        run, self.run = self.run, None
        if run is None:
            return
        if run.procs:
            self.note(f"stopping {', '.join(n for n, _ in run.procs.values())}: {why}")
        for role in ROLE_ORDER:
            group = [p for n, p in run.procs.values() if run.specs[n].role == role]
            for proc in group:
                proc.send_signal(signal.SIGTERM)
            deadline = time.monotonic() + TERM_TIMEOUT
            for proc in group:
                try:
                    proc.wait(timeout=max(0.0, deadline - time.monotonic()))
                except subprocess.TimeoutExpired:
                    proc.kill()
                    proc.wait()
                self._clean_up(run, proc.pid)

    def _clean_up(self, run: _Run, pid: int) -> None:
        """Remove what node ``pid`` of ``run`` left if it died before closing its bus (killed,
        crashed): its segments and its doorbells (this directory outlives the run). A node that
        ended on its own is the agent's to clean up, as a local node is its supervisor's: the
        supervisor cannot reach this host's files."""
        from inhand.runtime.shm import remove_segments

        remove_segments(run.run_id, pid)
        self.access.remove_bells(pid)
