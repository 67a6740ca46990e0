"""LoopbackBus against the real Bus: test_bus.py's checks of the API semantics that must agree
(latest value, queue, seq, a restarted publisher, type mismatch, NaN count, subscribe_all) run
here again on a LoopbackBus; then what only the loopback does (delivery within publish()) and a
NodeRunner keeping lockstep on it."""

from __future__ import annotations

import threading

import pytest

# test_bus.py's own tests, collected here with this module's `bus` fixture (a LoopbackBus)
from test_bus import (  # noqa: F401
    test_latest_value_loan_publish,
    test_nonfinite_records_are_published_and_counted,
    test_publish_existing_array_copies_it,
    test_queue_keeps_only_the_newest_n,
    test_queued_mode_keeps_every_record_in_order,
    test_restarted_publisher_is_followed,
    test_subscribe_all_delivers_topic_type_and_record,
    test_type_mismatch_is_a_clear_user_error,
    test_type_mismatch_when_publisher_comes_later,
)

from inhand.core import messages as m
from inhand.core.errors import UserError
from inhand.runtime.loopback import LoopbackBus

JS = m.joint_state(4)
WAIT = 5.0   # s: upper bound for a thread to finish, never a timing assertion


@pytest.fixture
def bus() -> LoopbackBus:
    b = LoopbackBus()
    yield b
    b.close()


def test_bad_input_and_a_closed_bus_are_user_errors(bus: LoopbackBus) -> None:
    bus.publisher("x", JS)
    bad = [("topic", bus.publisher, (t, JS)) for t in ["", "a//b", "*", "a b", "/x"]]
    bad += [("already", bus.publisher, ("x", JS)), ("queue", bus.subscriber, ("x", JS, -1)),
            ("MessageType", bus.subscriber, ("x", JS.dtype))]
    for match, method, args in bad:
        with pytest.raises(UserError, match=match):
            method(*args)
    bus.close()
    with pytest.raises(UserError, match="closed"):
        bus.subscriber("x", JS)


def test_loopback_delivers_within_publish() -> None:
    bus = LoopbackBus()
    pub = bus.publisher("joint_state", JS)
    latest, queued = bus.subscriber("joint_state", JS), bus.subscriber("joint_state", JS, 2)
    seen: list[int] = []
    bus.subscribe_all(lambda _t, _m, rec: seen.append(int(rec["header"]["seq"])))
    pub.loan()["q"] = 3.0
    pub.publish(stamp=5)
    # no wait: the record is there when publish() returns
    assert latest.latest()["q"][0] == 3.0 and len(queued.take()) == 1 and seen == [1]
    waiter = bus.subscriber("joint_state", JS)
    woke: list[bool] = []
    thread = threading.Thread(target=lambda: woke.append(waiter.wait(WAIT)))
    thread.start()                          # a waiting thread wakes on another's publish
    pub.publish(JS.zeros())
    thread.join(WAIT)
    assert woke == [True]


def test_a_node_runner_keeps_lockstep_on_the_loopback() -> None:
    """NodeBus + NodeRunner over a LoopbackBus, the runner in its thread: a tick carrying the
    seq of a joint_state is answered after the controller stepped on that record."""
    from nodectx import node_context

    from inhand.runtime.clock import CONTROL, DONE, TICK, get_seqs, put_seqs
    from inhand.runtime.demo import Controller
    from inhand.runtime.node import LoopConfig, NodeRunner

    bus, stop = LoopbackBus(), threading.Event()
    ctx = node_context(bus, Controller, "controller", n_joints=4, gain=0.5)
    runner = NodeRunner(Controller(ctx), ctx, LoopConfig(period=0.1, budget=0.1), stop)
    control = bus.publisher("control/controller", CONTROL)
    done = bus.subscriber("done/controller", DONE)
    state = bus.publisher("joint_state", JS)
    command = bus.subscriber("joint_command", m.joint_command(4))
    thread = threading.Thread(target=runner.run)
    thread.start()
    try:
        for k in range(1, 4):
            state.loan()["q"] = float(k)
            tick = CONTROL.zeros()
            tick["kind"], tick["now"] = TICK, k * 100_000_000
            put_seqs(tick, {"joint_state": state.publish(stamp=k)})
            request = control.publish(tick)
            while done.wait(WAIT) and int(done.latest()["request"]) != request:
                pass
            assert int(done.latest()["request"]) == request
            assert get_seqs(done.latest()) == {"joint_command": k}
            rec = command.latest()
            assert rec["q_d"].tolist() == [k / 2] * 4 and rec["header"]["stamp"] == k * 10**8
    finally:
        stop.set()
        thread.join(WAIT)
    assert not thread.is_alive() and ctx.clock.now() == 3 * 10**8
