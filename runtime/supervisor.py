"""The supervisor: spawns every node of a launch file as its own process and watches it.

It owns the run: a Bus listening on a loopback port (the children connect to it), the run
id (every key is ``inhand/<run_id>/...``), the clock (under ``lockstep`` it ticks the nodes,
see :mod:`inhand.runtime.clock`), and the per-node policies:

- child exits are noticed by polling the children every ``poll_interval`` (10 ms, or half
  the shortest period if that is shorter, at least 1 ms), so a SIGKILL is seen within one
  period of any node up to 1 kHz; the crashed process's
  shared-memory segments are removed; then ``on_crash``: ``restart`` after
  ``backoff * 2**k`` s (k = restarts so far) up to ``max_restarts`` times, else the run stops
  and fails. A node whose construction failed on bad input (host exit code 2) stops the run
  with exit code 2, never restarted.
- heartbeats (``status/<node>``) feed the status line and the overrun policy (``count``:
  nothing; ``warn`` and ``skip``: an event at most every 2 s, the node itself skips late
  periods under ``skip``; ``restart``: the node is restarted as after a crash; ``stop``: the
  run stops and fails). A node without a first heartbeat within ``startup_timeout`` fails the
  run; a running node silent for 3 periods (at least 2 s) is reported stale (not killed: a
  long first step, e.g. a JIT compile, is legitimate).
- under the wall clock the nodes step only after the START, sent once all are ready (so the
  start-up of one does not show as overruns of another); ``duration`` counts from the START
  (wall seconds) or from sim time 0 (lockstep).
- stopping (duration reached, Ctrl-C, a failure): safe stop of the actuators (each replies
  once it holds), then SIGTERM to the other nodes, then to the actuators, then (after the stop
  event) to the recorders; SIGKILL after 3 s.

Bad bus input the supervisor's own bus drops (:attr:`inhand.runtime.bus.Bus.rejected`) is an
event ``bus_rejected`` with the count so far, at most every 2 s; the nodes' counts are in their
heartbeats (``bus_rejected``, ``bad N`` on the status line).

Nodes placed on other hosts (the launch file's ``hosts:``) run through their agents
(:mod:`inhand.runtime.hosts`): the same watching and policies; a host silent for two periods
of its fastest node is lost (its nodes count as exited: ``link to host ... lost``), and at
the end the supervisor waits a little for lost hosts to come back, so that their agents'
journals are in the log too (events ``link_lost``, ``link_back``, ``agent``, ``clock``). The
``clock`` events go out before the nodes start; a recorder on another host (no shared-memory
ring to catch up from) gets them again once it ticks. (Its log still lacks the ``start`` event
and the agents' journal lines from before it ran.)

Every decision is published on ``events`` (``messages.event()``) and printed. The object
takes its spawner, bus and monotonic clock as arguments; the CLI (:mod:`inhand.commands.launch`)
is thin.
"""

from __future__ import annotations

import collections
import os
import signal
import subprocess
import sys
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

from inhand.core import messages
from inhand.runtime import shm
from inhand.runtime.access import BusAccess
from inhand.runtime.clock import (
    CONTROL,
    DONE,
    SAFE_STOP,
    START,
    TICK,
    LockstepSchedule,
    get_seqs,
    put_seqs,
)
from inhand.runtime.launchfile import LaunchSpec, NodeSpec
from inhand.runtime.status import StatusPrinter, node_summary, status_line

if TYPE_CHECKING:
    from inhand.runtime.hosts import Hosts

EXIT_OK, EXIT_FAILED, EXIT_BAD_INPUT = 0, 1, 2
POLL_INTERVAL = 0.01    # s between two looks at the children (less for nodes above 50 Hz)
WARN_EVERY = 2.0        # s between two overrun warnings of one node
TERM_TIMEOUT = 3.0      # s between SIGTERM and SIGKILL
SAFE_STOP_TIMEOUT = 5.0  # s the actuators have to confirm they hold
RECORDER_GRACE = 0.3  # s the recorders get to receive the stop event before SIGTERM
_SIGNALS = {int(s) for s in signal.Signals}
STATUS_FIELDS = ("ticks", "period", "budget", "exec_p50", "exec_p99", "late_p50", "late_p99",
                 "overruns", "skipped", "nonfinite", "rejected", "state", "rate", "bus_rejected",
                 "untriggered")


def _local(proc: Any) -> bool:
    """Whether a child process runs on this host (its segments are this host's to remove)."""
    return getattr(proc, "local", True)


class ProcessSpawner:
    """Starts node processes: ``python -P -m inhand.runtime.host`` in a session of its own
    (so a terminal's Ctrl-C reaches only the supervisor, which stops the nodes in order);
    ``-P`` keeps the current directory off ``sys.path``, so a file there named like a module
    (``yaml.py``) is never imported by a node.
    ``launch_text`` goes to every node as the environment variable INHAND_LAUNCH (the
    recorder stores it in the log), and ``access`` (the run directory and the bus secret) in
    the environment too, never on the command line. Without a display and without
    ``MUJOCO_GL``, the nodes get ``MUJOCO_GL=egl``: MuJoCo renders offscreen (a rendered
    camera, snapshots) instead of failing to open a window."""

    def __init__(self, run_id: str, endpoint: str, clock: str, shm: bool = True,
                 launch_text: str = "", python: str = sys.executable,
                 access: BusAccess | None = None) -> None:
        self.run_id, self.endpoint, self.clock, self.shm, self.python = \
            run_id, endpoint, clock, shm, python
        self.env = node_environment(os.environ, launch_text)
        if access is not None:
            self.env |= access.environ()

    def __call__(self, spec: NodeSpec) -> subprocess.Popen:
        argv = [self.python, "-P", "-m", "inhand.runtime.host", "--run-id", self.run_id,
                "--connect", self.endpoint, "--clock", self.clock, "--spec", spec.to_json(),
                "--wait-start"]
        if not self.shm:
            argv.append("--no-shm")
        return subprocess.Popen(argv, start_new_session=True, env=self.env)


def node_environment(environ: Mapping[str, str], launch_text: str) -> dict[str, str]:
    """The environment of a node process: the supervisor's, the launch text, and MuJoCo's
    offscreen backend where no display is (unless ``MUJOCO_GL`` says otherwise)."""
    env = dict(environ)
    if launch_text:
        env["INHAND_LAUNCH"] = launch_text
    if not env.get("MUJOCO_GL") and not env.get("DISPLAY") and not env.get("WAYLAND_DISPLAY"):
        env["MUJOCO_GL"] = "egl"
    return env


@dataclass
class Child:
    """What the supervisor knows about one node."""

    spec: NodeSpec
    proc: Any = None                 # Popen-like: pid, poll(), send_signal(), kill(), wait()
    restarts: int = 0
    started: float = 0.0             # monotonic s of the last spawn
    restart_at: float | None = None
    ready: bool = False              # a heartbeat of the current process arrived
    last_seen: float = 0.0
    hb_key: tuple[int, int] = (0, 0)  # (pid, seq) of the newest heartbeat
    status: dict | None = None
    overruns_seen: int = 0
    warned_at: float = float("-inf")
    stale: bool = False
    restart_requested: bool = False
    term_at: float = 0.0             # when it was sent SIGTERM for a restart
    topics: set[str] = field(default_factory=set)   # topics it published (lockstep)

    @property
    def name(self) -> str:
        return self.spec.name


class Supervisor:
    """Runs one launch file to its end; :meth:`run` returns the exit code (0, 1 or 2)."""

    def __init__(self, launch: LaunchSpec, bus: Any, run_id: str,
                 spawn: Callable[[NodeSpec], Any], printer: StatusPrinter | None = None,
                 monotonic: Callable[[], float] = time.monotonic,
                 poll_interval: float | None = None, status_interval: float = 0.5,
                 hosts: Hosts | None = None) -> None:
        self.launch, self.bus, self.run_id, self.spawn = launch, bus, run_id, spawn
        self.hosts = hosts                     # other hosts' agents (runtime.hosts.Hosts)
        self.printer = printer or StatusPrinter()
        self.monotonic = monotonic
        if poll_interval is None:          # a crash is seen within half the shortest period
            shortest = min(n.period for n in launch.nodes)
            poll_interval = min(POLL_INTERVAL, max(0.001, shortest / 2))
        self.poll_interval, self.status_interval = poll_interval, status_interval
        self.children = {n.name: Child(n) for n in launch.nodes}
        status_type = messages.status()
        self.status_subs = {n: bus.subscriber(f"status/{n}", status_type) for n in self.children}
        self.done_subs = {n: bus.subscriber(f"done/{n}", DONE) for n in self.children}
        self.control_pubs = {n: bus.publisher(f"control/{n}", CONTROL) for n in self.children}
        self.events_pub = bus.publisher("events", messages.event())
        self.failure: str | None = None
        self.exit_code = EXIT_OK
        self.stop_requested = False
        self.stopping = False
        self.sim_now = 0                       # lockstep time [ns]
        self.seqs: dict[str, int] = {}         # lockstep: newest visible seq of every topic
        # lockstep, topics of nodes with a latency: (visible from [ns], seq), oldest first
        self.in_flight: dict[str, collections.deque[tuple[int, int]]] = {}
        self.published: dict[str, int] = {}    # lockstep: newest published seq of every topic
        self.t_start = 0.0
        self.t_ticks = float("inf")             # lockstep: when the first tick went out
        self.t_run = float("inf")               # wall: when the START went out
        self._next_status = 0.0
        self._next_poll = 0.0
        self._bus_rejected = 0                 # the supervisor's own, last reported (when)
        self._bus_rejected_at = float("-inf")
        self.all_started = False               # wall clock: the START went out
        self.clock_texts: list[str] = []       # the ``clock`` events (other hosts' offsets)
        self._clocks_told: set[str] = set()    # recorders on other hosts told them again

    # --- small helpers -----------------------------------------------------------------------
    def lockstep(self) -> bool:
        return self.launch.clock == "lockstep"

    def run_now(self) -> int:
        return self.sim_now if self.lockstep() else time.time_ns()

    def finished(self) -> bool:
        return self.stop_requested or self.failure is not None

    def request_stop(self) -> None:
        """Ask for an orderly stop (the Ctrl-C handler calls this)."""
        self.stop_requested = True

    def event(self, kind: str, node: str, text: str, show: bool = True) -> None:
        rec = self.events_pub.loan()
        rec["kind"], rec["node"], rec["text"] = kind.encode()[:32], node.encode()[:32], \
            text.encode()[:256]
        self.events_pub.publish(stamp=self.run_now())
        if show:
            self.printer.event(f"inhand: {kind}: {node + ': ' if node else ''}{text}")

    def fail(self, reason: str, code: int = EXIT_FAILED) -> None:
        if self.failure is None:
            self.failure, self.exit_code = reason, code
            self.event("fail", "", reason)

    # --- process management ------------------------------------------------------------------
    def _spawn(self, child: Child, now: float) -> None:
        child.proc = self.spawn(child.spec)
        child.started, child.restart_at, child.ready, child.stale = now, None, False, False
        child.overruns_seen, child.status = 0, None
        for topic in child.topics:             # a new process numbers its records from 1 again
            self.seqs.pop(topic, None)
            self.published.pop(topic, None)
            self.in_flight.pop(topic, None)
        child.topics.clear()
        self.event("spawn", child.name, f"pid {child.proc.pid}", show=False)

    def _on_exit(self, child: Child, rc: int, now: float) -> None:
        pid, proc = child.proc.pid, child.proc
        child.proc, child.ready = None, False
        removed = shm.remove_segments(self.run_id, pid) if _local(proc) else []
        if self.stopping:
            return
        if child.restart_requested:
            how = "stopped for its overruns"
        elif getattr(proc, "how", None):
            how = proc.how                     # a node on a host that was lost
        elif rc < 0:
            how = f"killed by {signal.Signals(-rc).name if -rc in _SIGNALS else f'signal {-rc}'}"
        else:
            how = f"exited with code {rc}"
        if removed:
            how += f" (removed {len(removed)} shm segments)"
        if rc == EXIT_BAD_INPUT and not child.restart_requested:
            self.fail(f"{child.name}: bad input (see its error above)", EXIT_BAD_INPUT)
            return
        if not child.restart_requested:
            self.event("crash", child.name, how)
        policy = child.spec.on_crash
        wants_restart = policy.action == "restart" or child.restart_requested
        child.restart_requested = False
        if wants_restart and child.restarts < policy.max_restarts:
            delay = policy.backoff * 2 ** child.restarts
            child.restarts += 1
            child.restart_at = now + delay
            self.event("restart", child.name,
                       f"restart {child.restarts}/{policy.max_restarts} in {delay:.2f} s")
        elif wants_restart:
            self.fail(f"{child.name} {how}; {policy.max_restarts} restarts used up")
        else:
            self.fail(f"{child.name} {how}")

    def _read_heartbeat(self, child: Child, now: float) -> None:
        rec = self.status_subs[child.name].latest()
        if rec is None or child.proc is None:
            return
        key = (int(rec["pid"]), int(rec["header"]["seq"]))
        if key == child.hb_key or key[0] != child.proc.pid:
            return                             # nothing new, or from a previous process
        child.hb_key = key
        child.status = {f: rec[f].item() for f in STATUS_FIELDS}
        child.last_seen, child.stale = now, False
        if not child.ready:
            child.ready = True
            self.event("ready", child.name, f"pid {key[0]}", show=False)
            if not self.lockstep():
                self._start_when_all_ready(child)
        elif self.all_started and not _local(child.proc) and child.status["ticks"] == 0:
            # a node on another host may have been unknown to the control publisher when its
            # START went out (no shared-memory ring to catch up from): again, until it ticks
            self._control(child.name, START)
        elif child.spec.role == "recorder" and not _local(child.proc) and \
                child.status["ticks"] > 0 and child.name not in self._clocks_told:
            # the clock events went out before it ran, and a recorder on another host has no
            # shared-memory ring to catch up from: again, once it ticks (inhand info takes the
            # offsets out of the cross-host latencies with them)
            self._clocks_told.add(child.name)
            for text in self.clock_texts:
                self.event("clock", "", text, show=False)
        overruns = int(child.status["overruns"])
        if overruns > child.overruns_seen:
            child.overruns_seen = overruns
            self._on_overrun(child, overruns, now)

    def _start_when_all_ready(self, child: Child) -> None:
        """Wall clock: START every node once all are ready; later (a restart) just this one."""
        if not self.all_started and not all(c.ready for c in self.children.values()):
            return
        for c in (self.children.values() if not self.all_started else [child]):
            self._control(c.name, START)
        if not self.all_started:
            self.all_started, self.t_run = True, self.monotonic()

    def _control(self, name: str, kind: int) -> int:
        rec = CONTROL.zeros()
        rec["kind"], rec["now"] = kind, self.run_now()
        return self.control_pubs[name].publish(rec, stamp=self.run_now())

    def _on_overrun(self, child: Child, overruns: int, now: float) -> None:
        policy = child.spec.on_overrun
        s = child.status or {}
        text = (f"{overruns} overruns (exec p99 {s.get('exec_p99', 0) * 1e3:.1f} ms, budget "
                f"{child.spec.budget * 1e3:.1f} ms, late p99 {s.get('late_p99', 0) * 1e3:.1f} ms)")
        if policy == "count":
            return
        if policy == "stop":
            self.fail(f"{child.name} overran: {text}")
        elif policy == "restart" and not child.restart_requested:
            self.event("overrun", child.name, text + "; restarting")
            child.restart_requested, child.term_at = True, now
            child.proc.send_signal(signal.SIGTERM)
        elif policy in ("warn", "skip") and now - child.warned_at >= WARN_EVERY:
            child.warned_at = now
            self.event("overrun", child.name, text)

    def _check_timeouts(self, child: Child, now: float) -> None:
        if child.proc is None:
            return
        if child.restart_requested and now - child.term_at > TERM_TIMEOUT:
            child.proc.kill()                  # it did not stop on SIGTERM
        if not child.ready and now - child.started > self.launch.startup_timeout:
            self.fail(f"{child.name} not ready within {self.launch.startup_timeout:g} s")
        elif child.ready and not self.lockstep() and not child.stale and \
                now - child.last_seen > max(2.0, 3 * child.spec.period):
            child.stale = True
            self.event("stale", child.name, f"no heartbeat for {now - child.last_seen:.1f} s")

    def poll(self) -> None:
        """One round of watching: exits, heartbeats, due restarts, timeouts, status line."""
        now = self.monotonic()
        if self.hosts is not None:
            for kind, text in self.hosts.news(now):
                self.event(kind, "", text)
        for child in self.children.values():
            if child.proc is not None:
                rc = child.proc.poll()
                if rc is not None:
                    self._on_exit(child, rc, now)
            if child.proc is not None:
                self._read_heartbeat(child, now)
                self._check_timeouts(child, now)
            elif child.restart_at is not None and now >= child.restart_at and not self.finished():
                self._spawn(child, now)
        if now >= self._next_status:
            self._next_status = now + self.status_interval
            self.printer.status(self.status_text(now))
            self._report_bus_rejected(now)

    def _report_bus_rejected(self, now: float) -> None:
        """An event (at most every WARN_EVERY s) when the supervisor's own bus dropped more bad
        input since the last one."""
        rejected = self.bus.rejected
        if rejected > self._bus_rejected and now - self._bus_rejected_at >= WARN_EVERY:
            self._bus_rejected, self._bus_rejected_at = rejected, now
            self.event("bus_rejected", "", f"the supervisor dropped {rejected} bad bus items so "
                       "far (malformed or foreign descriptors, segments, records)")

    def status_text(self, now: float) -> str:
        if self.lockstep():
            sim, ticking = self.sim_now * 1e-9, now - self.t_ticks
            clock = f"sim {sim:.1f}s ({sim / ticking if ticking > 0 else 0:.1f}x real time)"
        else:
            clock = f"{now - self.t_start:.1f}s"
        nodes = [node_summary(c.name, c.status, c.stale, self.lockstep())
                 for c in self.children.values()]
        return status_line(self.launch.name, clock, nodes)

    # --- the run -----------------------------------------------------------------------------
    def run(self) -> int:
        """Start every node, run to the end (duration, Ctrl-C or failure), stop in order."""
        self.t_start = self.monotonic()
        mode = "lockstep" if self.lockstep() else "wall"
        self.event("start", "", f"run {self.run_id}: {len(self.children)} nodes, {mode} clock")
        self.clock_texts = self.hosts.clock_offsets() if self.hosts is not None else []
        for text in self.clock_texts:
            self.event("clock", "", text)
        try:
            self.start()
            if self.lockstep():
                self._run_lockstep()
            else:
                self._run_wall()
        finally:
            self.shutdown()
        return self.exit_code

    def start(self) -> None:
        """Spawn every node."""
        for child in self.children.values():
            self._spawn(child, self.monotonic())

    def _sleep(self) -> None:
        time.sleep(self.poll_interval)

    def _run_wall(self) -> None:
        duration = self.launch.duration
        while not self.finished():
            self.poll()
            if duration is not None and self.monotonic() - self.t_run >= duration:
                return
            self._sleep()

    def _wait_ready(self, names: list[str]) -> bool:
        while not self.finished():
            if all(self.children[n].ready for n in names):
                return True
            self.poll()
            self._sleep()
        return False

    def _run_lockstep(self) -> None:
        schedule = LockstepSchedule([(n.name, n.period) for n in self.launch.nodes])
        end = None if self.launch.duration is None else round(self.launch.duration * 1e9)
        if not self._wait_ready(list(self.children)):
            return
        self.t_ticks = self.monotonic()
        while not self.finished():
            t, name = schedule.peek()
            if end is not None and t >= end:
                return
            if not self._tick(name, t):
                return
            schedule.pop()

    def _tick(self, name: str, t: int) -> bool:
        """Tick one node at sim time t and wait for its reply (re-tick after a restart)."""
        child = self.children[name]
        while self._wait_ready([name]):
            self._release(t)
            rec = CONTROL.zeros()
            rec["kind"], rec["now"] = TICK, t
            put_seqs(rec, self.seqs)
            self.sim_now = t
            request = self.control_pubs[name].publish(rec, stamp=t)
            reply = self._wait_reply(child, request)
            if reply is not None:
                self._published(child, t, reply)
                return True
        return False

    def _published(self, child: Child, t: int, reply: dict[str, int]) -> None:
        """Book the seqs a node replied with after its tick at t: visible at once, or after
        the node's latency (the records of topic stay in flight until then)."""
        delay = round(child.spec.latency * 1e9)
        for topic, seq in reply.items():
            if seq != self.published.get(topic):
                self.published[topic] = seq
                if delay > 0:
                    self.in_flight.setdefault(topic, collections.deque()).append((t + delay, seq))
                else:
                    self.seqs[topic] = seq
        child.topics.update(reply)

    def _release(self, t: int) -> None:
        """Make visible every record in flight whose latency has passed at time t."""
        for topic, flight in self.in_flight.items():
            while flight and flight[0][0] <= t:
                self.seqs[topic] = flight.popleft()[1]

    def _wait_reply(self, child: Child, request: int, timeout: float | None = None
                    ) -> dict[str, int] | None:
        """The topic seqs of the reply to ``request``; None if the node died or we stop."""
        sub = self.done_subs[child.name]
        deadline = None if timeout is None else self.monotonic() + timeout
        while True:
            now = self.monotonic()
            if now >= self._next_poll:        # every poll_interval, however fast ticks are
                self._next_poll = now + self.poll_interval
                if not self.stopping:
                    self.poll()
                    if child.proc is None or self.finished():
                        return None
                elif child.proc is None or child.proc.poll() is not None:
                    return None
            rec = sub.latest()
            if rec is not None and int(rec["request"]) == request:
                return get_seqs(rec)
            if deadline is not None and now >= deadline:
                return None
            sub.wait(self.poll_interval)

    # --- stopping ----------------------------------------------------------------------------
    def safe_stop(self) -> None:
        """Tell every live actuator to hold and wait (bounded) for each to confirm."""
        for child in self.children.values():
            if child.spec.role != "actuator" or child.proc is None or not child.ready:
                continue
            request = self._control(child.name, SAFE_STOP)
            ok = self._wait_reply(child, request, SAFE_STOP_TIMEOUT) is not None
            self.event("safe_stop", child.name, "holding" if ok else "no confirmation")

    def _terminate(self, group: list[Child]) -> None:
        live = [c for c in group if c.proc is not None]
        for child in live:
            child.proc.send_signal(signal.SIGTERM)
        deadline = self.monotonic() + TERM_TIMEOUT
        for child in live:
            try:
                child.proc.wait(timeout=max(0.0, deadline - self.monotonic()))
            except subprocess.TimeoutExpired:
                self.event("kill", child.name, f"no exit {TERM_TIMEOUT:g} s after SIGTERM")
                child.proc.kill()
                child.proc.wait()
            if _local(child.proc):
                shm.remove_segments(self.run_id, child.proc.pid)
            child.proc = None

    def kill_all(self) -> None:
        """SIGKILL every live node now (a second Ctrl-C)."""
        self.stopping = True
        for child in self.children.values():
            if child.proc is not None and child.proc.poll() is None:
                child.proc.kill()

    def shutdown(self) -> None:
        """Safe stop, then stop every process (others first, actuators last)."""
        self.stopping = True
        try:
            self.safe_stop()
        finally:
            children = list(self.children.values())
            self._terminate([c for c in children if c.spec.role == "node"])
            self._terminate([c for c in children if c.spec.role == "actuator"])
            reason = self.failure or ("interrupted" if self.stop_requested else "completed")
            self.printer.status(self.status_text(self.monotonic()), force=True)
            self.printer.finish()
            self._report_bus_rejected(float("inf"))
            self.event("stop", "", reason)
            if self.hosts is not None:     # what lost hosts saw, once they are back
                self.hosts.settle(lambda kind, text: self.event(kind, "", text))
            # Recorders last, so the final heartbeats and the stop event are in the log.
            recorders = [c for c in children if c.spec.role == "recorder"]
            if any(c.proc is not None for c in recorders):
                time.sleep(RECORDER_GRACE)
            self._terminate(recorders)
