"""The rotate-sphere metrics of the paper's Table II, from recorded trajectories.

Definitions (paper App. G.7, "Evaluation Metrics in Simulation"):

- orientation error: the angle of ``q_target^-1 q_object`` (rad), quaternions (x, y, z, w);
- success: the *minimum* orientation error within the trial's duration is below 8 degrees;
- average task error: "the average minimum orientation error" over all trials, or over the
  successful ones, so a trial's task error is its minimum error (not the final one; the final
  error is kept too, as ``final_error``);
- task error S.D.: "the standard deviation of the orientation error after the trial succeeds",
  averaged over the successful trials (Table II shows it in units of 0.1 rad);
- task time: "the time consumed before the trial succeeds" = the first time the error is below
  the threshold, averaged over the successful trials;
- average joint acceleration: the mean of |d^2 q / dt^2| over all joints and samples, with the
  joint positions resampled at one uniform rate for every method (``ACC_RATE`` = 10 Hz unless
  ``--acc-rate`` says otherwise; linear interpolation, then second differences); averaged over
  all trials;
- high/low-level frequency: events (published plans, commands, node ticks) per second.

Beside the paper's columns, figures that a best instant cannot flatter:

- the final error (the error at the trial's end) and the mean error after success (from the
  task time on);
- the error S.D. in the hold: the S.D. of the error over the trial's second half
  (``HOLD_FROM`` = 0.5 of the duration to its end), for the successful trials that reached the
  threshold before it. The paper's S.D. "after the trial succeeds" taken literally (from the
  task time on, ``error_sd_after``) includes the last approach from 8 degrees to the target:
  a loop that converges in 2-4 s after crossing 8 degrees has an S.D. of 0.015-0.03 rad over
  a 60 s trial however still it then holds; the hold window measures the stillness alone;
- the contact breaks per second after success (a fingertip's contact flag going from 1 to 0)
  and, of those, the lift-offs: breaks after which the flag stays 0 for at least
  ``LIFT_OFF_S`` (0.1 s: a regrasp or a slip, not a one-sample chatter of a held contact);
- the contact breaks per second in the hold window (the hold S.D.'s): counted from the
  success on, the breaks include the regrasps of the last approach from 8 degrees.

How the realised motion follows the plans (:func:`plan_following`, a diagnostic, not a Table II
figure): per band of the error at a plan's start, how far each plan meant to turn the object
toward the target over its first knots, how far the object turned toward it over the same
time, and the cosine between the two rotations.

For the open-door task's door (:func:`door_opening`): its largest and final angle, when the
latch released and when the door first passed the opening angle (30 deg in the issue).

Plain functions over numpy arrays; no knowledge of processes or logs.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np

from inhand.core import so3
from inhand.core.scene_params import SUCCESS_DEG  # the paper's 8 degrees (a scene may differ)

# Hz, the uniform rate joint positions are resampled at: the paper does not give it; 10 Hz is
# the lowest rate any method has joint data at (the planner-only method's states), so every
# method is sampled alike. The figure depends on it (30 Hz command steps add acceleration at
# higher rates; measured for ours: 0.96 / 4.2 / 6.1 rad/s^2 at 10 / 30 / 60 Hz).
ACC_RATE = 10.0
HOLD_FROM = 0.5   # the hold window starts at this fraction of the trial's duration
LIFT_OFF_S = 0.1  # s, a contact break that lasts at least this long is a lift-off
PLAN_BANDS_DEG = ((8.0, 2.0), (2.0, 0.5), (0.5, 0.0))   # plan_following's error bands
PLAN_KNOTS = 5    # plan_following compares the first this many knots of each plan


def orientation_error(quats: np.ndarray, target: np.ndarray) -> np.ndarray:
    """Angle [rad] of the rotation from ``target`` (4,) (or one target per sample, (T, 4)) to
    each of ``quats`` (T, 4) (or (4,): a result of shape (1,)), in [0, pi]: ``so3.angle``.

    Quaternions (x, y, z, w), not necessarily normalised; q and -q are the same rotation.
    """
    return so3.angle(target, np.asarray(quats, dtype=float).reshape(-1, 4))


def first_below(t: np.ndarray, error: np.ndarray, threshold: float) -> float | None:
    """The first time t [s] (T,) at which error (T,) < threshold, or None."""
    hit = np.flatnonzero(np.asarray(error) < threshold)
    return float(t[hit[0]]) if hit.size else None


def reach(t: np.ndarray, error: np.ndarray, threshold: float) -> dict:
    """How a run approached its target, from errors (T,) at times t (T,) [s], T >= 1:
    ``success`` (the error went below ``threshold``), ``min_error``, ``final_error``,
    ``mean_error_after`` (the mean error from the first instant below the threshold on; None
    if never), ``time_to_success`` [s] (None if never) and ``duration`` [s]."""
    hit = first_below(t, error, threshold)
    after = None if hit is None else float(np.mean(np.asarray(error)[np.asarray(t) >= hit]))
    return {"success": hit is not None, "min_error": float(np.min(error)),
            "final_error": float(error[-1]), "mean_error_after": after,
            "time_to_success": hit, "duration": float(t[-1])}


def planar_reach(t: np.ndarray, q: np.ndarray, target: np.ndarray, threshold: float,
                 drift_bound: float) -> dict:
    """How a planar object (a card on a table) approached a target pose, from its joint states
    q (T, >= 3) = (x [m], y [m], yaw [rad], ...) at times t (T,) [s], T >= 1, and the target
    (3,) = (x, y, yaw): the yaw error (wrapped to [0, pi]) and the drift of the centre from the
    target position [m]. ``success``: both within bounds at one instant (yaw error below
    ``threshold`` [rad], drift at most ``drift_bound`` [m]); ``time_to_success`` [s] (None if
    never), ``min_error``, ``final_error``, ``mean_error_after`` [rad] of the yaw (None if
    never), ``final_drift``, ``min_drift``, ``max_drift`` [m], ``final_within`` (both bounds
    at the end) and ``duration`` [s]."""
    t, q = np.asarray(t, float), np.asarray(q, float)
    d = q[:, 2] - float(target[2])
    error = np.abs(np.arctan2(np.sin(d), np.cos(d)))
    drift = np.linalg.norm(q[:, :2] - np.asarray(target[:2], float), axis=1)
    within = (error < threshold) & (drift <= drift_bound)
    hit = np.flatnonzero(within)
    start = float(t[hit[0]]) if hit.size else None
    return {"success": start is not None, "time_to_success": start,
            "min_error": float(error.min()), "final_error": float(error[-1]),
            "mean_error_after": None if start is None else float(error[t >= start].mean()),
            "final_drift": float(drift[-1]), "min_drift": float(drift.min()),
            "max_drift": float(drift.max()),
            "final_within": bool(within[-1]), "duration": float(t[-1])}


def door_opening(t: np.ndarray, angle: np.ndarray, latched: np.ndarray,
                 open_angle: float) -> dict:
    """How far a door opened, from its angle (T,) [rad, 0 closed] and latch flags (T,) at
    times t (T,) [s], T >= 1: ``door_opened`` (the angle reached ``open_angle``),
    ``door_max``, ``door_final`` [rad], ``latch_released_at`` and ``door_open_time`` [s]
    (None if never)."""
    angle = np.asarray(angle, dtype=float)
    released = np.flatnonzero(~np.asarray(latched, dtype=bool))
    opened = np.flatnonzero(angle >= open_angle)
    return {"door_opened": bool(opened.size), "door_max": float(np.max(angle)),
            "door_final": float(angle[-1]),
            "latch_released_at": float(t[released[0]]) if released.size else None,
            "door_open_time": float(t[opened[0]]) if opened.size else None}


def rotation_speed(t: np.ndarray, angle: np.ndarray, window: float) -> dict:
    """A continuous rotation's figures from angle samples (T,) [rad] at times t (T,) [s],
    T >= 2: ``rotation`` (last - first) [rad], ``duration`` [s], ``speed`` = rotation /
    duration [rad/s] (the paper's average rotation speed) and ``speed_final`` over the last
    ``window`` seconds (or the whole run if shorter)."""
    t, angle = np.asarray(t, float), np.asarray(angle, float)
    duration = float(t[-1] - t[0])
    start = int(np.searchsorted(t, t[-1] - window))
    start = min(start, len(t) - 2)
    span = float(t[-1] - t[start])
    return {"rotation": float(angle[-1] - angle[0]), "duration": duration,
            "speed": float(angle[-1] - angle[0]) / duration if duration > 0 else 0.0,
            "speed_final": float(angle[-1] - angle[start]) / span if span > 0 else 0.0}


def joint_acceleration(t: np.ndarray, q: np.ndarray, rate: float = ACC_RATE) -> float:
    """Mean |q''| [rad/s^2] over joints and samples of q (T, n) at times t (T,) [s], after
    resampling q at ``rate`` Hz over [t0, t_end] (linear interpolation, central second
    differences). NaN when fewer than 3 resampled points fit.

    The figure depends on the rate; the default, ``ACC_RATE`` = 10 Hz, is the one of Table II
    (``inhand eval``) and of ``inhand report`` (``mean_abs_joint_acceleration_10hz_rad_s2``)."""
    t = np.asarray(t, dtype=float)
    q = np.asarray(q, dtype=float).reshape(len(t), -1)
    dt = 1.0 / rate
    grid = t[0] + dt * np.arange(int(np.floor((t[-1] - t[0]) / dt + 1e-9)) + 1)
    if len(grid) < 3:
        return float("nan")
    qs = np.column_stack([np.interp(grid, t, q[:, j]) for j in range(q.shape[1])])
    acc = (qs[2:] - 2.0 * qs[1:-1] + qs[:-2]) / dt**2
    return float(np.mean(np.abs(acc)))


def event_rate(stamps: np.ndarray) -> float:
    """Events per second from their times [s] (n,): (n - 1) / (last - first); NaN if n < 2."""
    s = np.sort(np.asarray(stamps, dtype=float))
    if len(s) < 2 or s[-1] <= s[0]:
        return float("nan")
    return float((len(s) - 1) / (s[-1] - s[0]))


@dataclass
class TrialMetrics:
    """One trial's figures (angles in rad, times in s; None where undefined)."""

    success: bool
    min_error: float              # the paper's task error
    final_error: float
    task_time: float | None       # first time below the threshold (successful trials)
    error_sd_after: float | None  # S.D. of the error from task_time on (successful trials)
    joint_acc: float              # rad/s^2
    high_rate: float | None = None   # Hz
    low_rate: float | None = None    # Hz
    mean_error_after: float | None = None       # mean error from task_time on (successful)
    contact_breaks_per_s: float | None = None   # after success, all fingertips together
    error_sd_hold: float | None = None          # S.D. of the error in the hold window
    lift_offs_per_s: float | None = None        # breaks of >= LIFT_OFF_S after success
    contact_breaks_hold_per_s: float | None = None   # in the hold window

    def to_dict(self) -> dict:
        return asdict(self)


def contact_breaks(t: np.ndarray, in_contact: np.ndarray, start: float, end: float,
                   min_off: float = 0.0) -> float | None:
    """Contact breaks per second in [start, end] s: transitions 1 -> 0 of any fingertip's
    contact flag, in_contact (C, nc) at times t (C,) [s], counting only those after which the
    flag stays 0 for at least ``min_off`` s (a flag that stays 0 to the end counts); None when
    the span is empty."""
    t = np.asarray(t, float)
    span = (t >= start) & (t <= end + 1e-9)
    t, flags = t[span], np.asarray(in_contact, bool).reshape(len(span), -1)[span]
    if end <= start or len(flags) < 2:
        return None
    count = 0
    for on in flags.T:
        for k in np.flatnonzero(on[:-1] & ~on[1:]) + 1:   # the first sample off
            back = np.flatnonzero(on[k:])
            count += not back.size or t[k + back[0]] - t[k] >= min_off - 1e-9
    return float(count / (end - start))


def trial_metrics(t_obj: np.ndarray, quats: np.ndarray, target: np.ndarray,
                  t_joint: np.ndarray, q: np.ndarray, duration: float | None = None,
                  threshold_deg: float = SUCCESS_DEG, acc_rate: float = ACC_RATE,
                  high_rate: float | None = None, low_rate: float | None = None,
                  t_contact: np.ndarray | None = None, in_contact: np.ndarray | None = None
                  ) -> TrialMetrics:
    """Table II figures of one trial.

    t_obj (T,) [s from the trial start], quats (T, 4) true object orientation (x,y,z,w),
    target (4,); t_joint (K,) [s], q (K, n) joint positions; t_contact (C,) [s], in_contact
    (C, nc) fingertip contact flags (optional: the contact breaks); only samples with
    t <= duration count.
    """
    t_obj, t_joint = np.asarray(t_obj, float), np.asarray(t_joint, float)
    keep = np.ones(len(t_obj), bool) if duration is None else t_obj <= duration + 1e-9
    t_obj, err = t_obj[keep], orientation_error(np.asarray(quats)[keep], target)
    keep_j = np.ones(len(t_joint), bool) if duration is None else t_joint <= duration + 1e-9
    threshold = np.deg2rad(threshold_deg)
    t_hit = first_below(t_obj, err, threshold)
    after = err[t_obj >= t_hit] if t_hit is not None else None
    breaks = lift_offs = sd_hold = None
    if t_hit is not None and t_contact is not None and in_contact is not None:
        breaks = contact_breaks(t_contact, in_contact, t_hit, float(t_obj[-1]))
        lift_offs = contact_breaks(t_contact, in_contact, t_hit, float(t_obj[-1]), LIFT_OFF_S)
    end = float(t_obj[-1]) if duration is None else duration
    hold_from = t_obj[0] + HOLD_FROM * (end - t_obj[0])
    breaks_hold = None
    if t_hit is not None and t_hit <= hold_from and np.sum(t_obj >= hold_from) >= 2:
        sd_hold = float(np.std(err[t_obj >= hold_from]))
        if t_contact is not None and in_contact is not None:
            breaks_hold = contact_breaks(t_contact, in_contact, float(hold_from),
                                         float(t_obj[-1]))
    return TrialMetrics(success=t_hit is not None, min_error=float(err.min()),
                        final_error=float(err[-1]), task_time=t_hit,
                        error_sd_after=None if after is None else float(np.std(after)),
                        joint_acc=joint_acceleration(t_joint[keep_j], np.asarray(q)[keep_j],
                                                     acc_rate),
                        high_rate=high_rate, low_rate=low_rate,
                        mean_error_after=None if after is None else float(np.mean(after)),
                        contact_breaks_per_s=breaks, error_sd_hold=sd_hold,
                        lift_offs_per_s=lift_offs, contact_breaks_hold_per_s=breaks_hold)


def plan_following(t_obj: np.ndarray, quats: np.ndarray, target: np.ndarray,
                   t_plan: np.ndarray, plan_quats: np.ndarray, h: float,
                   knots: int = PLAN_KNOTS,
                   bands_deg: tuple[tuple[float, float], ...] = PLAN_BANDS_DEG) -> list[dict]:
    """Planned against realised object rotation, per band of the orientation error.

    t_obj (T,) [s], quats (T, 4) the object's orientation (x, y, z, w); target (4,); t_plan
    (P,) [s] each plan's start (its first knot's time), plan_quats (P, N+1, 4) the object
    orientation at its knots, h [s] the knot spacing. Each plan whose ``knots`` knots end
    within the record is compared with the object's rotation from the sample at its start
    to the sample ``knots`` x h later, both as world-frame rotation vectors. One dict per
    band (hi_deg, lo_deg) of the error at the plan's start (hi excluded): plans (count),
    planned / realised (mean rotation toward the target [rad], the rotation vector on the
    target's direction), planned_angle / realised_angle (mean rotation angle [rad]) and cos
    (mean cosine between the planned and the realised rotation); None for a band without
    plans."""
    t_obj, quats = np.asarray(t_obj, float), np.asarray(quats, float).reshape(-1, 4)
    t_plan, plan_quats = np.asarray(t_plan, float), np.asarray(plan_quats, float)
    if plan_quats.ndim != 3 or plan_quats.shape[1] <= knots or len(plan_quats) != len(t_plan):
        raise ValueError(f"plan_quats: (P, more than {knots}, 4) for {len(t_plan)} plans "
                         f"expected, got shape {plan_quats.shape}")
    i0 = np.searchsorted(t_obj, t_plan)
    i1 = np.searchsorted(t_obj, t_plan + knots * h - 1e-9)
    ok = i1 < len(t_obj)
    i0, i1, plans = i0[ok], i1[ok], plan_quats[ok]
    planned = so3.log(so3.mul(plans[:, knots], so3.conj(plans[:, 0])))   # (P, 3)
    realised = so3.log(so3.mul(quats[i1], so3.conj(quats[i0])))
    to_goal = so3.log(so3.mul(np.asarray(target, float), so3.conj(quats[i0])))
    norm = np.linalg.norm(to_goal, axis=1, keepdims=True)
    unit = np.divide(to_goal, norm, out=np.zeros_like(to_goal), where=norm > 0)
    p_angle, r_angle = np.linalg.norm(planned, axis=1), np.linalg.norm(realised, axis=1)
    cos = np.sum(planned * realised, axis=1) / np.maximum(p_angle * r_angle, 1e-300)
    error = np.degrees(norm[:, 0])
    figures = {"planned": np.sum(planned * unit, axis=1),
               "realised": np.sum(realised * unit, axis=1),
               "planned_angle": p_angle, "realised_angle": r_angle, "cos": cos}
    out = []
    for hi, lo in bands_deg:
        m = (error >= lo) & (error < hi)
        out.append({"hi_deg": hi, "lo_deg": lo, "plans": int(m.sum()),
                    **{k: float(np.mean(v[m])) if m.any() else None
                       for k, v in figures.items()}})
    return out


def pool_plan_following(trials: list[list[dict]]) -> list[dict]:
    """:func:`plan_following` of several trials as one: per band, the plans' total and each
    figure's mean over all their plans (None where no trial has a plan in the band)."""
    if not trials:
        return []
    out = []
    for bands in zip(*trials, strict=True):
        n = sum(b["plans"] for b in bands)
        row = {"hi_deg": bands[0]["hi_deg"], "lo_deg": bands[0]["lo_deg"], "plans": n}
        for key in ("planned", "realised", "planned_angle", "realised_angle", "cos"):
            row[key] = (sum(b[key] * b["plans"] for b in bands if b["plans"]) / n) if n else None
        out.append(row)
    return out


def mean_defined(values: list[float | None]) -> float | None:
    """Mean of the finite values that are not None (None if there is none)."""
    vals = [v for v in values if v is not None and np.isfinite(v)]
    return float(np.mean(vals)) if vals else None


def summarize(trials: list[TrialMetrics]) -> dict:
    """One Table II row from the trials of a method (None where no trial defines a figure)."""
    ok = [m for m in trials if m.success]
    return {
        "trials": len(trials),
        "successes": len(ok),
        "task_error": mean_defined([m.min_error for m in trials]),
        "task_error_success": mean_defined([m.min_error for m in ok]),
        "error_sd_success": mean_defined([m.error_sd_after for m in ok]),
        "task_time_success": mean_defined([m.task_time for m in ok]),
        "joint_acc": mean_defined([m.joint_acc for m in trials]),
        "high_rate": mean_defined([m.high_rate for m in trials]),
        "low_rate": mean_defined([m.low_rate for m in trials]),
        "final_error": mean_defined([m.final_error for m in trials]),
        "mean_error_after_success": mean_defined([m.mean_error_after for m in ok]),
        "contact_breaks_per_s_success": mean_defined([m.contact_breaks_per_s for m in ok]),
        "error_sd_hold_success": mean_defined([m.error_sd_hold for m in ok]),
        "lift_offs_per_s_success": mean_defined([m.lift_offs_per_s for m in ok]),
        "contact_breaks_hold_per_s_success": mean_defined([m.contact_breaks_hold_per_s
                                                           for m in ok]),
    }


COLUMNS = ("Method", "Success rate", "Avg task error (rad)", "Avg task error, successful (rad)",
           "Task error S.D., successful (x1e-1 rad)", "Avg task time, successful (s)",
           "Avg joint acceleration (rad/s^2)", "Avg frequency high/low (Hz)",
           "Avg final error (rad)", "Avg error after success (rad)",
           "Error S.D. in the hold (x1e-1 rad)", "Contact breaks after success (1/s)",
           "Lift-offs after success (1/s)", "Contact breaks in the hold (1/s)")


def _fmt(value: float | None, digits: int = 3) -> str:
    return "N/A" if value is None else f"{value:.{digits}f}"


def table_cells(method: str, row: dict) -> list[str]:
    """The cells of one Table II row, formatted like the paper."""
    return [method, f"{row['successes']} / {row['trials']}", _fmt(row["task_error"]),
            _fmt(row["task_error_success"]),
            _fmt(None if row["error_sd_success"] is None else 10 * row["error_sd_success"]),
            _fmt(row["task_time_success"]), _fmt(row["joint_acc"]),
            f"{_fmt(row['high_rate'])} / {_fmt(row['low_rate'])}",
            _fmt(row["final_error"], 4), _fmt(row["mean_error_after_success"], 4),
            _fmt(None if row["error_sd_hold_success"] is None
                 else 10 * row["error_sd_hold_success"]),
            _fmt(row["contact_breaks_per_s_success"]), _fmt(row["lift_offs_per_s_success"]),
            _fmt(row.get("contact_breaks_hold_per_s_success"))]


def markdown_table(rows: dict[str, dict]) -> str:
    """Table II as Markdown: one row per method (``rows``: method -> :func:`summarize`)."""
    lines = ["| " + " | ".join(COLUMNS) + " |", "|" + "---|" * len(COLUMNS)]
    lines += ["| " + " | ".join(table_cells(m, r)) + " |" for m, r in rows.items()]
    return "\n".join(lines) + "\n"


def text_table(rows: dict[str, dict]) -> str:
    """Table II as aligned plain text (for the terminal)."""
    cells = [list(COLUMNS)] + [table_cells(m, r) for m, r in rows.items()]
    widths = [max(len(c[i]) for c in cells) for i in range(len(COLUMNS))]
    return "\n".join("  ".join(c.ljust(w) for c, w in zip(row, widths, strict=True)).rstrip()
                     for row in cells) + "\n"
