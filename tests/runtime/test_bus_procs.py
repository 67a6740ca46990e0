"""The bus between real processes: a hub (the supervisor's bus, listen=) and children that
connect to it; shared memory and the network fallback; tearing, crashes, run isolation."""

import json
import os
import signal
import subprocess
import sys
import time
import uuid
from pathlib import Path

import pytest

from inhand.core import messages as m
from inhand.runtime import shm
from inhand.runtime.bus import Bus, TypeMismatch, free_endpoint

TIMEOUT = 60.0   # s: upper bound for a child, never a timing assertion

# One child program, several roles; prints one JSON line per result.
CHILD = r"""
import json, os, sys, time
import numpy as np
from inhand.core import messages as m
from inhand.runtime.bus import Bus

a = json.loads(sys.argv[1])
bus = Bus(a["run"], connect=a["connect"], shm=a["shm"])
n = a.get("n", 0)
blob = m.define("blob", [("data", "<f8", (a.get("size", 8),)), ("check", "<f8")])

def say(**kw):
    print(json.dumps(kw), flush=True)

if a["role"] == "pub":
    pub = bus.publisher("blob", blob)
    say(pid=os.getpid(), ready=pub.wait_for_subscribers(a.get("subs", 0), 30.0))
    half = a.get("size", 8) // 2
    for i in range(1, n + 1):
        rec = pub.loan()
        rec["data"][:half] = i          # in two steps: a torn read would show
        rec["data"][half:] = i
        rec["check"] = i * a.get("size", 8)
        pub.publish()
        if a.get("period"):
            time.sleep(a["period"])
    say(done=pub.seq, dropped=pub.dropped)
    if a.get("linger"):
        sys.stdin.read()                # the parent closes stdin (or kills us)
    if not a.get("no_close"):
        bus.close()
elif a["role"] == "sub":
    sub = bus.subscriber("blob", blob, queue=a.get("queue", 0))
    say(subscribed=True)
    verified = errors = held = held_ok = 0
    seqs = []
    deadline = time.monotonic() + a.get("seconds", 20.0)
    while time.monotonic() < deadline and (not seqs or seqs[-1] < n):
        if not sub.wait(0.2):
            continue
        for rec in (sub.take() if a.get("queue") else [sub.latest()]):
            seq = int(rec["header"]["seq"])
            if seqs and seq == seqs[-1] and not a.get("queue"):
                continue                    # latest() again without a newer record
            d = rec["data"]
            ok = d[0] == seq and (d == d[0]).all() and rec["check"] == seq * d.size
            verified += bool(ok)
            errors += not ok
            seqs.append(seq)
            if not a.get("queue") and a.get("hold") and seq % 25 == 0:
                # keep the view while the writer goes around the ring, then check it again
                if sub.wait_for_seq(seq + 40, 2.0):
                    held += 1
                    held_ok += bool((rec["data"] == seq).all() and rec["check"] == seq * d.size)
    backing = sub.latest()
    while isinstance(backing, np.ndarray):
        backing = backing.base
    backing = getattr(backing, "obj", backing)   # mmap: a view of the writer's shared memory
    say(verified=verified, errors=errors, held=held, held_ok=held_ok, seqs=seqs[:5] + seqs[-5:],
        count=len(seqs), unique=len(set(seqs)), ordered=seqs == sorted(seqs),
        zero_copy=type(backing).__name__ == "mmap", shm_segments=len(sub.segments),
        lost=sub.lost)
    bus.close()
"""


def _run_id() -> str:
    return "p" + uuid.uuid4().hex[:10]


def _segments(run_id: str) -> list[str]:
    return sorted(p.name for p in Path("/dev/shm").glob(f"inhand.{run_id}.*"))


class Children:
    """Child processes that are always cleaned up."""

    def __init__(self) -> None:
        self.procs: list[subprocess.Popen] = []

    def start(self, wrap: tuple[str, ...] = (), **args) -> subprocess.Popen:
        proc = subprocess.Popen([*wrap, sys.executable, "-c", CHILD, json.dumps(args)],
                                stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True)
        self.procs.append(proc)
        return proc

    @staticmethod
    def line(proc: subprocess.Popen) -> dict:
        text = proc.stdout.readline()
        assert text, f"child exited early with {proc.wait(TIMEOUT)}"
        return json.loads(text)

    def close(self) -> None:
        for proc in self.procs:
            if proc.poll() is None:
                proc.kill()
            proc.wait(TIMEOUT)
            for f in (proc.stdin, proc.stdout):
                if f is not None:
                    f.close()


@pytest.fixture
def hub():
    """The supervisor's side: a bus listening on a free loopback port."""
    run = _run_id()
    bus = Bus(run, listen=free_endpoint())
    kids = Children()
    try:
        yield bus, kids, {"run": run, "connect": bus.listen}
    finally:
        kids.close()
        bus.close()
        shm.remove_segments(run)


@pytest.mark.parametrize("pub_shm", [True, False], ids=["pub-shm", "pub-net"])
def test_shm_and_network_subscribers_across_processes(hub, pub_shm: bool) -> None:
    _, kids, base = hub
    n = 60
    subs = [kids.start(**base, role="sub", shm=flag, n=n) for flag in (True, False)]
    for s in subs:
        assert kids.line(s)["subscribed"]
    pub = kids.start(**base, role="pub", shm=pub_shm, n=n, subs=2, period=0.005)
    assert kids.line(pub)["ready"]
    results = [kids.line(s) for s in subs]
    assert kids.line(pub)["done"] == n
    for flag, r in zip((True, False), results, strict=True):
        assert r["errors"] == 0 and r["verified"] >= 1 and r["seqs"][-1] == n, r
        assert r["ordered"] and r["unique"] == r["count"]
        # zero copy exactly when both sides share memory
        assert r["zero_copy"] == (flag and pub_shm), json.dumps(r)
        assert r["shm_segments"] == (1 if flag and pub_shm else 0), r
    assert pub.wait(TIMEOUT) == 0
    assert _segments(base["run"]) == []


@pytest.mark.slow
def test_writer_never_tears_a_readers_view(hub) -> None:
    """A writer process hammers a 64 KB topic (filling each record in two steps) while two
    reader processes check every record they get, including views held across many writes."""
    _, kids, base = hub
    n, size = 3000, 8192
    readers = [kids.start(**base, role="sub", shm=True, n=n, size=size, hold=True, seconds=40)
               for _ in range(2)]
    queued = kids.start(**base, role="sub", shm=True, n=n, size=size, queue=64, seconds=40)
    for r in [*readers, queued]:
        assert kids.line(r)["subscribed"]
    pub = kids.start(**base, role="pub", shm=True, n=n, size=size, subs=3)
    assert kids.line(pub)["ready"]
    results = [kids.line(r) for r in [*readers, queued]]
    assert kids.line(pub)["done"] == n
    for r in results:
        assert r["errors"] == 0 and r["verified"] > 0 and r["seqs"][-1] == n, r
        assert r["ordered"] and r["unique"] == r["count"], r
    for r in results[:2]:
        assert r["zero_copy"] and r["held"] >= 1 and r["held_ok"] == r["held"], r
    assert pub.wait(TIMEOUT) == 0


def test_sigkill_leaves_segments_that_remove_segments_cleans(hub) -> None:
    _, kids, base = hub
    pub = kids.start(**base, role="pub", shm=True, n=5, linger=True)
    pid = kids.line(pub)["pid"]
    assert kids.line(pub)["done"] == 5
    mine = [s for s in _segments(base["run"]) if shm.parse_name(s)[1] == pid]
    assert len(mine) == 1
    os.kill(pid, signal.SIGKILL)
    pub.wait(TIMEOUT)
    assert _segments(base["run"]) == mine            # a killed process cannot clean up
    assert shm.remove_segments(base["run"], pid) == mine
    assert _segments(base["run"]) == []


def test_clean_exit_without_close_removes_segments(hub) -> None:
    _, kids, base = hub
    pub = kids.start(**base, role="pub", shm=True, n=3, no_close=True)
    assert kids.line(pub)["ready"] is True
    assert kids.line(pub)["done"] == 3
    assert pub.wait(TIMEOUT) == 0
    assert _segments(base["run"]) == []


@pytest.mark.slow
def test_two_runs_on_one_host_never_see_each_other(hub) -> None:
    _, kids, base = hub
    other = {**base, "run": _run_id()}
    stranger = kids.start(**other, role="sub", shm=True, n=10, seconds=3.0)
    friend = kids.start(**base, role="sub", shm=True, n=10)
    for s in (stranger, friend):
        assert kids.line(s)["subscribed"]
    pub = kids.start(**base, role="pub", shm=True, n=10, subs=1, period=0.01)
    assert kids.line(pub)["ready"]
    assert kids.line(friend)["seqs"][-1] == 10      # the same topic in the same run arrives
    assert kids.line(stranger)["count"] == 0         # ... and never in another run
    assert kids.line(pub)["done"] == 10
    assert _segments(other["run"]) == []


def test_type_mismatch_across_processes(hub) -> None:
    bus, kids, base = hub
    pub = kids.start(**base, role="pub", shm=True, n=1, linger=True)
    kids.line(pub)
    assert kids.line(pub)["done"] == 1
    right = m.define("blob", [("data", "<f8", (8,)), ("check", "<f8")])
    sub = bus.subscriber("blob", right)
    assert sub.wait_for_seq(1, TIMEOUT) and sub.latest()["check"] == 8.0
    # the publisher is known here now: a wrong type fails when it subscribes
    wrong = m.define("blob", [("data", "<f8", (9,)), ("check", "<f8")])
    with pytest.raises(TypeMismatch, match=r"'blob'.*fields that differ: data"):
        bus.subscriber("blob", wrong)


def test_subscribe_all_gets_every_record_of_another_process(hub) -> None:
    """The recorder's view: every record of a paced publisher in another process, in order."""
    bus, kids, base = hub
    got: list[tuple[str, str, int, float]] = []
    allsub = bus.subscribe_all(lambda t, mt, r: got.append(
        (t, mt.name, int(r["header"]["seq"]), float(r["check"]))))
    pub = kids.start(**base, role="pub", shm=True, n=50, subs=1, period=0.005, linger=True)
    assert kids.line(pub)["ready"]
    assert kids.line(pub)["done"] == 50
    deadline = time.monotonic() + TIMEOUT
    while len(got) < 50 and time.monotonic() < deadline:
        time.sleep(0.05)
    assert [g[2] for g in got] == list(range(1, 51))
    assert {g[:2] for g in got} == {("blob", "blob")}
    assert all(g[3] == g[2] * 8 for g in got)
    assert allsub.lost == 0


# A child with its own, empty /dev/shm (a private mount namespace, as in a container that
# shares the host's kernel and network but not its shared memory).
PRIVATE_SHM = ("unshare", "--mount", "sh", "-c", 'mount -t tmpfs tmpfs /dev/shm && exec "$@"', "-")


def _private_shm_works() -> bool:
    probe = subprocess.run([*PRIVATE_SHM, "true"], capture_output=True, timeout=30)
    return probe.returncode == 0


def test_subscriber_without_the_publishers_shared_memory_uses_the_network(hub) -> None:
    if not _private_shm_works():
        pytest.skip("cannot make a private /dev/shm here (needs unshare and mount rights)")
    _, kids, base = hub
    sub = kids.start(wrap=PRIVATE_SHM, **base, role="sub", shm=True, n=30)
    assert kids.line(sub)["subscribed"]
    pub = kids.start(**base, role="pub", shm=True, n=30, subs=1, period=0.005)
    assert kids.line(pub)["ready"]
    r = kids.line(sub)
    assert r["errors"] == 0 and r["seqs"][-1] == 30 and r["ordered"], r
    assert not r["zero_copy"] and r["shm_segments"] == 0, r
    assert kids.line(pub)["done"] == 30


# Ping-pong between two processes that only their doorbells wake (their periodic look at the
# segments is an hour away): a ring lost in the window between a subscriber's last look and its
# sleep leaves a wait asleep for its whole timeout (the answer was there after microseconds),
# counted as a stall. (A hang detector, not a timing goal: a wait of 5 s is never a slow ring.)
PING_PONG = r"""
import json, random, sys, time
from inhand.core import messages as m
from inhand.runtime.bus import Bus

a = json.loads(sys.argv[1])
bus = Bus(a["run"], connect=a["connect"], spin=a["spin"])
mine, theirs = ("ping", "pong") if a["role"] == "ping" else ("pong", "ping")
pub, sub = bus.publisher(mine, m.joint_state(4)), bus.subscriber(theirs, m.joint_state(4))
sub.POLL = 3600.0
rng = random.Random(a["role"])
print(json.dumps({"ready": pub.wait_for_subscribers(1, 30.0)}), flush=True)
stalls = 0

def answered(i):
    start = time.monotonic()
    return sub.wait_for_seq(i, a["timeout"]) and time.monotonic() - start < a["timeout"]

for i in range(1, a["n"] + 1):
    if a["role"] == "pong":
        stalls += not answered(i)
    end = time.perf_counter_ns() + rng.randrange(0, 60_000)   # commit anywhere in their arming
    while time.perf_counter_ns() < end:
        pass
    pub.publish(m.joint_state(4).zeros())
    if a["role"] == "ping":
        stalls += not answered(i)
print(json.dumps({"stalls": stalls, "seq": pub.seq}), flush=True)
bus.close()
"""


@pytest.mark.slow
@pytest.mark.parametrize("spin", [False, True], ids=["sleep", "spin"])
def test_no_ring_is_lost_between_two_processes(hub, spin: bool) -> None:
    _, kids, base = hub
    n = 1000
    args = {**base, "spin": spin, "n": n, "timeout": 5.0}
    procs = []
    for role in ("pong", "ping"):
        proc = subprocess.Popen([sys.executable, "-c", PING_PONG,
                                 json.dumps({**args, "role": role})],
                                stdout=subprocess.PIPE, text=True)
        kids.procs.append(proc)
        procs.append(proc)
    for proc in procs:
        assert kids.line(proc)["ready"]
    for proc in procs:
        assert kids.line(proc) == {"stalls": 0, "seq": n}
        assert proc.wait(TIMEOUT) == 0
