"""A real run under attack: the supervisor and its node processes (the demo graph, the actuator
on zenoh's network path) receive hostile announcements (malformed, and of segments whose
header claims 2^32-1 slots), doorbells scribbled over and rung, and records shorter than their
type; every process keeps running, drops and counts them (the nodes' heartbeats, the
supervisor's bus), and the run ends cleanly (exit code 0)."""

from __future__ import annotations

import io
import os
import random
import threading
import time

import pytest
from mutate import write_private
from waiting import until

from inhand.core import messages as m
from inhand.runtime import bus as busmod
from inhand.runtime import doorbell, launchfile, shm
from inhand.runtime.bus import Bus
from inhand.runtime.session import open_session
from inhand.runtime.status import StatusPrinter
from inhand.runtime.supervisor import ProcessSpawner

RUN = """
name: hostile
nodes:
  sensor: {class: "inhand.runtime.demo:Sensor", rate: 60, params: {n_joints: 16}}
  controller: {class: "inhand.runtime.demo:Controller", rate: 30, params: {n_joints: 16}}
  sink: {class: "inhand.runtime.demo:Sink", rate: 30, role: actuator, params: {n_joints: 16}}
"""
STARTUP = 90.0       # s: upper bound for the three processes to be ready on a loaded machine
TYPES = {"joint_state": m.joint_state(16), "joint_command": m.joint_command(16)}


def _tokens(bus: Bus, kind: str) -> list[list[str]]:
    """The parts of every live ``@pub`` / ``@sub`` token key of the run."""
    replies = bus.session.liveliness().get(f"inhand/{bus.run_id}/{kind}/**", timeout=5.0)
    return [str(r.ok.key_expr).split("/") for r in replies if r.ok is not None]


BAD_SEGMENTS = 5     # announced segments with a header of 2^32-1 slots, per attacked topic
MALFORMED = 5        # announcements whose segment is no segment name, per attacked topic


def _announce(attacker: Bus, topic: str, mtype: m.MessageType, header: bytes,
              rng: random.Random) -> list:
    """Hostile publisher announcements on ``topic``: BAD_SEGMENTS of segments of ours whose
    header claims 2^32-1 slots, MALFORMED naming no segment; returns the tokens (each one is
    bad input for every subscriber of the topic)."""
    live, fp, run = attacker.session.liveliness(), mtype.fingerprint(), attacker.run_id
    tokens = []
    for _ in range(BAD_SEGMENTS):
        name = shm.segment_name(run, 4242, rng.randrange(1, 10**9))
        write_private(shm.SHM_DIR / name, header)
        tokens.append(live.declare_token(f"inhand/{run}/@pub/{attacker.host}/{name}/{fp}/"
                                         f"{topic}"))
    tokens += [live.declare_token(f"inhand/{run}/@pub/{attacker.host}/no_segment_{i}/{fp}/"
                                  f"{topic}") for i in range(MALFORMED)]
    return tokens


def _scribble(path: str, rng: random.Random) -> None:
    """Anything written into a subscriber's doorbell, and rung (never counted: it only makes
    its owner look)."""
    bell = doorbell.Doorbell.open(path)
    image = memoryview(bell._mm)
    for _ in range(500):
        image[0:8] = rng.randbytes(8)
        bell.ring()
    image.release()


@pytest.mark.slow
def test_a_run_under_attack_drops_counts_and_keeps_running() -> None:
    spec = launchfile.load_text(RUN)
    out = io.StringIO()
    with open_session(spec, printer=StatusPrinter(out, tty=False)) as sup:
        run, hub = sup.run_id, sup.bus.access.endpoint
        on_shm = sup.spawn
        on_net = ProcessSpawner(run, hub, spec.clock, shm=False, access=sup.bus.access)
        sup.spawn = lambda s: (on_net if s.name == "sink" else on_shm)(s)
        result: dict[str, int] = {}
        thread = threading.Thread(target=lambda: result.update(code=sup.run()), daemon=True)
        thread.start()
        # an insider (the run's own secret: outsiders are refused at the door, test_intruder),
        # as a node of the run gone bad would be
        attacker = Bus(run, connect=hub, access=sup.bus.access)
        tokens: list = []
        try:
            until(lambda: all(c.ready for c in sup.children.values()) or
                  result.get("code") is not None, STARTUP)
            assert "code" not in result, out.getvalue()
            pids = {name: c.proc.pid for name, c in sup.children.items()}
            (real,) = [p[4] for p in _tokens(attacker, "@pub") if p[6:] == ["joint_state"]]
            header = bytearray((shm.SHM_DIR / real).read_bytes()[:shm.HEADER_BYTES])
            header[8:12] = (2**32 - 1).to_bytes(4, "little")
            rng = random.Random(41)
            sent = {"controller": 0, "supervisor": 0, "sink": 0}
            attacked = {"joint_state": TYPES["joint_state"], "status/sensor": m.status()}
            for parts in _tokens(attacker, "@sub"):
                name, topic = parts[4], "/".join(parts[5:])
                owner = "supervisor" if name.startswith(f"{os.getpid()}x") else \
                    next((n for n, pid in pids.items() if name.startswith(f"{pid}x")), None)
                if topic in attacked:
                    assert owner in sent, (owner, topic)     # no one else follows these
                    # the sink (network path) maps no segment: only the malformed ones count
                    sent[owner] += MALFORMED + (BAD_SEGMENTS if owner != "sink" else 0)
                _scribble(sup.bus.access.bell_path(name), rng)
            assert sent["controller"] and sent["supervisor"]
            for topic, mtype in attacked.items():
                tokens += _announce(attacker, topic, mtype, bytes(header), rng)
            # the actuator (network path): records shorter than their type, and garbage
            short = short_js = 0
            for i in range(30):
                topic = "joint_state" if i % 2 else "joint_command"
                head = busmod._pack(busmod._INLINE, bytes.fromhex(TYPES[topic].fingerprint()),
                                    10**6 + i, 0, 0, real, topic)
                payload = head + bytes(rng.randrange(TYPES[topic].itemsize)) if i % 3 else \
                    rng.randbytes(64)
                attacker.session.put(attacker.key(topic), payload)
                short += 1
                short_js += topic == "joint_state"
                time.sleep(0.05)     # paced: the node sees most of them (latest-value queue)

            def heartbeat(name: str, field: str) -> int:
                return int((sup.children[name].status or {}).get(field, -1))

            # the controller also listens on the network now (the announced segments it could
            # not map): the short joint_state records may reach it too
            until(lambda: sent["controller"] <= heartbeat("controller", "bus_rejected") <=
                  sent["controller"] + short_js, 30.0)
            until(lambda: sent["sink"] + 1 <= heartbeat("sink", "bus_rejected") <=
                  sent["sink"] + short, 30.0)
            until(lambda: sup.bus.rejected == sent["supervisor"], 30.0)
            ticks = {name: heartbeat(name, "ticks") for name in pids}
            until(lambda: all(heartbeat(n, "ticks") > t + 5 for n, t in ticks.items()), 30.0)
            assert all(c.proc is not None and c.proc.pid == pids[n]
                       for n, c in sup.children.items())     # nothing crashed or restarted
        finally:
            for token in tokens:
                token.undeclare()
            sup.request_stop()
            thread.join(60.0)
            attacker.close()
    text = out.getvalue()
    assert result.get("code") == 0, text
    assert "crash" not in text and "fail" not in text and "bus_rejected" in text, text
