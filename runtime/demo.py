"""Demo nodes: real processes on the bus, for ``inhand launch`` before the simulation exists.

``Sensor`` publishes a joint_state (a deterministic function of the clock), ``Controller``
reads it and publishes a joint_command, ``Sink`` (an actuator) checks what it receives and,
with ``record: <file>``, writes one JSON line per received record (topic, seq, stamp, payload
hash), which the lockstep tests compare between runs.
"""

from __future__ import annotations

import hashlib
import json
import time
from typing import ClassVar

import numpy as np

from inhand.core import messages
from inhand.core.topics import JOINT_COMMAND, JOINT_STATE
from inhand.runtime.node import Node, NodeContext


class Sensor(Node):
    """Joint positions q_i(t) = amplitude sin(2 pi f t + i) and their derivatives."""

    period = 1 / 60
    defaults: ClassVar[dict] = {"n_joints": 16, "amplitude": 0.5, "frequency": 0.5}
    outputs: ClassVar[dict[str, str]] = {JOINT_STATE: "joint_state(n_joints)"}

    def __init__(self, ctx: NodeContext) -> None:
        super().__init__(ctx)
        p = ctx.params
        self.n = int(p["n_joints"])
        self.amplitude, self.frequency = p["amplitude"], p["frequency"]
        self.pub = ctx.bus.publisher(JOINT_STATE, messages.joint_state(self.n))

    def step(self, now: int) -> None:
        phase = 2 * np.pi * self.frequency * now * 1e-9 + np.arange(self.n)
        rec = self.pub.loan()
        rec["q"] = self.amplitude * np.sin(phase)
        rec["dq"] = self.amplitude * 2 * np.pi * self.frequency * np.cos(phase)
        rec["effort"] = 0.0
        self.pub.publish(stamp=now)


class Controller(Node):
    """q_d = q + gain (q_ref - q), q_ref = 0; ``stall`` [s] sleeps in each step (overrun tests)."""

    period = 1 / 30
    defaults: ClassVar[dict] = {"n_joints": 16, "gain": 0.2, "stall": 0.0}
    inputs: ClassVar[dict[str, str]] = {JOINT_STATE: "joint_state(n_joints)"}
    outputs: ClassVar[dict[str, str]] = {JOINT_COMMAND: "joint_command(n_joints)"}

    def __init__(self, ctx: NodeContext) -> None:
        super().__init__(ctx)
        n = int(ctx.params["n_joints"])
        self.gain, self.stall = ctx.params["gain"], ctx.params["stall"]
        self.state = ctx.bus.subscriber(JOINT_STATE, messages.joint_state(n))
        self.pub = ctx.bus.publisher(JOINT_COMMAND, messages.joint_command(n))

    def step(self, now: int) -> None:
        if self.stall > 0:
            time.sleep(self.stall)
        state = self.state.latest()
        if state is None:
            return
        q = state["q"]
        if not np.all(np.isfinite(q)):
            self.count("rejected")
            return
        rec = self.pub.loan()
        rec["q_d"] = q - self.gain * q
        self.pub.publish(stamp=now)


class Sink(Node):
    """Reads joint_state and joint_command, checks them, optionally records what it saw."""

    period = 1 / 30
    role = "actuator"
    defaults: ClassVar[dict] = {"n_joints": 16, "record": ""}
    inputs: ClassVar[dict[str, str]] = {JOINT_STATE: "joint_state(n_joints)",
                                        JOINT_COMMAND: "joint_command(n_joints)"}

    def __init__(self, ctx: NodeContext) -> None:
        super().__init__(ctx)
        n = int(ctx.params["n_joints"])
        self.subs = {JOINT_STATE: ctx.bus.subscriber(JOINT_STATE, messages.joint_state(n)),
                     JOINT_COMMAND: ctx.bus.subscriber(JOINT_COMMAND, messages.joint_command(n))}
        self.last_seq = dict.fromkeys(self.subs, 0)
        path = ctx.params["record"]
        self.out = open(path, "a", buffering=1) if path else None
        self.holding = False

    def _write(self, item: dict) -> None:
        if self.out is not None:
            self.out.write(json.dumps(item, sort_keys=True) + "\n")

    def step(self, now: int) -> None:
        for topic, sub in self.subs.items():
            rec = sub.latest()
            if rec is None:
                continue
            seq, stamp = int(rec["header"]["seq"]), int(rec["header"]["stamp"])
            if seq < self.last_seq[topic]:       # its publisher was restarted
                self.log.info("%s restarted at seq %d (was %d)", topic, seq, self.last_seq[topic])
            elif seq == self.last_seq[topic]:
                continue
            self.last_seq[topic] = seq
            payload = np.asarray(rec).tobytes()
            if not all(np.all(np.isfinite(rec[f])) for f in rec.dtype.names[1:]):
                self.count("nonfinite")
            self._write({"now": now, "topic": topic, "seq": seq, "stamp": stamp,
                         "sha": hashlib.sha256(payload).hexdigest()[:16]})

    def safe_stop(self) -> None:
        self.holding = True
        self._write({"event": "safe_stop"})

    def close(self) -> None:
        if self.out is not None:
            self.out.close()
