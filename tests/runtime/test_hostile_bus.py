"""Hostile bus input (real zenoh sessions, real shared memory, real doorbells): every mutated
segment header, network record and announcement is dropped and counted, never an exception;
whatever a doorbell holds only makes its owner look; a doorbell that is not one is never
rung; what a subscriber keeps stays bounded. Seeded, fixed case counts.

A run of real node processes under attack: test_hostile_procs.py.
"""

from __future__ import annotations

import json
import os
import random
import threading
import uuid
from pathlib import Path

import numpy as np
import pytest
from mutate import mutate, write_private
from waiting import until

from inhand.core import messages as m
from inhand.core.errors import UserError
from inhand.runtime import bus as busmod
from inhand.runtime import doorbell, shm
from inhand.runtime.bus import Bus, free_endpoint

JS = m.joint_state(4)
CASES = 2000
FIXED = 16          # envelope bytes before seq, stamp, slot (which a reader never trusts)


def _run_id() -> str:
    return "t" + uuid.uuid4().hex[:10]


@pytest.fixture
def pair():
    """A publisher and a latest-value subscriber of one bus (shared memory), one record in."""
    bus = Bus(_run_id())
    try:
        pub = bus.publisher("joint_state", JS)
        sub = bus.subscriber("joint_state", JS)
        assert pub.wait_for_subscribers(1, 10.0)
        pub.loan()["q"] = 1.0
        pub.publish()
        until(lambda: sub.latest() is not None)
        yield bus, pub, sub
    finally:
        bus.close()
        shm.remove_segments(bus.run_id)


def _still_delivers(pub, sub, value: float) -> None:
    pub.loan()["q"] = value
    pub.publish()
    until(lambda: (rec := sub.latest()) is not None and rec["q"][0] == value)


def test_whatever_a_doorbell_holds_only_makes_its_subscriber_look(pair) -> None:
    """Another process of the user writes anything into a subscriber's doorbell (its word and
    flag) and rings it while the publisher publishes: the subscriber waits and reads without an
    exception, counts nothing, hands out only the publisher's records, in order, and the
    publisher rings it on."""
    bus, pub, sub = pair
    rng = random.Random(17)
    other = doorbell.Doorbell.open(sub.bell.path)        # as another process maps it
    image = memoryview(other._mm)
    stop = threading.Event()

    def scribble() -> None:
        while not stop.is_set():
            at = rng.randrange(doorbell.BELL_BYTES - 3)
            image[at:at + 4] = rng.randbytes(4)
            if rng.random() < 0.3:
                other.ring()

    thread = threading.Thread(target=scribble, daemon=True)
    thread.start()
    seqs = []
    try:
        for case in range(CASES // 4):
            if case % 3 == 0:
                pub.loan()["q"] = float(case)
                pub.publish()
            sub.wait(0.002)                      # returns early or late: never raises
            rec = sub.latest()
            seqs.append(int(rec["header"]["seq"]))
            assert rec["q"][0] == (rec["header"]["seq"] - 2) * 3 or rec["header"]["seq"] == 1
    finally:
        stop.set()
        thread.join()
        image.release()
    assert sub.rejected == 0 and bus.rejected == 0
    assert seqs == sorted(seqs) and seqs[-1] == pub.seq
    _still_delivers(pub, sub, 7.0)


def test_mutated_segment_headers_are_refused_or_mapped_within_the_file() -> None:
    run = _run_id()
    writer = shm.WriterSegment(shm.segment_name(run, 1, 1), JS.itemsize, 8)
    try:
        slot = writer.acquire()
        writer.commit(slot, 1, 5)
        image = (shm.SHM_DIR / writer.name).read_bytes()
        name = shm.segment_name(run, 2, 1)
        path = shm.SHM_DIR / name
        rng = random.Random(23)
        fds = len(os.listdir("/proc/self/fd"))
        mapped = 0
        for _ in range(CASES):
            data = mutate(image[:shm.HEADER_BYTES], rng)[:shm.HEADER_BYTES] + \
                image[shm.HEADER_BYTES:]
            if rng.random() < 0.2:
                data = data[:rng.randrange(len(data))]
            write_private(path, data)
            try:
                seg = shm.ReaderSegment(name)
            except shm.SegmentError:
                continue
            mapped += 1
            try:
                assert 1 <= seg.slots <= shm.MAX_SLOTS
                assert shm.HEADER_BYTES + seg.slots * seg.stride <= len(data)
                for gen, s in seg.fresh(0):
                    if seg.pin(s, gen):
                        if seg.size == JS.itemsize:
                            assert seg.view(s, JS.dtype)["header"]["seq"] == gen
                        seg.unpin(s)
                seg.pin(seg.last()[0])          # any slot number: pinned or refused
            finally:
                seg.close()
        path.unlink()
        assert len(os.listdir("/proc/self/fd")) == fds   # no descriptor leaked
        assert 0 < mapped < CASES // 2
    finally:
        writer.close()


def test_bad_segments_named_by_announcements_are_counted(pair) -> None:
    """Through a subscriber: the 2^32-1 slot header of the attack, then mutated ones, each
    announced on zenoh as a publisher of the subscriber's topic and type: mapped within the
    file, or refused, counted and taken over the network path instead."""
    bus, pub, sub = pair
    (real,) = sub.segments
    image = (shm.SHM_DIR / real).read_bytes()
    fp = JS.fingerprint()
    huge = bytearray(image)
    huge[8:12] = (2**32 - 1).to_bytes(4, "little")
    rng = random.Random(29)
    live, tokens = bus.session.liveliness(), []
    try:
        for case in range(50):
            name = shm.segment_name(bus.run_id, 4242, case + 1)
            write_private(shm.SHM_DIR / name, bytes(huge) if case == 0 else
                          mutate(image[:shm.HEADER_BYTES], rng)[:64] + image[64:])
            before = sub.rejected
            tokens.append(live.declare_token(
                f"inhand/{bus.run_id}/@pub/{bus.host}/{name}/{fp}/joint_state"))
            until(lambda name=name: (sub.latest(), name in sub.segments or
                                     name in sub.unservable)[1])
            assert (name in sub.segments) != (sub.rejected == before + 1), case
            if case == 0:
                assert name not in sub.segments
        assert sub.unservable and set(sub._net_subs) == {"joint_state"}
        _still_delivers(pub, sub, 9.0)
    finally:
        for token in tokens:
            token.undeclare()
        shm.remove_segments(bus.run_id, 4242)


def test_mutated_network_records_are_dropped_and_counted() -> None:
    run = _run_id()
    hub = Bus(run, listen=free_endpoint())
    node = Bus(run, connect=hub.listen, shm=False)
    captured: list[bytes] = []
    tap = hub.session.declare_subscriber(hub.key("joint_state"),
                                         lambda s: captured.append(s.payload.to_bytes()))
    try:
        pub = hub.publisher("joint_state", JS)
        sub = node.subscriber("joint_state", JS, queue=4096)
        recorded: list[np.ndarray] = []
        everything = node.subscribe_all(lambda t, mt, rec: recorded.append(rec.copy()))
        assert pub.wait_for_subscribers(2, 10.0)
        pub.loan()["q"] = 1.0
        pub.publish()
        until(lambda: captured and sub.take())
        good = captured[0]
        rng = random.Random(31)
        bad = 0
        for _ in range(CASES):
            data = mutate(good, rng)
            bad += data[:FIXED] != good[:FIXED] or len(data) != len(good)
            hub.session.put(hub.key("joint_state"), data)
        # a last, valid record from a publisher not announced (yet): it arrives after them all
        last = JS.zeros()
        last["q"] = 42.0
        seg = shm.segment_name(run, 4242, 1)
        hub.session.put(hub.key("joint_state"), busmod._pack(
            busmod._INLINE, bytes.fromhex(JS.fingerprint()), 1, 0, 0, seg, "joint_state")
            + last.tobytes())
        received: list[np.ndarray] = []
        until(lambda: received.extend(sub.take()) or any(r["q"][0] == 42.0 for r in received))
        assert bad > CASES // 2
        assert bad <= sub.rejected <= CASES          # every bad one counted, nothing else
        until(lambda: any(r["q"][0] == 42.0 for r in recorded))
        assert bad <= everything.rejected <= CASES
        assert all(r.dtype == JS.dtype for r in [*received, *recorded])
        assert len(sub.delivered) <= busmod.MAX_EARLY + 1 and len(sub._early) <= busmod.MAX_EARLY
        assert len(sub._queued) <= busmod.MAX_EARLY + 1
    finally:
        tap.undeclare()
        node.close()
        hub.close()


def test_stray_announcements_are_counted_and_bounded(pair) -> None:
    """Tokens on zenoh: a malformed one, one of another type that no type query confirms
    (no error), and more publishers than a subscriber follows."""
    bus, pub, sub = pair
    live = bus.session.liveliness()
    fp = JS.fingerprint()
    base = f"inhand/{bus.run_id}/@pub"
    tokens = [live.declare_token(f"{base}/net/not_a_segment/{fp}/joint_state"),
              live.declare_token(f"{base}/net/{shm.segment_name(bus.run_id, 1, 1)}/"
                                 f"{'0' * 16}/joint_state")]
    tokens += [live.declare_token(f"{base}/net/{shm.segment_name(bus.run_id, 7, i)}/{fp}/"
                                  "joint_state") for i in range(1, busmod.MAX_PUBLISHERS + 11)]
    try:
        def counted() -> bool:
            sub.latest()                     # never raises: no TypeMismatch from a stray token
            return sub.rejected >= 2 + 11
        until(counted)
        assert sub.rejected == 2 + 11 and len(sub.announced) == busmod.MAX_PUBLISHERS
        _still_delivers(pub, sub, 3.0)
    finally:
        for token in tokens:
            token.undeclare()


@pytest.mark.parametrize("how", ["mode 0644", "symlink", "fifo", "short", "long"])
def test_a_doorbell_that_is_not_one_is_counted_and_never_rung(pair, how: str) -> None:
    """A subscriber announcement naming a file in the doorbells' directory that is not a
    doorbell (another mode, a symlink to a doorbell, a FIFO, another size): the publisher
    counts it once, never maps it, and serves its real subscriber on."""
    bus, pub, sub = pair
    name = f"{os.getpid()}x{10**12 + len(how)}"
    path = Path(bus.access.bell_path(name))
    size = {"short": 8, "long": 4096}.get(how, doorbell.BELL_BYTES)
    if how == "symlink":
        path.symlink_to(sub.bell.path)
    elif how == "fifo":
        os.mkfifo(path, 0o600)
    else:
        write_private(path, bytes(size))
        if how == "mode 0644":
            path.chmod(0o644)
    token = bus.session.liveliness().declare_token(
        f"inhand/{bus.run_id}/@sub/{bus.host}/{name}/joint_state")
    try:
        until(lambda: pub.subscribers == 2)
        assert pub.rejected == 1 and bus.rejected == 1
        assert [b.path for b in pub._peers] == [sub.bell.path]    # only the real one is rung
        _still_delivers(pub, sub, 5.0)
        if how in ("mode 0644", "short", "long"):
            assert path.read_bytes() == bytes(size)                 # never rung
    finally:
        token.undeclare()
        path.unlink()


def test_publishers_bound_and_count_subscriber_announcements(pair) -> None:
    bus, pub, _ = pair
    live = bus.session.liveliness()
    base = f"inhand/{bus.run_id}/@sub"
    tokens = [live.declare_token(f"{base}/net/../joint_state"),
              live.declare_token(f"{base}/h!/1x1/joint_state")]
    try:
        until(lambda: pub.rejected == 2)
        assert pub.subscribers == 1 and bus.rejected == 2
    finally:
        for token in tokens:
            token.undeclare()


def test_type_descriptions_from_elsewhere_are_checked() -> None:
    good = JS.describe()
    rng = random.Random(37)
    text = json.dumps(good).encode()
    refused = 0
    for _ in range(500):
        try:
            d = json.loads(mutate(text, rng))
        except (ValueError, RecursionError):
            continue
        try:
            mtype = m.MessageType.from_description(d)
        except UserError:
            refused += 1
            continue
        assert mtype.itemsize <= m.MAX_RECORD_BYTES
        assert all(mtype.dtype[n].base.kind in "biufSV" for n in mtype.dtype.names)
    assert refused > 0
    for bad in ({"name": "x", "fields": [{"name": "header", "dtype": "|O"}]},
                {"name": "x", "fields": []}, {"name": "x", "fields": "abc"}, [1, 2],
                {"name": "x", "fields": [*good["fields"], {"name": "big", "dtype": "<f8",
                                                           "shape": [1 << 30]}]}):
        with pytest.raises(UserError):
            m.MessageType.from_description(bad)
