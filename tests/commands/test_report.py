"""`inhand report`: plots and metrics from real logs; the tracker's reference-force tracking;
older logs without it; missing topics; the progress bar."""

from __future__ import annotations

import argparse
import io
import json
import subprocess
from pathlib import Path

import numpy as np
import pytest

from inhand.bench.recorder import default_topics, synthetic_run, write_synthetic
from inhand.commands.report import make_report, planned_forces
from inhand.core import messages
from inhand.evals.rotate_sphere import read_log
from inhand.runtime.logread import LogReader
from inhand.runtime.progress import Progress
from inhand.runtime.recorder import McapRecorder
from inhand.tasks import metrics as task_metrics

PNG = b"\x89PNG\r\n\x1a\n"


@pytest.fixture(scope="module")
def log(tmp_path_factory: pytest.TempPathFactory) -> Path:
    path = tmp_path_factory.mktemp("report") / "run.mcap"
    write_synthetic(path, 8.0)
    return path


@pytest.mark.slow
def test_report_writes_every_plot_and_metrics(log: Path, tmp_path: Path,
                                              inhand_cmd: list[str]) -> None:
    """The synthetic default run has no tracker/reference, like the logs from before the
    tracker published it: the raw planner view stands in, and the report says so once."""
    out = tmp_path / "rep"
    result = subprocess.run([*inhand_cmd, "report", str(log), "-o", str(out)],
                            capture_output=True, text=True, timeout=300)
    assert result.returncode == 0, result.stderr
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["missing"] == {"contacts": ["tracker/reference"]}
    assert "planner_forces.png shows the raw planner force" in metrics["notes"]["contacts"]
    assert result.stdout.count("tracker/reference") == 1
    assert metrics["plots"] == ["orientation_error.png", "joints.png", "planner_forces.png",
                                "timing.png"]
    for name in metrics["plots"]:
        data = (out / name).read_bytes()
        assert data.startswith(PNG) and len(data) > 10_000
    # synthetic run: object yaw 0.2 t [rad], goal yaw 1 rad, so the error is |0.2 t - 1|
    o = metrics["orientation"]
    t_last = (8.0 * 30 - 1) / 30
    assert o["final_rad"] == pytest.approx(abs(0.2 * t_last - 1.0), abs=1e-9)
    assert o["success"] and o["time_to_success_s"] == pytest.approx((1 - np.radians(8)) / 0.2,
                                                                   abs=1 / 30)
    assert o["min_deg"] < 1.0
    j = metrics["joints"]
    assert len(j["rms_error_rad"]) == 16 and 0 < max(j["rms_error_rad"]) < 0.05
    assert j["mean_abs_joint_acceleration_10hz_rad_s2"] > 0
    tips = metrics["planner_forces"]["fingertips"]
    assert len(tips) == 4 and all(0 <= tip["raw_contact_agreement"] <= 1 for tip in tips)
    assert all(tip["real_contact_fraction"] > 0 for tip in tips)
    assert set(metrics["timing"]) == {"sim", "planner", "tracker", "recorder", "goal"}
    assert metrics["timing"]["planner"]["late_p50_ms"] == pytest.approx(0.2)


def test_missing_topics_are_named_and_the_rest_is_plotted(tmp_path: Path,
                                                          inhand_cmd: list[str]) -> None:
    path = tmp_path / "partial.mcap"
    keep = {t: v for t, v in default_topics().items()
            if t in ("joint_state", "joint_command", "object_pose")}
    rec = McapRecorder(path)
    for topic, mtype, record in synthetic_run(2.0, topics=keep):
        rec.feed(topic, mtype, record)
    rec.close()
    out = tmp_path / "rep"
    result = subprocess.run([*inhand_cmd, "report", str(path), "-o", str(out)],
                            capture_output=True, text=True, timeout=300)
    assert result.returncode == 0, result.stderr
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["plots"] == ["joints.png"]
    assert metrics["missing"] == {"orientation": ["goal"], "contacts": ["tracker/reference"],
                                  "planner_forces": ["tactile", "plan"], "timing": ["status/*"]}
    assert "orientation: not plotted, the log has no goal" in result.stdout
    assert (out / "joints.png").read_bytes().startswith(PNG)


def test_report_figures_are_the_evaluation_metrics(log: Path, tmp_path: Path) -> None:
    """The report's joint acceleration and orientation error are tasks.metrics' (Table II's
    figures, q resampled at 10 Hz), so `inhand report` and `inhand eval` agree on a log."""
    reader = LogReader(log)
    figures = make_report(reader, tmp_path / "rep", argparse.Namespace(force_threshold=0.5),
                          names=("orientation", "joints"))
    t0 = reader.time_range()[0]
    times, js, _ = reader.decode("joint_state")
    acc = task_metrics.joint_acceleration((times - t0) * 1e-9, js["q"])
    assert figures["joints"]["mean_abs_joint_acceleration_10hz_rad_s2"] == acc
    # what inhand eval computes from the same log (its own time origin)
    traj = read_log(log)
    assert acc == pytest.approx(task_metrics.joint_acceleration(traj.t_joint, traj.q),
                                rel=1e-9)
    _, goals, _ = reader.decode("goal")
    err = task_metrics.orientation_error(traj.quats, goals["quaternion"][-1])
    assert figures["orientation"]["final_rad"] == err[-1]
    assert figures["orientation"]["min_deg"] == np.degrees(err.min())


def test_report_of_a_truncated_log(log: Path, tmp_path: Path) -> None:
    cut = tmp_path / "cut.mcap"
    data = log.read_bytes()
    cut.write_bytes(data[: len(data) // 2])
    metrics = make_report(LogReader(cut), tmp_path / "rep", argparse.Namespace(
        force_threshold=0.5), names=("orientation",))
    assert metrics["truncated"] and metrics["plots"] == ["orientation_error.png"]
    assert 0 < metrics["duration_s"] < 8.0


def _reference_log(path: Path) -> None:
    """30 tracker ticks of 2 fingertips (30 Hz) and the tactile readings of the same ticks.

    Tip 0 is force-tracked from tick 10 on at a 2 N reference, measured 2 (1 + e) with
    e = +0.1, -0.3, +0.2 in turn; before, a 0.3 N reference with 5 N measured (not tracked:
    outside every metric). Tip 1 is never force-tracked. Real contact: tip 0 from tick 10,
    tip 1 from tick 20."""
    mtype, ttype = messages.tracker_reference(2), messages.tactile(2)
    rec = McapRecorder(path)
    for k in range(30):
        stamp = 1_000_000_000 + k * 1_000_000_000 // 30
        r = mtype.zeros()
        r["header"]["stamp"], r["header"]["seq"] = stamp, k + 1
        tracked = k >= 10
        r["force_ref"] = [2.0 if tracked else 0.3, 0.1]
        r["force_measured"] = [2.0 * (1 + (0.1, -0.3, 0.2)[k % 3]) if tracked else 5.0, 0.0]
        r["active"] = [int(tracked), 0]
        r["normal"] = [[0, 0, 1], [1, 0, 0]]
        r["iterations"], r["status"] = 10 + k, 7 if k == 3 else 1
        rec.feed("tracker/reference", mtype, r)
        tac = ttype.zeros()
        tac["header"]["stamp"], tac["header"]["seq"] = stamp, k + 1
        tac["in_contact"] = [int(k >= 10), int(k >= 20)]
        rec.feed("tactile", ttype, tac)
    rec.close()


def test_reference_force_tracking_metrics_of_a_constructed_log(tmp_path: Path) -> None:
    path = tmp_path / "ref.mcap"
    _reference_log(path)
    metrics = make_report(LogReader(path), tmp_path / "rep",
                          argparse.Namespace(force_threshold=0.5), names=("contacts",))
    assert metrics["plots"] == ["contact_forces.png"] and metrics["missing"] == {}
    assert (tmp_path / "rep" / "contact_forces.png").read_bytes().startswith(PNG)
    c = metrics["contacts"]
    assert c["source"] == "tracker/reference" and c["solves"] == 30
    assert c["hfmc_fraction"] == 1.0 and c["qp_iteration_limit"] == 1 and c["qp_failed"] == 0
    assert c["qp_iterations_max"] == 39
    tip0, tip1 = c["fingertips"]
    assert tip0["force_tracked_fraction"] == pytest.approx(20 / 30)
    # |e| = 0.1, 0.3, 0.2 over the tracked ticks: median 0.2; errors 2 e = 0.2, -0.6, 0.4 N
    assert tip0["ref_force_median_relative_error"] == pytest.approx(0.2)
    counts = np.bincount(np.arange(10, 30) % 3)  # ticks of each e among the tracked ones
    errors = np.array([0.2, -0.6, 0.4])
    assert tip0["ref_force_rms_error_n"] == pytest.approx(
        np.sqrt(np.sum(counts * errors**2) / 20))
    assert tip0["ref_force_mean_error_n"] == pytest.approx(np.sum(counts * errors) / 20)
    assert tip0["ref_force_mean_n"] == pytest.approx(2.0)
    assert tip0["contact_agreement"] == 1.0 and tip0["real_contact_fraction"] == pytest.approx(
        20 / 30)
    assert tip1["force_tracked_fraction"] == 0.0
    assert tip1["ref_force_median_relative_error"] is None
    assert tip1["ref_force_rms_error_n"] is None
    assert tip1["contact_agreement"] == pytest.approx(20 / 30)


def test_planned_forces_pick_the_knot_of_the_newest_plan() -> None:
    mtype = messages.plan(3, 2, 2, 4)
    plans = np.zeros(2, mtype.dtype)
    plans["h"] = 0.1
    plans["t0"] = [0, 200_000_000]
    plans["forces"][0] = np.arange(4)[:, None, None] * 1.0  # knot k: force k
    plans["forces"][1] = 10 + np.arange(4)[:, None, None]
    at = np.array([-1, 0, 150_000_000, 250_000_000, 650_000_000], np.int64)
    f = planned_forces(plans, at)
    assert np.isnan(f[0]).all()
    assert f[1:4, 0, 0].tolist() == [0.0, 1.0, 10.0]
    assert np.isnan(f[4]).all()  # past the horizon of the newest plan


def test_report_bad_input(tmp_path: Path, inhand_cmd: list[str]) -> None:
    path = tmp_path / "bad.mcap"
    path.write_bytes(b"garbage")
    result = subprocess.run([*inhand_cmd, "report", str(path)], capture_output=True, text=True,
                            timeout=60)
    assert result.returncode == 2 and result.stderr.startswith("inhand: error:")
    assert "Traceback" not in result.stderr


def test_progress_bar_is_quiet_on_short_jobs_and_draws_on_long_ones() -> None:
    quiet = io.StringIO()
    with Progress(10, "x", stream=quiet, delay=60.0) as bar:
        for i in range(10):
            bar.update(i + 1)
    assert quiet.getvalue() == ""
    loud = io.StringIO()
    with Progress(10, "reading", stream=loud, delay=0.0, interval=0.0) as bar:
        for i in range(10):
            bar.update(i + 1)
    lines = loud.getvalue().splitlines()
    assert lines[0].startswith("reading [") and "100.0%" in lines[-1]
    assert len(lines) <= 12  # not a tty: a line per 10 %, not per update


def test_reader_reports_progress_per_chunk(log: Path) -> None:
    calls: list[tuple[int, int]] = []
    reader = LogReader(log, progress=lambda done, total: calls.append((done, total)))
    assert len(calls) == reader.recovery.chunks > 1
    done = [d for d, _ in calls]
    assert done == sorted(done) and all(t == log.stat().st_size for _, t in calls)
    assert done[-1] <= log.stat().st_size
