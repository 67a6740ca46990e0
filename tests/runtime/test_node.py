"""The node loop in one process with a real Bus: heartbeats, counts, overruns, lockstep ticks;
the node's bus: declared topics only, remapped."""

import logging
import threading
import time
import uuid
from collections.abc import Callable
from typing import ClassVar

import numpy as np
import pytest
from waiting import WAIT, until

from inhand.core import messages
from inhand.core.errors import UserError
from inhand.runtime.bus import Bus
from inhand.runtime.clock import CONTROL, DONE, SAFE_STOP, START, TICK, Clock, make_clock, put_seqs
from inhand.runtime.node import (
    HOLDING,
    STOPPED,
    Declared,
    LoopConfig,
    Node,
    NodeBus,
    NodeContext,
    NodeRunner,
    TickStats,
)

JS = messages.joint_state(2)


class Probe(Node):
    """Publishes a joint_state per step (NaN when asked), counts rejects, may sleep."""

    inputs: ClassVar[dict[str, str]] = {"joint_command": "joint_command(2)"}
    outputs: ClassVar[dict[str, str]] = {"joint_state": "joint_state(2)"}

    def __init__(self, ctx: NodeContext) -> None:
        super().__init__(ctx)
        self.pub = ctx.bus.publisher("joint_state", JS)
        self.sub = ctx.bus.subscriber("joint_command", messages.joint_command(2))
        self.nows: list[int] = []
        self.seen: list[int] = []
        self.stall = ctx.params.get("stall", 0.0)
        self.nan = ctx.params.get("nan", False)
        self.held = 0

    def step(self, now: int) -> None:
        self.nows.append(now)
        cmd = self.sub.latest()
        self.seen.append(0 if cmd is None else int(cmd["header"]["seq"]))
        rec = self.pub.loan()
        rec["q"] = np.nan if self.nan else 1.0
        rec["dq"] = rec["effort"] = 0.0
        self.pub.publish()
        self.count("rejected")
        if self.stall:
            time.sleep(self.stall)

    def safe_stop(self) -> None:
        self.held += 1


def _runner(bus: Bus, clock: Clock, period: float, remap: dict | None = None,
            **params) -> tuple[Probe, NodeRunner, threading.Event]:
    node_bus = NodeBus(bus, clock, "probe", Probe.topics_for(params), remap)
    ctx = NodeContext(name="probe", run_id=bus.run_id, params=params, bus=node_bus,
                      clock=clock, log=logging.getLogger("test.probe"), period=period)
    node = Probe(ctx)
    stop = threading.Event()
    skip = params.get("skip", False)
    config = LoopConfig(period=period, budget=period, skip=skip, warmup=0, heartbeat=0.02)
    return node, NodeRunner(node, ctx, config, stop), stop


def _run_until(runner: NodeRunner, stop: threading.Event, cond: Callable[[], bool]
               ) -> threading.Thread:
    """Run the loop in a thread until ``cond()``, then stop it; returns the (joined) thread."""
    thread = threading.Thread(target=runner.run)
    thread.start()
    try:
        until(cond)
    finally:
        stop.set()
        thread.join(WAIT)
    return thread


def _status(sub) -> dict | None:
    rec = sub.latest()
    return None if rec is None else messages.status().to_dict(rec)


def test_tick_stats_percentiles_and_rate() -> None:
    stats = TickStats(window=4)
    for i in range(6):                    # the window keeps the last 4 ticks
        stats.add(start=i * 100_000_000, late=0.001 * i, exec_s=0.01 * i)
    s = stats.summary()
    assert s["exec_p50"] == pytest.approx(np.percentile([0.02, 0.03, 0.04, 0.05], 50))
    assert s["late_p99"] == pytest.approx(np.percentile([0.002, 0.003, 0.004, 0.005], 99))
    assert s["rate"] == pytest.approx(10.0)
    assert TickStats().summary()["rate"] == 0.0


def test_wall_loop_heartbeat_counts_and_clean_stop(bus: Bus) -> None:
    node, runner, stop = _runner(bus, make_clock("wall"), 0.005, nan=True)
    status = bus.subscriber("status/probe", messages.status())
    thread = _run_until(runner, stop, lambda: (_status(status) or {}).get("ticks", 0) >= 5)
    assert not thread.is_alive()
    final = _status(status)
    assert final["state"] == STOPPED and final["node"] == "probe"
    assert final["ticks"] == len(node.nows) and final["period"] == 0.005
    assert final["nonfinite"] == len(node.nows)          # every record held NaN
    assert final["rejected"] == len(node.nows)           # self.count("rejected") per step
    P = 5_000_000
    assert all(t % P == 0 for t in node.nows)            # step(now): period starts, absolute
    assert all(b > a for a, b in zip(node.nows, node.nows[1:], strict=False))
    sub = bus.subscriber("joint_state", JS)
    until(lambda: sub.latest() is not None)
    stamp = int(sub.latest()["header"]["stamp"])         # default stamp: the run clock's now
    assert node.nows[-1] <= stamp <= time.time_ns()


@pytest.mark.parametrize("skip", [False, True])
def test_overruns_counted_and_late_periods_skipped(bus: Bus, skip: bool) -> None:
    # each step sleeps 2.5 periods: it ends after the next two period starts
    node, runner, stop = _runner(bus, make_clock("wall"), 0.01, stall=0.025, skip=skip)
    _run_until(runner, stop, lambda: len(node.nows) >= 4)
    ticks = runner.counts.ticks
    assert runner.counts.overruns == ticks
    steps = np.diff(node.nows) // 10_000_000
    # default: run the newest passed period late (skip 1 of the 2 passed); skip: resume at the
    # next future period start (skip both): 3 periods later, or more when the machine is slow
    assert np.all(steps >= (3 if skip else 2))
    # skipped periods between the steps seen (+ those passed after the last step)
    assert runner.counts.skipped >= int(np.sum(steps - 1)) > 0


@pytest.mark.parametrize("trigger", [False, True])
@pytest.mark.parametrize("remap", [{}, {"joint_state": "probe/state",
                                       "joint_command": "probe/command"}])
def test_lockstep_ticks_wait_for_seqs_and_reply_with_published_seqs(bus: Bus, remap: dict,
                                                                    trigger: bool) -> None:
    # the seqs of the ticks and replies name the bus topics (remapped or not); a trigger
    # changes nothing under lockstep (no command is published between the ticks to release one)
    state, command = (remap.get(t, t) for t in ("joint_state", "joint_command"))
    node, runner, stop = _runner(bus, make_clock("lockstep"), 0.1, remap)
    if trigger:
        runner.config.trigger, runner.config.trigger_timeout = command, 0.05
    control = bus.publisher("control/probe", CONTROL)
    done = bus.subscriber("done/probe", DONE)
    cmd_pub = bus.publisher(command, messages.joint_command(2))
    status = bus.subscriber("status/probe", messages.status())
    thread = threading.Thread(target=runner.run)
    thread.start()

    def request(kind: int, now: int, seqs: dict) -> np.ndarray:
        rec = CONTROL.zeros()
        rec["kind"], rec["now"] = kind, now
        put_seqs(rec, seqs)
        seq = control.publish(rec, stamp=now)
        until(lambda: (r := done.latest()) is not None and int(r["request"]) == seq)
        return done.latest().copy()

    try:
        until(lambda: _status(status) is not None)      # ready
        for k in range(3):
            cmd_seq = cmd_pub.publish(cmd_pub.loan(), stamp=k)
            reply = request(TICK, k * 100_000_000, {command: cmd_seq, "other": 99})
            assert int(reply["n"]) == 1 and reply["topics"][0] == state.encode()
            assert int(reply["seqs"][0]) == k + 1
        reply = request(SAFE_STOP, 300_000_000, {})
        assert int(reply["kind"]) == SAFE_STOP and node.held == 1
        request(TICK, 300_000_000, {})                    # holding: no more steps
        until(lambda: _status(status)["state"] == HOLDING)
    finally:
        stop.set()
        thread.join(WAIT)
    assert node.nows == [0, 100_000_000, 200_000_000]
    assert node.seen == [1, 2, 3]         # each step saw exactly the command the tick required
    sub = bus.subscriber(state, JS)
    until(lambda: sub.latest() is not None)
    assert sub.latest()["header"]["stamp"] == 200_000_000  # stamps are simulated time
    assert runner.counts.overruns == 0 and runner.counts.untriggered == 0


def _feed(bus: Bus, stop: threading.Event, period: int, phase: int
          ) -> tuple[threading.Thread, dict]:
    """A thread publishing a joint_command at each multiple of ``period`` + ``phase`` [ns] of
    the wall clock until ``stop``; returns it and, by seq, when each publish() returned."""
    pub = bus.publisher("joint_command", messages.joint_command(2))
    done: dict[int, int] = {}

    def run() -> None:
        while not stop.wait((phase - time.time_ns()) % period * 1e-9):
            rec = pub.loan()
            rec["q_d"], rec["state_age"] = 0.0, 0.0
            seq = pub.publish(rec)
            done[seq] = time.time_ns()

    thread = threading.Thread(target=run)
    thread.start()
    return thread, done


@pytest.mark.parametrize("mode", ["sleep", "spin", "network"])
def test_a_triggered_wall_loop_steps_on_the_triggers_arrival(mode: str) -> None:
    # the probe (period 0.1 s, time-out 0.08 s) is triggered by joint_command, published 30 ms
    # after each of its ticks: a step waits for that one, not the one of the period before;
    # over shared memory (its doorbell, sleeping or spinning) or the network path (no shm)
    bus = Bus("t" + uuid.uuid4().hex[:10], spin=mode == "spin", shm=mode != "network")
    try:
        node, runner, stop = _runner(bus, make_clock("wall"), 0.1)
        runner.config.trigger, runner.config.trigger_timeout = "joint_command", 0.08
        status = bus.subscriber("status/probe", messages.status())
        feeder, done = _feed(bus, stop, 100_000_000, 30_000_000)
        try:
            _run_until(runner, stop, lambda: runner.counts.ticks - runner.counts.untriggered >= 4)
        finally:
            feeder.join(WAIT)
        assert _status(status)["untriggered"] == runner.counts.untriggered
        assert all(t % 100_000_000 == 0 for t in node.nows)     # step(now): the due tick
        # a step that started before its tick + the time-out was released by a trigger: the
        # command it saw was published after the tick (an untriggered step starts at the
        # time-out or later, whatever the machine's load; one published 70 ms before the tick
        # had arrived long before the loop woke for it)
        starts = runner.stats.start[:runner.counts.ticks]
        early = [(seq, now) for seq, now, start in zip(node.seen, node.nows, starts, strict=True)
                 if start < now + 80_000_000]
        assert early
        assert all(done[seq] >= now for seq, now in early)
    finally:
        bus.close()


def test_a_triggered_wall_loop_without_its_trigger_steps_on_the_time_out(bus: Bus) -> None:
    node, runner, stop = _runner(bus, make_clock("wall"), 0.05)
    runner.config.trigger, runner.config.trigger_timeout = "joint_command", 0.02
    _run_until(runner, stop, lambda: len(node.nows) >= 3)
    ticks = runner.counts.ticks
    assert ticks == runner.counts.untriggered == len(node.nows) and node.seen[0] == 0
    # each step started no earlier than its due tick + the time-out
    starts = runner.stats.start[:ticks]
    assert np.all(starts - np.array(node.nows) >= 20_000_000)


def test_a_triggered_step_that_ends_past_the_next_tick_within_a_period_skips_nothing(
        bus: Bus) -> None:
    # skip policy, no trigger published: each step starts on its 40 ms time-out and takes
    # 20 ms, so it ends after the next tick (50 ms) but within a period of its release: no
    # overrun, and the next period is not lost (it waits for its own trigger or time-out)
    node, runner, stop = _runner(bus, make_clock("wall"), 0.05, stall=0.02, skip=True)
    runner.config.trigger, runner.config.trigger_timeout = "joint_command", 0.04
    _run_until(runner, stop, lambda: len(node.nows) >= 4)
    # skipped periods only ever come with overruns (a loaded machine may make some)
    assert runner.counts.overruns > 0 or \
        (runner.counts.skipped == 0 and np.all(np.diff(node.nows) == 50_000_000))


def test_a_trigger_the_node_does_not_subscribe_is_a_user_error(bus: Bus) -> None:
    node, runner, _ = _runner(bus, make_clock("wall"), 0.05)
    runner.config.trigger, runner.config.trigger_timeout = "plan", 0.02
    with pytest.raises(UserError, match="its trigger 'plan' is not a topic it subscribes to "
                                        r"\(it subscribes to: joint_command\)"):
        runner.run()
    assert node.nows == []


def test_hosted_wall_loop_waits_for_start_then_safe_stop_holds(bus: Bus) -> None:
    node, runner, stop = _runner(bus, make_clock("wall"), 0.005)
    runner.config.wait_start = True
    control = bus.publisher("control/probe", CONTROL)
    done = bus.subscriber("done/probe", DONE)
    status = bus.subscriber("status/probe", messages.status())
    thread = threading.Thread(target=runner.run)
    thread.start()

    def send(kind: int) -> int:
        rec = CONTROL.zeros()
        rec["kind"] = kind
        return control.publish(rec)

    try:
        until(lambda: (r := status.latest()) is not None and r["header"]["seq"] >= 5)
        assert node.nows == []                    # heartbeating, but not stepping yet
        send(START)
        until(lambda: len(node.nows) >= 3)
        request = send(SAFE_STOP)
        until(lambda: (r := done.latest()) is not None and int(r["request"]) == request)
        steps = len(node.nows)
        until(lambda: _status(status)["state"] == HOLDING)
        hb = int(status.latest()["header"]["seq"])
        until(lambda: status.latest()["header"]["seq"] >= hb + 3)
        assert node.held == 1 and len(node.nows) == steps    # holding: no more steps
    finally:
        stop.set()
        thread.join(WAIT)


def test_node_bus_refuses_undeclared_topics(bus: Bus) -> None:
    clock = make_clock("lockstep")
    node_bus = NodeBus(bus, clock, "tracker", Declared(
        {"plan": "plan()", "status/*": "status()"},
        {"joint_command": "joint_command(2)", "tracker/reference": "tracker_reference(2)"}))
    with pytest.raises(UserError) as exc:
        node_bus.publisher("foo", JS)
    assert str(exc.value) == ("node 'tracker' does not declare output 'foo' "
                              "(declared: joint_command, tracker/reference)")
    with pytest.raises(UserError, match=r"does not declare input 'joint_command' \(declared: "
                                        r"plan, status/\*\)"):
        node_bus.subscriber("joint_command", messages.joint_command(2))   # an output only
    with pytest.raises(UserError, match="input 'statusx'"):
        node_bus.subscriber("statusx", messages.status())
    with pytest.raises(UserError, match=r"input '\*'"):
        node_bus.subscribe_all(lambda *_: None)
    node_bus.subscriber("status/sim", messages.status())               # the pattern's
    node_bus.publisher("joint_command", messages.joint_command(2))
    assert set(node_bus.subscribers) == {"status/sim"} and set(node_bus.publishers) == {
        "joint_command"}
    # the runner's own status/control/done topics are on the raw bus: exempt
    ctx = NodeContext(name="bare", run_id=bus.run_id, params={}, clock=clock,
                      bus=NodeBus(bus, clock, "bare", Declared()), log=logging.getLogger("t"))
    runner = NodeRunner(Node(ctx), ctx, LoopConfig(period=0.1, budget=0.1), threading.Event())
    assert runner.status_pub.topic == "status/bare"


def test_node_bus_remaps_declared_topics_to_bus_topics(bus: Bus) -> None:
    clock = make_clock("lockstep")
    node_bus = NodeBus(bus, clock, "probe", Probe.topics_for({}),
                       {"joint_state": "probe/state"})
    pub = node_bus.publisher("joint_state", JS)
    sub = bus.subscriber("probe/state", JS)
    assert set(node_bus.publishers) == {"probe/state"}
    pub.publish(pub.loan(), stamp=7)
    until(lambda: sub.latest() is not None)
    assert int(sub.latest()["header"]["stamp"]) == 7
    with pytest.raises(UserError, match="output 'probe/state'"):   # the bus name is no alias
        node_bus.publisher("probe/state", JS)


@pytest.mark.slow
def test_jitter_bench_runs_a_node_process_and_reports_figures() -> None:
    from inhand.bench.node import run_jitter

    figures = run_jitter(seconds=0.5)
    assert figures["ticks"] == 15 and figures["rate_hz"] == 30.0
    assert 0 <= figures["jitter_p50_us"] <= figures["jitter_p99_us"] <= figures["jitter_max_us"]
    assert figures["late_p50_us"] <= figures["late_p99_us"]
    assert figures["busy_neighbour"] == 1 and figures["realtime"] in (0, 1)
