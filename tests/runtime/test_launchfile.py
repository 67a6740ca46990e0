"""Launch files: schema, validation errors that name the file, line and field, --set overrides."""

import subprocess
import textwrap
from pathlib import Path

import pytest

from inhand.core.errors import UserError
from inhand.runtime import launchfile
from inhand.runtime.plugins import driver_names, load_class, load_driver

GOOD = """\
name: t
clock: lockstep
duration: 2
nodes:
  sensor:
    class: inhand.runtime.demo:Sensor
    rate: 60
    params: {n_joints: 4}
  sink:
    class: inhand.runtime.demo:Sink
    period: 0.05
    budget: 0.01
    on_overrun: skip
    on_crash: {action: restart, max_restarts: 2, backoff: 0.1}
    realtime: true
"""


def _error(text: str, overrides: list[str] | None = None) -> str:
    with pytest.raises(UserError) as info:
        launchfile.load_text(textwrap.dedent(text), "x.yaml", overrides)
    message = str(info.value)
    assert "\n" not in message
    return message


def test_valid_file_gives_periods_budgets_policies_and_param_defaults() -> None:
    spec = launchfile.load_text(GOOD, "x.yaml")
    assert (spec.name, spec.clock, spec.duration) == ("t", "lockstep", 2.0)
    sensor, sink = spec.node("sensor"), spec.node("sink")
    assert sensor.period == pytest.approx(1 / 60) and sensor.budget == sensor.period
    assert sensor.params == {"n_joints": 4, "amplitude": 0.5, "frequency": 0.5}
    assert sensor.on_overrun == "warn" and sensor.on_crash.action == "stop"
    assert (sink.period, sink.budget, sink.on_overrun) == (0.05, 0.01, "skip")
    assert (sink.on_crash.max_restarts, sink.on_crash.backoff) == (2, 0.1)
    assert sink.role == "actuator"           # the Sink class's default role
    assert sink.realtime == launchfile.DEFAULT_RT_PRIORITY
    assert launchfile.NodeSpec.from_json(sink.to_json()) == sink


def test_realtime_spin_busy_polls_at_normal_scheduling() -> None:
    sink = launchfile.load_text(GOOD.replace("realtime: true", "realtime: spin"),
                                "x.yaml").node("sink")
    assert sink.realtime == launchfile.SPIN
    assert launchfile.NodeSpec.from_json(sink.to_json()) == sink


def test_negative_rate_names_file_line_and_field() -> None:
    message = _error(GOOD.replace("rate: 60", "rate: -10"))
    assert message == "x.yaml:7: nodes.sensor.rate: must be a positive number, got -10"


@pytest.mark.parametrize(("change", "expected"), [
    (("class: inhand.runtime.demo:Sensor", "class: inhand.nowhere:Sensor"),
     "x.yaml:6: nodes.sensor.class: cannot import module 'inhand.nowhere'"),
    (("class: inhand.runtime.demo:Sensor", "class: inhand.runtime.demo:Nope"),
     "x.yaml:6: nodes.sensor.class: module 'inhand.runtime.demo' has no attribute 'Nope'"),
    (("class: inhand.runtime.demo:Sensor", "class: inhand.runtime.launchfile:NodeSpec"),
     "is not a subclass of inhand.runtime.node.Node"),
    (("class: inhand.runtime.demo:Sensor", "driver: no_such_driver"),
     "x.yaml:6: nodes.sensor.driver: unknown driver 'no_such_driver'; valid:"),
    (("rate: 60", "rte: 60"), "x.yaml:7: nodes.sensor.rte: unknown field; valid: class,"),
    (("rate: 60", "rate: fast"), "nodes.sensor.rate: must be a positive number, got 'fast'"),
    (("rate: 60", "rate: 60\n    period: 0.1"), "give rate (Hz) or period (s), not both"),
    (("budget: 0.01", "budget: 0"), "x.yaml:12: nodes.sink.budget: must be a positive number"),
    (("{n_joints: 4}", "{n_joints: four}"), "x.yaml:8: nodes.sensor.params.n_joints: must be "
                                            "an integer, got 'four'"),
    (("{n_joints: 4}", "{joints: 4}"), "nodes.sensor.params.joints: unknown parameter; valid: "
                                       "n_joints, amplitude, frequency"),
    (("on_overrun: skip", "on_overrun: ignore"), "x.yaml:13: nodes.sink.on_overrun: must be "
                                                 "one of count, warn, skip, restart, stop"),
    (("max_restarts: 2", "max_restarts: -1"), "nodes.sink.on_crash.max_restarts: must be an "
                                              "integer >= 0, got -1"),
    (("realtime: true", "realtime: 200"), "nodes.sink.realtime: must be true, false, 1..98 "
                                          "or spin"),
    (("clock: lockstep", "clock: sim"), "x.yaml:2: clock: must be one of wall, lockstep"),
    (("duration: 2", "duration: -1"), "x.yaml:3: duration: must be a positive number, got -1"),
    (("  sink:", "  bad-name:"), "nodes.bad-name: a node name is a letter followed by"),
    (("  sink:", "  sensor:"), "x.yaml:9: nodes.sensor: duplicate key"),
    (("nodes:", "order: [sink, ghost]\nnodes:"), "order.1: 'ghost' is not a node of this file"),
])
def test_bad_fields_are_one_line_errors(change: tuple[str, str], expected: str) -> None:
    assert change[0] in GOOD
    assert expected in _error(GOOD.replace(*change, 1))


def test_remap_renames_declared_topics_and_round_trips() -> None:
    spec = launchfile.load_text(GOOD.replace("params: {n_joints: 4}", "params: {n_joints: 4}\n"
                                             "    remap: {joint_state: hand/joint_state}"))
    sensor = spec.node("sensor")
    assert sensor.remap == {"joint_state": "hand/joint_state"}
    assert spec.node("sink").remap == {}
    assert launchfile.NodeSpec.from_json(sensor.to_json()) == sensor


@pytest.mark.parametrize(("remap", "expected"), [
    ("{plan: plan_b}", "x.yaml:9: nodes.sensor.remap.plan: not a declared topic of Sensor; "
                       "declared: joint_state"),
    ("{joint_state: 'no way'}", "x.yaml:9: nodes.sensor.remap.joint_state: must be a topic "
                                "(snake_case words separated by '/'), got 'no way'"),
    ("{joint_state: 3}", "x.yaml:9: nodes.sensor.remap.joint_state: must be a topic "
                         "(snake_case words separated by '/'), got 3"),
    ("[joint_state]", "x.yaml:9: nodes.sensor.remap: must be a mapping declared topic -> bus "
                      "topic, got ['joint_state']"),
])
def test_bad_remaps_are_one_line_errors(remap: str, expected: str) -> None:
    text = GOOD.replace("params: {n_joints: 4}", f"params: {{n_joints: 4}}\n    remap: {remap}")
    assert _error(text) == expected


def test_remap_keys_are_declared_topics_not_patterns() -> None:
    text = GOOD.replace("class: inhand.runtime.demo:Sensor", "class: inhand.tasks.task_node:"
                        "TaskNode").replace("rate: 60\n    params: {n_joints: 4}",
                                            "remap: {'status/*': status/x}")
    assert "nodes.sensor.remap.status/*: not a declared topic of TaskNode; declared: " \
           "object_pose, goal" in _error(text)


def test_malformed_yaml_and_empty_and_not_a_mapping() -> None:
    assert _error("nodes:\n  a: [1, 2\n").startswith("x.yaml:3: malformed YAML")
    assert _error("") == "x.yaml: empty launch file"
    assert "a launch file is a mapping" in _error("- 1\n- 2\n")
    assert "nodes: needs at least one node" in _error("name: x\n")


def test_order_sets_lockstep_tick_order() -> None:
    spec = launchfile.load_text(GOOD.replace("nodes:", "order: [sink]\nnodes:"))
    assert [n.name for n in spec.nodes] == ["sink", "sensor"]


def test_set_overrides_are_yaml_typed_and_validated() -> None:
    spec = launchfile.load_text(GOOD, "x.yaml", ["sensor.amplitude=2", "sink.record='7'",
                                                 "duration=5", "nodes.sink.rate=10"])
    assert spec.node("sensor").params["amplitude"] == 2.0
    assert spec.node("sink").params["record"] == "7"
    assert spec.duration == 5.0 and spec.node("sink").period == 0.1   # rate replaced period
    spec = launchfile.load_text(GOOD, "x.yaml", ["nodes.sink.rate=10", "nodes.sink.period=0.2"])
    assert spec.node("sink").period == 0.2
    assert _error(GOOD, ["ghost.x=1"]) == "--set ghost.x=1: no node named 'ghost' " \
                                          "(nodes: sensor, sink)"
    assert _error(GOOD, ["sensor.n_joints=[1]"]) == \
        "--set sensor.n_joints=[1]: nodes.sensor.params.n_joints: must be an integer, got [1]"
    assert _error(GOOD, ["nodes.sensor.rate=-3"]).startswith("--set nodes.sensor.rate=-3: "
                                                             "nodes.sensor.rate: must be")
    assert "expected node.param=value" in _error(GOOD, ["sensor"])


def test_plugins_load_classes_and_list_drivers() -> None:
    from inhand.runtime.demo import Sensor

    assert load_class("inhand.runtime.demo:Sensor") is Sensor
    with pytest.raises(UserError, match="expected 'module:Class'"):
        load_class("inhand.runtime.demo.Sensor")
    with pytest.raises(UserError) as info:
        load_driver("no_such_driver")
    for name in driver_names():
        assert name in str(info.value)


def test_shipped_demo_file_is_valid_and_resolvable() -> None:
    path = launchfile.resolve("demo")
    spec = launchfile.load(path)
    assert {n.name for n in spec.nodes} == {"sensor", "controller", "sink"}
    assert spec.node("sink").role == "actuator"
    assert launchfile.resolve(None).name in ("sim_rotate_sphere.yaml", "demo.yaml")
    with pytest.raises(UserError, match="no launch file 'nope'"):
        launchfile.resolve("nope")
    # a task name runs its simulation: rotate_valve -> sim_rotate_valve.yaml
    assert launchfile.resolve("rotate_valve").name == "sim_rotate_valve.yaml"
    assert launchfile.resolve("sim_rotate_valve").name == "sim_rotate_valve.yaml"


def test_cli_rejects_bad_file_with_exit_2_and_starts_nothing(inhand_cmd: list[str],
                                                             tmp_path: Path) -> None:
    marker = tmp_path / "sink-was-built.jsonl"     # the Sink creates it in its __init__
    bad = tmp_path / "bad.yaml"
    bad.write_text(GOOD.replace("rate: 60", "rate: -10").replace(
        "    realtime: true", f"    realtime: true\n    params: {{record: {marker}}}"))
    result = subprocess.run([*inhand_cmd, "launch", str(bad)], capture_output=True, text=True,
                            timeout=60)
    assert result.returncode == 2
    assert result.stderr == f"inhand: error: {bad}:7: nodes.sensor.rate: must be a positive " \
                            "number, got -10\n"
    assert not marker.exists()
    result = subprocess.run([*inhand_cmd, "launch", str(bad), "--duration", "-1"],
                            capture_output=True, text=True, timeout=60)
    assert result.returncode == 2 and "--duration must be a positive" in result.stderr


def test_a_file_extends_another_key_by_key(tmp_path: Path) -> None:
    """The base's nodes and fields, this file's merged over them (a node's params one by one);
    the name is the file's own (its stem without one); errors name the file that has the
    field; the text is the merged file, which loads to the same launch."""
    (tmp_path / "base.yaml").write_text(GOOD)
    child = tmp_path / "child.yaml"
    child.write_text("extends: base.yaml\nduration: 5\nnodes:\n  sensor:\n"
                     "    params: {n_joints: 6}\n    rate: 30\n")
    spec = launchfile.load(child)
    assert spec.name == "child" and spec.duration == 5.0 and spec.clock == "lockstep"
    sensor, sink = spec.node("sensor"), spec.node("sink")
    assert sensor.params["n_joints"] == 6 and sensor.period == pytest.approx(1 / 30)
    assert sink.on_overrun == "skip" and sink.budget == 0.01        # the base's, untouched
    again = launchfile.load_text(spec.text, str(tmp_path / "again.yaml"))
    assert again.node("sensor").params == sensor.params and again.duration == 5.0
    named = tmp_path / "named.yaml"
    named.write_text("extends: base.yaml\nname: mine\n")
    assert launchfile.load(named).name == "mine"
    child.write_text("extends: base.yaml\nnodes:\n  sensor:\n    rate: -3\n")
    with pytest.raises(UserError, match=r"child\.yaml:4: nodes\.sensor\.rate"):
        launchfile.load(child)
    (tmp_path / "bad_base.yaml").write_text(GOOD.replace("rate: 60", "rate: -60"))
    child.write_text("extends: bad_base.yaml\n")
    with pytest.raises(UserError, match=r"bad_base\.yaml:7: nodes\.sensor\.rate"):
        launchfile.load(child)


def test_bad_extends_are_one_line_errors(tmp_path: Path) -> None:
    (tmp_path / "a.yaml").write_text("extends: b.yaml\n")
    (tmp_path / "b.yaml").write_text("extends: a.yaml\n")
    with pytest.raises(UserError, match="extends itself") as info:
        launchfile.load(tmp_path / "a.yaml")
    assert "\n" not in str(info.value)
    loop = tmp_path / "loop.yaml"
    loop.write_text("extends: loop.yaml\n")      # itself: not a file next to it, not shipped
    with pytest.raises(UserError, match=r"no launch file 'loop\.yaml' next to it or installed"):
        launchfile.load(loop)
    orphan = tmp_path / "orphan.yaml"
    orphan.write_text("extends: nowhere.yaml\n")
    with pytest.raises(UserError, match=r"orphan\.yaml:1: extends: no launch file "
                       r"'nowhere\.yaml'"):
        launchfile.load(orphan)
    orphan.write_text("extends: [1]\n")
    with pytest.raises(UserError, match="extends: must be a launch file name or path"):
        launchfile.load(orphan)


def test_the_wrist_door_extends_the_door_by_its_installed_name() -> None:
    door = launchfile.load(launchfile.resolve("open_door"))
    wrist = launchfile.load(launchfile.resolve("open_door_wrist"))
    assert wrist.name == "sim_open_door_wrist"
    for node in ("task", "sim", "planner", "tracker"):
        assert wrist.node(node).params["scene"] == "leap_open_door_wrist"
    assert wrist.node("sim").params["door"] == door.node("sim").params["door"]
    assert wrist.node("tracker").params["scene_params"] == door.node("tracker").params[
        "scene_params"]


def test_an_extending_file_gives_a_rate_or_a_class_its_own_way(tmp_path: Path, monkeypatch
                                                                ) -> None:
    """A node's period over the base's rate (and a class over a driver) replaces it, as with
    --set; a file named like a shipped one extends the shipped one, never a file of the
    current directory; the merged text keeps the file's name."""
    monkeypatch.chdir(tmp_path)
    (tmp_path / "sim_open_door.yaml").write_text(GOOD)          # in the cwd: not a base
    sub = tmp_path / "sub"
    sub.mkdir()
    mine = sub / "sim_open_door.yaml"                           # the shipped one, customised
    mine.write_text("extends: sim_open_door.yaml\nnodes:\n  planner:\n    period: 0.2\n"
                    "  sim:\n    class: inhand.drivers.mujoco_driver:MujocoDriver\n")
    spec = launchfile.load(mine)
    assert spec.node("planner").period == pytest.approx(0.2)
    assert spec.node("sim").params["scene"] == "leap_open_door"   # the shipped file's
    assert spec.name == "sim_open_door"
    again = launchfile.load_text(spec.text, str(tmp_path / "elsewhere.yaml"))
    assert again.name == "sim_open_door" and again.node("planner").period == pytest.approx(0.2)


def test_trigger_names_an_input_its_bus_topic_after_remap_and_a_timeout() -> None:
    text = GOOD.replace("    realtime: true", "    realtime: true\n    trigger: joint_command")
    sink = launchfile.load_text(text, "x.yaml").node("sink")
    assert (sink.trigger, sink.trigger_timeout) == ("joint_command", pytest.approx(0.0375))
    assert launchfile.NodeSpec.from_json(sink.to_json()) == sink
    remapped = launchfile.load_text(text.replace(
        "trigger: joint_command", "trigger: joint_command\n    trigger_timeout: 0.01\n"
        "    remap: {joint_command: hand/command}"), "x.yaml").node("sink")
    assert (remapped.trigger, remapped.trigger_timeout) == ("joint_command", 0.01)
    assert remapped.trigger_topic() == "hand/command"          # what its loop waits for
    plain = launchfile.load_text(GOOD, "x.yaml").node("sink")
    assert (plain.trigger, plain.trigger_timeout, plain.trigger_topic()) == ("", None, "")


@pytest.mark.parametrize(("lines", "expected"), [
    ("trigger: joint_sate", "x.yaml:16: nodes.sink.trigger: 'joint_sate' is not an input of "
                            "Sink; inputs: joint_state, joint_command"),
    ("trigger: [joint_state]", "x.yaml:16: nodes.sink.trigger: ['joint_state'] is not an "
                               "input of Sink; inputs: joint_state, joint_command"),
    ("trigger: joint_state\n    trigger_timeout: 0.05", "x.yaml:17: nodes.sink."
     "trigger_timeout: must be less than the period (0.05 s), got 0.05"),
    ("trigger: joint_state\n    trigger_timeout: 0", "x.yaml:17: nodes.sink.trigger_timeout: "
                                                     "must be a positive number, got 0"),
    ("trigger_timeout: 0.01", "x.yaml:16: nodes.sink.trigger_timeout: needs a trigger"),
])
def test_bad_triggers_are_one_line_errors(lines: str, expected: str) -> None:
    assert _error(GOOD.replace("    realtime: true", f"    realtime: true\n    {lines}")) \
        == expected


def test_cli_refuses_a_trigger_that_is_not_an_input_with_exit_2(inhand_cmd: list[str],
                                                                tmp_path: Path) -> None:
    bad = tmp_path / "bad.yaml"
    bad.write_text(GOOD.replace("    realtime: true", "    realtime: true\n    trigger: plan"))
    result = subprocess.run([*inhand_cmd, "launch", str(bad)], capture_output=True, text=True,
                            timeout=60)
    assert result.returncode == 2
    assert result.stderr == f"inhand: error: {bad}:16: nodes.sink.trigger: 'plan' is not an " \
                            "input of Sink; inputs: joint_state, joint_command\n"
