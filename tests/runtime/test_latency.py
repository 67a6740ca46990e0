"""Latency-faithful lockstep: what a node publishes at tick t is seen by the others from their
first tick at or after t + latency, deterministically (launch-file field ``latency``)."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from inhand.core.errors import UserError
from inhand.runtime import launchfile
from inhand.runtime.session import run_session

DEMO = """
name: latency
clock: lockstep
duration: 1.0
order: [sensor, controller, sink]
nodes:
  sensor: {class: "inhand.runtime.demo:Sensor", rate: 60, params: {n_joints: 3}}
  controller: {class: "inhand.runtime.demo:Controller", rate: 30, params: {n_joints: 3}}
  sink: {class: "inhand.runtime.demo:Sink", rate: 30, params: {n_joints: 3}}
"""


def _sub(tmp_path: Path, name: str) -> Path:
    (tmp_path / name).mkdir()
    return tmp_path / name


def _run(tmp_path: Path, latency: str) -> list[dict]:
    record = tmp_path / f"sink-{latency}.jsonl"
    spec = launchfile.load_text(DEMO, "<latency test>", [
        f"nodes.controller.latency={latency}", f"sink.record={record}"])
    assert run_session(spec, output=tmp_path / f"run-{latency}.txt") == 0
    lines = [json.loads(line) for line in record.read_text().splitlines()]
    return [x for x in lines if x.get("topic") == "joint_command"]


@pytest.mark.slow
@pytest.mark.parametrize(("latency", "delay_ns"), [
    ("0", 0), ("budget", round(1e9 / 30)), ("0.05", 50_000_000), ("0.1", 100_000_000)])
def test_a_command_is_seen_exactly_one_latency_later(tmp_path: Path, latency: str,
                                                     delay_ns: int) -> None:
    seen = _run(tmp_path, latency)
    ticks = [round(k * 1e9 / 30) for k in range(31)]     # controller and sink, 30 Hz
    assert len(seen) >= 25
    for x in seen:
        # exactly the newest command whose latency has passed at the sink's tick
        assert x["stamp"] == max(t for t in ticks if t + delay_ns <= x["now"]), x
    # the first command (published at t = 0) arrives at the first sink tick >= latency
    assert seen[0]["stamp"] == 0
    assert seen[0]["now"] == min(t for t in ticks if t >= delay_ns)


@pytest.mark.slow
def test_latency_runs_are_reproducible(tmp_path: Path) -> None:
    first, second = _run(_sub(tmp_path, "a"), "0.05"), _run(_sub(tmp_path, "b"), "0.05")
    assert first == second


@pytest.mark.parametrize(("value", "message"), [
    ("-0.1", "nodes.controller.latency: must be a number >= 0"),
    ("soon", "must be a number of seconds >= 0 or one of budget, got 'soon'"),
    ("true", "nodes.controller.latency: must be a number >= 0"),
])
def test_bad_latency_is_one_line(value: str, message: str) -> None:
    with pytest.raises(UserError, match=message) as exc:
        launchfile.load_text(DEMO, "<latency test>", [f"nodes.controller.latency={value}"])
    assert "\n" not in str(exc.value)


def test_budget_latency_is_the_budget_and_delays_the_declared_outputs() -> None:
    spec = launchfile.load_text(DEMO, "<latency test>", [
        "nodes.controller.latency=budget", "nodes.controller.budget=0.02"])
    assert spec.node("controller").latency == 0.02
    assert spec.node("sensor").latency == 0.0
    assert all(n.delayed == ("joint_command",) for n in spec.nodes)
    again = launchfile.NodeSpec.from_json(spec.node("sink").to_json())
    assert again == spec.node("sink")
