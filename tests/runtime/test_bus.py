"""The bus inside one process (real zenoh sessions, real shared memory): API semantics.

Across processes: test_bus_procs.py.
"""

import os
import time
import uuid
from pathlib import Path

import numpy as np
import pytest

from inhand.core import messages as m
from inhand.core.errors import UserError
from inhand.runtime import shm
from inhand.runtime.bus import Bus, TypeMismatch, free_endpoint

JS = m.joint_state(4)
WAIT = 5.0   # s: generous upper bound, never a timing assertion


def _run_id() -> str:
    return "t" + uuid.uuid4().hex[:10]


def _segments(run_id: str) -> list[str]:
    return sorted(p.name for p in Path("/dev/shm").glob(f"inhand.{run_id}.*"))


@pytest.fixture(params=[True, False], ids=["shm", "net"])
def bus(request: pytest.FixtureRequest):
    b = Bus(_run_id(), shm=request.param)
    try:
        yield b
    finally:
        b.close()
    assert _segments(b.run_id) == []


def test_latest_value_loan_publish(bus: Bus) -> None:
    pub = bus.publisher("joint_state", JS)
    sub = bus.subscriber("joint_state", JS)
    assert sub.latest() is None and pub.seq == 0
    for i in range(1, 4):
        rec = pub.loan()
        rec["q"] = [i, 2 * i, 3 * i, 4 * i]
        assert pub.publish(stamp=1000 + i) == i
    assert sub.wait_for_seq(3, WAIT)
    rec = sub.latest()
    assert rec["header"]["seq"] == 3 and rec["header"]["stamp"] == 1003
    assert rec["q"].tolist() == [3.0, 6.0, 9.0, 12.0]
    assert not rec.flags.writeable
    with pytest.raises(ValueError):
        rec["q"][0] = 1.0
    assert not sub.wait(0.05)          # nothing newer than what latest() handed out
    assert sub.take() == []


def test_publish_existing_array_copies_it(bus: Bus) -> None:
    pub = bus.publisher("joint_state", JS)
    sub = bus.subscriber("joint_state", JS)
    rec = JS.zeros()
    rec["dq"] = 7.0
    pub.publish(rec)
    rec["dq"] = 8.0                     # after publish: must not show on the bus
    assert sub.wait_for_seq(1, WAIT)
    assert sub.latest()["dq"].tolist() == [7.0] * 4
    with pytest.raises(UserError, match="dtype"):
        pub.publish(m.joint_state(5).zeros())
    with pytest.raises(UserError, match="loan"):
        bus.publisher("other", JS).publish()
    pub.close()
    with pytest.raises(UserError, match="closed"):
        pub.publish(rec)


def test_queued_mode_keeps_every_record_in_order(bus: Bus) -> None:
    pub = bus.publisher("events", m.event())
    sub = bus.subscriber("events", m.event(), queue=50)
    assert pub.wait_for_subscribers(1, WAIT) and pub.subscribers == 1
    for i in range(20):
        rec = pub.loan()
        rec["text"] = f"n{i}".encode()
        pub.publish()
    assert sub.wait_for_seq(20, WAIT)             # queued mode: seq 20 is in the queue now
    got = sub.take()
    assert [int(r["header"]["seq"]) for r in got] == list(range(1, 21))
    assert [r["text"].item().decode() for r in got] == [f"n{i}" for i in range(20)]
    assert sub.latest()["header"]["seq"] == 20


def test_queue_keeps_only_the_newest_n(bus: Bus) -> None:
    pub = bus.publisher("events", m.event())
    sub = bus.subscriber("events", m.event(), queue=3)
    assert pub.wait_for_subscribers(1, WAIT)
    for _ in range(10):
        pub.publish(m.event().zeros())
    assert sub.wait_for_seq(10, WAIT)
    assert [int(r["header"]["seq"]) for r in sub.take()] == [8, 9, 10]


def test_shm_view_is_zero_copy_and_stays_valid_until_next_latest() -> None:
    b = Bus(_run_id())
    try:
        pub = b.publisher("joint_state", JS)
        sub = b.subscriber("joint_state", JS)
        pub.loan()["q"] = 1.0
        pub.publish()
        assert sub.wait_for_seq(1, WAIT)
        view = sub.latest()
        assert isinstance(view.base, np.ndarray) or view.base is not None
        assert not view.flags.owndata                     # a view, not a copy
        for i in range(2, 40):                            # many times around the ring
            pub.loan()["q"] = float(i)
            pub.publish()
        assert view["q"].tolist() == [1.0] * 4 and view["header"]["seq"] == 1
        assert pub.dropped == 0
        assert sub.wait_for_seq(39, WAIT)
        newest = sub.latest()
        assert newest["header"]["seq"] == 39 and newest["q"][0] == 39.0
        assert _segments(b.run_id) == [shm.segment_name(b.run_id, os.getpid(), _index(b))]
    finally:
        b.close()
    assert _segments(b.run_id) == []


def _index(b: Bus) -> int:
    (seg,) = _segments(b.run_id)
    return shm.parse_name(seg)[2]


def test_late_subscriber_gets_the_latest_record() -> None:
    b = Bus(_run_id())
    try:
        pub = b.publisher("object_pose", m.object_pose())
        for i in range(5):
            pub.loan()["position"] = [i, 0, 0]
            pub.publish()
        sub = b.subscriber("object_pose", m.object_pose())
        assert sub.wait_for_seq(5, WAIT)
        assert sub.latest()["position"][0] == 4.0
    finally:
        b.close()


def test_type_mismatch_is_a_clear_user_error(bus: Bus) -> None:
    bus.publisher("joint_state", JS)
    with pytest.raises(TypeMismatch, match=r"'joint_state'.*joint_state.*fields that differ: q"):
        bus.subscriber("joint_state", m.joint_state(5))
    assert issubclass(TypeMismatch, UserError)


def test_type_mismatch_when_publisher_comes_later(bus: Bus) -> None:
    sub = bus.subscriber("pose", m.object_pose())
    pub = bus.publisher("pose", m.goal())
    pub.publish(m.goal().zeros())
    with pytest.raises(TypeMismatch, match="goal"):
        for _ in range(50):
            sub.wait(0.1)
            sub.latest()


def test_nonfinite_records_are_published_and_counted(bus: Bus) -> None:
    pub = bus.publisher("joint_state", JS)
    sub = bus.subscriber("joint_state", JS)
    rec = JS.zeros()
    pub.publish(rec)
    rec["dq"][2] = np.nan
    pub.publish(rec)
    rec["dq"][2] = 0.0
    rec["effort"][0] = np.inf
    pub.publish(rec)
    assert pub.nonfinite == 2
    assert sub.wait_for_seq(3, WAIT) and np.isinf(sub.latest()["effort"][0])


def test_subscribe_all_delivers_topic_type_and_record(bus: Bus) -> None:
    seen: list[tuple[str, str, int, float]] = []
    allsub = bus.subscribe_all(lambda t, mt, r: seen.append(
        (t, mt.name, int(r["header"]["seq"]), float(r["q"][0]) if "q" in mt.dtype.names else 0)))
    pub = bus.publisher("joint_state", JS)
    status = bus.publisher("status/planner", m.status())
    deadline = time.monotonic() + WAIT
    while not {s[0] for s in seen} >= {"joint_state", "status/planner"} and \
            time.monotonic() < deadline:
        pub.loan()["q"] = 2.5
        pub.publish()
        status.publish(m.status().zeros())
        time.sleep(0.01)
    assert ("joint_state", "joint_state") in {s[:2] for s in seen}
    assert ("status/planner", "status") in {s[:2] for s in seen}
    assert all(s[3] == 2.5 for s in seen if s[0] == "joint_state")
    allsub.close()


def test_bad_names_are_user_errors() -> None:
    with pytest.raises(UserError, match="run id"):
        Bus("bad/run")
    b = Bus(_run_id())
    try:
        for topic in ["", "a//b", "*", "a b", "/x"]:
            with pytest.raises(UserError, match="topic"):
                b.publisher(topic, JS)
        b.publisher("x", JS)
        with pytest.raises(UserError, match="already"):
            b.publisher("x", JS)
        with pytest.raises(UserError, match="queue"):
            b.subscriber("x", JS, queue=-1)
    finally:
        b.close()
    with pytest.raises(UserError, match="closed"):
        b.subscriber("x", JS)


def test_remove_segments_by_run_and_pid() -> None:
    run = _run_id()
    names = [shm.segment_name(run, pid, 1) for pid in (111, 222)]
    for name in names:
        (Path("/dev/shm") / name).write_bytes(b"")
    other = _run_id()
    (Path("/dev/shm") / shm.segment_name(other, 111, 1)).write_bytes(b"")
    try:
        assert shm.remove_segments(run, 111) == [names[0]]
        assert shm.remove_segments(run) == [names[1]]
        assert _segments(run) == [] and len(_segments(other)) == 1
        assert shm.remove_segments("../etc") == []
    finally:
        shm.remove_segments(other)


def test_unopenable_segment_falls_back_to_the_network() -> None:
    """Two sessions on one host; the publisher's segment vanishes from /dev/shm before the
    subscriber can map it: the records still arrive, over zenoh's network transport."""
    run = _run_id()
    hub = Bus(run, listen=free_endpoint())
    node = Bus(run, connect=hub.listen)
    try:
        pub = hub.publisher("joint_state", JS)
        (seg,) = _segments(run)
        (Path("/dev/shm") / seg).unlink()            # the writer keeps its own mapping
        sub = node.subscriber("joint_state", JS)
        assert pub.wait_for_subscribers(1, WAIT)
        for i in range(200):
            pub.loan()["q"] = float(i)
            pub.publish()
            if sub.wait(0.05):
                break
        rec = sub.latest()
        assert rec is not None and rec["q"][0] == rec["header"]["seq"] - 1
        assert sub.segments == {} and seg in sub.unservable
    finally:
        node.close()
        hub.close()


def test_bad_endpoint_is_a_user_error() -> None:
    with pytest.raises(UserError, match="cannot open the bus"):
        Bus(_run_id(), connect="nonsense")


def test_restarted_publisher_is_followed(bus: Bus) -> None:
    """A publisher that goes away and comes back (a restarted node) starts again at seq 1; the
    subscriber follows it and keeps its last view of the old one until then."""
    sub = bus.subscriber("joint_state", JS)
    old = bus.publisher("joint_state", JS)
    assert old.wait_for_subscribers(1, WAIT)
    for _ in range(5):
        old.loan()["q"] = 1.0
        old.publish()
    assert sub.wait_for_seq(5, WAIT)
    assert sub.latest()["header"]["seq"] == 5
    old.close()
    new = bus.publisher("joint_state", JS)
    assert new.wait_for_subscribers(1, WAIT)
    new.loan()["q"] = 2.0
    new.publish()
    rec = sub.latest()
    deadline = time.monotonic() + WAIT
    while rec["q"][0] != 2.0 and time.monotonic() < deadline:
        sub.wait(0.1)
        rec = sub.latest()
    assert rec["q"][0] == 2.0 and rec["header"]["seq"] == 1
    assert sub.wait_for_seq(1, WAIT) and not sub.wait_for_seq(2, 0.1)   # follows the new one


@pytest.mark.parametrize("spin", [False, True], ids=["sleep", "spin"])
def test_a_waiting_subscriber_is_woken_by_its_doorbell_and_only_then_rung(spin: bool) -> None:
    """The subscriber's look at its segments every POLL s is put out of reach: only the
    publisher's ring can end its wait. A subscriber that is not waiting is not rung."""
    import threading

    from inhand.runtime import doorbell

    b = Bus(_run_id(), spin=spin)
    try:
        pub, sub = b.publisher("js", JS), b.subscriber("js", JS)
        assert pub.wait_for_subscribers(1, WAIT)
        sub.latest()
        sub.POLL = 3600.0
        waiting = {"armed": doorbell.SPINNING if spin else doorbell.SLEEPING}

        def publish_once_armed() -> None:
            deadline = time.monotonic() + WAIT
            while sub.bell._flag.value != waiting["armed"] and time.monotonic() < deadline:
                time.sleep(0.001)
            waiting["seen"] = sub.bell._flag.value
            pub.loan()["q"] = 4.0
            pub.publish()

        thread = threading.Thread(target=publish_once_armed)
        thread.start()
        woke = sub.wait(WAIT)
        thread.join()
        assert waiting["seen"] == waiting["armed"]   # it waited in the mode asked for
        assert woke and sub.latest()["q"][0] == 4.0
        word = sub.bell.value()
        pub.publish(JS.zeros())     # nobody waits: no ring (where the flag is trusted)
        assert (sub.bell.value() == word) == shm.ORDERED_STORES
        assert sub.bell._flag.value == doorbell.IDLE
        assert sub.latest()["header"]["seq"] == 2
    finally:
        b.close()


def test_spin_holds_no_worker_thread() -> None:
    """``spin`` busy-polls only in the caller's own waits: a queued subscriber's worker thread
    sleeps on its doorbell (spinning, it would hold the interpreter the node's loop needs)."""
    from inhand.runtime import doorbell

    b = Bus(_run_id(), spin=True)
    try:
        queued = b.subscriber("js", JS, queue=4)
        deadline = time.monotonic() + WAIT
        while queued.bell._flag.value == doorbell.IDLE and time.monotonic() < deadline:
            time.sleep(0.001)
        assert queued.bell._flag.value == doorbell.SLEEPING
    finally:
        b.close()


def test_a_doorbell_never_closed_is_removed_when_its_process_exits(tmp_path: Path) -> None:
    """An exception between a doorbell's creation and its endpoint's registration (a node
    host's StartInterrupted mid-construction) leaves an endpoint nothing closes: its file goes
    at the process's exit all the same (the node host's last atexit handler ends it with
    os._exit, and an agent's directory outlives the run)."""
    import subprocess
    import sys

    path = tmp_path / "1x1"
    code = ("import sys; from inhand.runtime.doorbell import Doorbell; "
            f"bell = Doorbell.create({str(path)!r}); print(bell.path, flush=True); "
            "raise KeyboardInterrupt")
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                          timeout=60)
    assert done.stdout.strip() == str(path), done.stderr
    assert done.returncode != 0 and not path.exists()
