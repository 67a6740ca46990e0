"""Table II metrics on synthetic trajectories whose answers are known in closed form."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from inhand.tasks import metrics


def _trajectory(theta: np.ndarray, target: Rotation, axis: np.ndarray) -> np.ndarray:
    """Object orientations at angle theta (T,) about ``axis`` away from ``target`` (x,y,z,w)."""
    return (target * Rotation.from_rotvec(np.outer(theta, axis))).as_quat()


def test_orientation_error_matches_scipy() -> None:
    rng = np.random.default_rng(1)
    a, b = Rotation.random(50, random_state=rng), Rotation.random(random_state=rng)
    expected = (b.inv() * a).magnitude()
    quats = a.as_quat()
    quats[::2] *= -1.0                                    # q and -q: the same rotation
    got = metrics.orientation_error(3.0 * quats, b.as_quat())   # not normalised
    np.testing.assert_allclose(got, expected, atol=1e-9)


def test_converging_trial() -> None:
    theta0, tau, dt = 1.2, 4.0, 0.01
    t = np.arange(0, 30.0 + dt / 2, dt)
    theta = theta0 * np.exp(-t / tau)
    rng = np.random.default_rng(2)
    target = Rotation.random(random_state=rng)
    axis = rng.normal(size=3)
    axis /= np.linalg.norm(axis)
    quats = _trajectory(theta, target, axis)
    m = metrics.trial_metrics(t, quats, target.as_quat(), t, np.zeros((len(t), 3)))
    thr = np.deg2rad(metrics.SUCCESS_DEG)
    assert m.success
    t_cross = tau * np.log(theta0 / thr)                  # theta(t) = thr
    assert t_cross <= m.task_time < t_cross + dt + 1e-9
    assert m.min_error == pytest.approx(theta[-1], rel=1e-6)
    assert m.final_error == pytest.approx(theta[-1], rel=1e-6)
    after = theta[t >= m.task_time]
    assert m.error_sd_after == pytest.approx(np.std(after), rel=1e-6)
    assert m.joint_acc == 0.0


def test_failed_trial_and_duration_cut() -> None:
    t = np.linspace(0, 10, 1001)
    theta = 0.5 + 0.1 * np.cos(t)                         # never below 8 deg (0.14 rad)
    target = Rotation.identity()
    quats = _trajectory(theta, target, np.array([0.0, 0.0, 1.0]))
    m = metrics.trial_metrics(t, quats, target.as_quat(), t, np.zeros((len(t), 1)), duration=2.0)
    assert not m.success and m.task_time is None and m.error_sd_after is None
    assert m.min_error == pytest.approx(0.5 + 0.1 * np.cos(2.0), rel=1e-6)   # min on [0, 2]
    # a dip below the threshold after the duration does not count
    theta2 = np.where(t > 5, 0.01, 0.5)
    m2 = metrics.trial_metrics(t, _trajectory(theta2, target, np.array([1.0, 0, 0])),
                               target.as_quat(), t, np.zeros((len(t), 1)), duration=5.0)
    assert not m2.success
    m3 = metrics.trial_metrics(t, _trajectory(theta2, target, np.array([1.0, 0, 0])),
                               target.as_quat(), t, np.zeros((len(t), 1)))
    assert m3.success and m3.task_time == pytest.approx(t[t > 5][0])


def test_joint_acceleration_resampled() -> None:
    rng = np.random.default_rng(3)
    t = np.sort(rng.uniform(0, 5, 4000))                 # irregular samples
    c = np.array([2.0, -3.0])
    q = 0.5 * np.outer(t**2, c)                           # constant acceleration c
    acc = metrics.joint_acceleration(t, q, rate=50.0)
    assert acc == pytest.approx(np.mean(np.abs(c)), rel=0.02)
    amp, w = 0.3, 2 * np.pi
    ts = np.linspace(0, 10, 20001)
    acc_sin = metrics.joint_acceleration(ts, amp * np.sin(w * ts)[:, None], rate=100.0)
    assert acc_sin == pytest.approx(amp * w**2 * 2 / np.pi, rel=0.01)   # mean |sin| = 2/pi
    assert np.isnan(metrics.joint_acceleration(np.array([0.0, 0.01]), np.zeros((2, 1))))


def test_event_rate_and_summary_table() -> None:
    assert metrics.event_rate(np.arange(0, 2.0001, 0.1)) == pytest.approx(10.0)
    assert np.isnan(metrics.event_rate(np.array([1.0])))
    ok = metrics.TrialMetrics(True, 0.02, 0.03, 10.0, 0.004, 0.5, 10.0, 30.0)
    ok2 = metrics.TrialMetrics(True, 0.04, 0.05, 20.0, 0.002, 0.7, 10.0, 30.0)
    bad = metrics.TrialMetrics(False, 0.5, 0.6, None, None, 0.9, 10.0, 30.0)
    row = metrics.summarize([ok, ok2, bad])
    assert row["successes"] == 2 and row["trials"] == 3
    assert row["task_error"] == pytest.approx((0.02 + 0.04 + 0.5) / 3)
    assert row["task_error_success"] == pytest.approx(0.03)
    assert row["task_time_success"] == pytest.approx(15.0)
    assert row["error_sd_success"] == pytest.approx(0.003)
    assert row["joint_acc"] == pytest.approx(0.7)
    md = metrics.markdown_table({"ours": row})
    lines = md.strip().splitlines()
    assert len(lines) == 3 and lines[2].startswith("| ours | 2 / 3 |")
    assert "0.030" in lines[2] and "15.000" in lines[2] and "10.000 / 30.000" in lines[2]
    assert "ours" in metrics.text_table({"ours": row})


def test_contact_breaks_count_one_to_zero_transitions_after_success() -> None:
    t = np.arange(0, 4.01, 0.5)                          # 9 samples, 0 .. 4 s
    flags = np.ones((9, 2), bool)
    flags[3, 0] = False                                  # a break at 1.5 s (before 2 s)
    flags[6, 1] = flags[7, 1] = False                    # one break at 3.0 s, back at 4.0 s
    assert metrics.contact_breaks(t, flags, 2.0, 4.0) == 0.5
    assert metrics.contact_breaks(t, flags, 0.0, 4.0) == 0.5  # two breaks in 4 s
    assert metrics.contact_breaks(t, flags, 4.0, 4.0) is None


def test_final_and_mean_error_after_success_are_not_the_best_instant() -> None:
    t = np.linspace(0, 10, 101)
    angle = np.where(t < 5, 1.0 - 0.19 * t, 0.05 + 0.01 * (t - 5))  # 0.05 rad at 5 s, then up
    quats = np.column_stack([np.zeros((101, 2)), np.sin(angle / 2), np.cos(angle / 2)])
    m = metrics.trial_metrics(t, quats, np.array([0, 0, 0, 1.0]), t, np.zeros((101, 1)))
    assert m.success and abs(m.min_error - 0.05) < 1e-9
    assert abs(m.final_error - 0.1) < 1e-9
    after = angle[t >= m.task_time]
    assert abs(m.mean_error_after - after.mean()) < 1e-12 and m.mean_error_after > m.min_error
    row = metrics.summarize([m])
    assert row["final_error"] == m.final_error
    assert row["mean_error_after_success"] == m.mean_error_after
    assert row["contact_breaks_per_s_success"] is None     # no contact data given


def test_lift_offs_are_the_breaks_that_last() -> None:
    t = np.arange(0, 3.001, 1 / 30)                       # 30 Hz flags over 3 s
    flags = np.ones((len(t), 3), bool)
    flags[10, 0] = False                                  # a one-sample chatter
    flags[40:46, 1] = False                               # off for 0.2 s: a lift-off
    flags[80:, 2] = False                                 # off until the end: a lift-off
    assert metrics.contact_breaks(t, flags, 0.0, 3.0) == pytest.approx(1.0)   # 3 in 3 s
    assert metrics.contact_breaks(t, flags, 0.0, 3.0, min_off=0.1) == pytest.approx(2 / 3)
    assert metrics.contact_breaks(t, flags, 0.0, 3.0, min_off=0.3) == pytest.approx(1 / 3)


def test_hold_sd_is_the_second_half_only() -> None:
    t = np.linspace(0, 60, 601)
    # 8 degrees crossed at 10 s, a slow approach to 0.01 rad by 20 s, then a +-0.002 ripple
    angle = np.where(t < 20, np.interp(t, [0, 10, 20], [1.0, 0.1, 0.01]),
                     0.01 + 0.002 * np.sin(t))
    quats = np.column_stack([np.zeros((601, 2)), np.sin(angle / 2), np.cos(angle / 2)])
    m = metrics.trial_metrics(t, quats, np.array([0, 0, 0, 1.0]), t, np.zeros((601, 1)),
                              duration=60.0)
    assert m.error_sd_hold == pytest.approx(np.std(angle[t >= 30]), rel=1e-9)
    assert m.error_sd_hold < 0.002 < 0.01 < m.error_sd_after   # the approach sets the literal S.D.
    late = np.where(t < 40, 1.0, 0.05)                  # success only after the window started
    quats = np.column_stack([np.zeros((601, 2)), np.sin(late / 2), np.cos(late / 2)])
    m = metrics.trial_metrics(t, quats, np.array([0, 0, 0, 1.0]), t, np.zeros((601, 1)),
                              duration=60.0)
    assert m.success and m.error_sd_hold is None
    assert metrics.summarize([m])["error_sd_hold_success"] is None


def test_breaks_in_the_hold_are_those_of_the_second_half() -> None:
    t = np.linspace(0, 60, 601)
    angle = np.where(t < 10, 1.0, 0.01)                   # success at 10 s
    quats = np.column_stack([np.zeros((601, 2)), np.sin(angle / 2), np.cos(angle / 2)])
    t_c = np.arange(0, 60.001, 1 / 30)
    flags = np.ones((len(t_c), 2), bool)
    flags[np.searchsorted(t_c, [12, 15, 20]), 0] = False  # three breaks in the approach
    flags[np.searchsorted(t_c, 45), 1] = False            # one in the hold window
    m = metrics.trial_metrics(t, quats, np.array([0, 0, 0, 1.0]), t, np.zeros((601, 1)),
                              duration=60.0, t_contact=t_c, in_contact=flags)
    assert m.contact_breaks_per_s == pytest.approx(4 / 50)
    assert m.contact_breaks_hold_per_s == pytest.approx(1 / 30)
    row = metrics.summarize([m])
    assert row["contact_breaks_hold_per_s_success"] == pytest.approx(1 / 30)
    assert metrics.table_cells("ours", row)[-1] == f"{1 / 30:.3f}"


def test_reach_reports_the_mean_error_from_the_first_success_on() -> None:
    t = np.arange(0.0, 5.0, 1.0)
    r = metrics.reach(t, np.array([0.5, 0.2, 0.05, 0.1, 0.03]), 0.14)
    assert r["success"] and r["time_to_success"] == 2.0
    assert r["mean_error_after"] == pytest.approx((0.05 + 0.1 + 0.03) / 3)
    assert r["min_error"] == 0.03 and r["final_error"] == 0.03
    assert metrics.reach(t, np.full(5, 0.5), 0.14)["mean_error_after"] is None


def test_planar_reach_needs_the_yaw_and_the_centre_at_once() -> None:
    """Success is the yaw within the threshold while the centre is within its bound; the yaw
    error wraps (-179 deg is 1 deg from 180), drifts are from the target position."""
    from inhand.tasks.metrics import planar_reach

    t = np.arange(5.0)
    target = np.array([0.0, 0.0, np.pi])
    deg = np.deg2rad
    q = np.array([[0.0, 0.0, 0.0, 0.0],
                  [0.02, 0.0, deg(178.0), 0.0],       # near in yaw, 2 cm off: not yet
                  [0.005, 0.0, deg(-179.0), 0.0],     # 1 deg (wrapped), 5 mm: success
                  [0.004, 0.003, deg(170.0), 0.0],
                  [0.0, 0.012, deg(179.0), 0.0]])     # ends 1.2 cm off
    r = planar_reach(t, q, target, deg(8.0), 0.01)
    assert r["success"] and r["time_to_success"] == 2.0
    assert r["min_error"] == pytest.approx(deg(1.0)) and r["final_error"] == pytest.approx(deg(1.0))
    assert r["mean_error_after"] == pytest.approx(np.mean(deg([1.0, 10.0, 1.0])))
    assert r["final_drift"] == pytest.approx(0.012) and r["max_drift"] == pytest.approx(0.02)
    assert not r["final_within"] and r["duration"] == 4.0
    never = planar_reach(t, q * [5.0, 5.0, 1.0, 1.0], target, deg(8.0), 0.01)
    assert not never["success"] and never["time_to_success"] is None
    assert never["mean_error_after"] is None


def _turning(t: np.ndarray, axis: np.ndarray, rate: float) -> np.ndarray:
    """Orientations (T, 4) turning about a fixed world axis at rate [rad/s] from identity."""
    return Rotation.from_rotvec(np.outer(t * rate, axis)).as_quat()


def test_plan_following_of_plans_executed_and_ignored() -> None:
    """Plans that turn the sphere about x toward a target 10 deg ahead. Executed: the realised
    rotation is the planned one (cos 1, the same progress). Ignored (the sphere turns about z
    at the same rate): cos 0 and no progress toward the target, though the angles match."""
    h, n = 0.1, 10
    x = np.array([1.0, 0.0, 0.0])
    rate = np.deg2rad(1.0)                      # 1 deg/s: the error falls from 10 deg to 4
    target = Rotation.from_rotvec(x * np.deg2rad(10.0)).as_quat()
    t = np.arange(0.0, 6.0, 1 / 60)
    t_plan = np.arange(0.0, 5.0, h)
    knots = t_plan[:, None] + np.arange(n + 1) * h
    plans = _turning(knots.ravel(), x, rate).reshape(len(t_plan), n + 1, 4)
    bands = ((12.0, 7.05), (7.05, 0.0), (0.5, 0.0))
    done = metrics.plan_following(t, _turning(t, x, rate), target, t_plan, plans, h,
                                  bands_deg=bands)
    assert [b["plans"] for b in done] == [30, 20, 0]     # errors 10 .. 5.1 deg at the plans
    step = rate * metrics.PLAN_KNOTS * h
    for b in done[:2]:
        assert b["cos"] == pytest.approx(1.0, abs=1e-6)
        assert b["planned"] == pytest.approx(step, rel=1e-6)
        assert b["realised"] == pytest.approx(step, rel=0.05)   # 60 Hz samples
    assert done[2]["cos"] is None and done[2]["realised"] is None
    # the sphere turns about z instead: it stays ~10 deg from the target; a record that ends
    # at 5 s leaves out the plans whose first knots end after it
    short = t[t < 5.0]
    ignored = metrics.plan_following(short, _turning(short, np.array([0.0, 0.0, 1.0]), rate),
                                     target, t_plan, plans, h, bands_deg=bands)
    b = ignored[0]
    assert b["plans"] == len(t_plan) - metrics.PLAN_KNOTS
    assert abs(b["cos"]) < 0.05
    assert -0.3 * step < b["realised"] <= 0.0   # turning about z tilts the target's direction
    assert b["realised_angle"] == pytest.approx(b["planned_angle"], rel=0.05)
    with pytest.raises(ValueError, match="plan_quats"):
        metrics.plan_following(t, _turning(t, x, rate), target, t_plan, plans[:, :3], h)


def test_pooled_plan_following_weights_by_plans() -> None:
    a = [{"hi_deg": 8.0, "lo_deg": 2.0, "plans": 1, "planned": 1.0, "realised": 0.0,
          "planned_angle": 1.0, "realised_angle": 1.0, "cos": 1.0}]
    b = [{"hi_deg": 8.0, "lo_deg": 2.0, "plans": 3, "planned": 3.0, "realised": 1.0,
          "planned_angle": 3.0, "realised_angle": 1.0, "cos": 0.0}]
    empty = [dict(a[0], plans=0, **{k: None for k in ("planned", "realised", "planned_angle",
                                                     "realised_angle", "cos")})]
    pooled = metrics.pool_plan_following([a, b, empty])
    assert pooled[0]["plans"] == 4
    assert pooled[0]["planned"] == pytest.approx(2.5) and pooled[0]["cos"] == pytest.approx(0.25)
    assert metrics.pool_plan_following([empty])[0]["cos"] is None
