"""``inhand report LOG [-o DIR]``: PNG plots and a metrics JSON of a run.

Plots (matplotlib, Agg backend, time in seconds after the log's first record):

- ``orientation_error.png``: object orientation error against the goal, the angle of
  ``q_goal^-1 q_object`` (``goal`` and the true pose ``object_pose_true`` of a simulation,
  else ``object_pose``; the goal in force is the newest one at each pose). For a
  constant-velocity goal (mode 1) it plots the object's angular velocity
  (from successive poses, hand frame) against the commanded one instead.
- ``joints.png``: measured joints ``q`` against the commanded ``q_d`` (``joint_state``,
  ``joint_command``), one panel per joint.
- ``contact_forces.png``: per fingertip, the normal force the tracker tracked against the
  measured one (``tracker/reference``): the eq. (24) reference (the soft-thresholded planned
  magnitude, at most L = 2 N) and the measured normal force the tracker used, shaded where
  Table III force-tracks the contact, with the real contact intervals (the tactile
  ``in_contact`` flag) as a bar underneath (as in the paper's Fig. 3c). A log without
  ``tracker/reference`` (no tracker, or recorded before the tracker published it) has no such
  plot; the report says so (one line) and points to:
- ``planner_forces.png``: per fingertip, the planner's RAW contact force (knot ``k`` of the
  newest plan at ``t0 + k h``, the CQDC force before eq. (24), tens of N; not what the
  tracker tracks) against the measured one (``plan``, ``tactile``), both as magnitudes [N],
  with the raw planned (raw force above ``--force-threshold``) and the real contact intervals
  as bars underneath.
- ``timing.png``: per node (``status/*`` heartbeats) lateness p50/p99 over time, a histogram
  of the heartbeats' lateness figures, and the overruns over time.

``metrics.json`` holds the figures (final/min/mean orientation error, the time the error
first fell below 8 degrees (the paper's success threshold), per-joint RMS tracking error,
mean absolute joint acceleration of ``q`` resampled at 10 Hz (``joints.``
``mean_abs_joint_acceleration_10hz_rad_s2``: Table II's figure, as ``inhand eval`` computes it,
:mod:`inhand.tasks.metrics` for both), per fingertip the reference-force tracking error while
force-tracked (median relative error, RMS, mean error), the agreement of force-tracked and
real contact (and the raw planner's), the tracker's QP iterations and failed solves, timing
per node), the plots written and, for every plot that could not be made, the missing topics
(with a hint where there is another view).
"""

from __future__ import annotations

import argparse
import json
import os
from collections.abc import Callable
from pathlib import Path

import numpy as np

from inhand.core import so3
from inhand.core.errors import UserError
from inhand.runtime.logread import LogReader, open_log
from inhand.runtime.progress import Progress
from inhand.tasks import metrics as task_metrics

JOINT_ACC_KEY = f"mean_abs_joint_acceleration_{task_metrics.ACC_RATE:g}hz_rad_s2"


class MissingTopicsError(Exception):
    """A plot's input topics are not in the log (or not decodable); ``hint``: what to look at
    instead (printed once with the missing topics)."""

    def __init__(self, topics: list[str], hint: str = "") -> None:
        super().__init__(", ".join(topics))
        self.topics, self.hint = topics, hint


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("log", help="an MCAP file written by the recorder")
    parser.add_argument("-o", "--out", metavar="DIR",
                        help="output directory (default: <LOG stem>_report beside the log)")
    parser.add_argument("--force-threshold", type=float, default=0.5, metavar="N",
                        help="raw planner force above which a fingertip counts as in planned "
                             "contact in planner_forces.png [N] (default 0.5, the paper's "
                             "threshold)")


class _Data:
    """Decoded topics of the log, on a common time axis (s after the first record)."""

    def __init__(self, reader: LogReader) -> None:
        self.reader = reader
        span = reader.time_range()
        self.t0 = span[0] if span else 0
        self._cache: dict[str, tuple[np.ndarray, np.ndarray]] = {}
        self.types = {t: c[0].mtype for t, c in reader.topics().items()
                      if c[0].view_of is None and c[0].mtype is not None}

    def has(self, topic: str) -> bool:
        return topic in self.types and self.reader.topics()[topic][0].count > 0

    def need(self, *topics: str, hint: str = "") -> None:
        missing = [t for t in topics if not self.has(t)]
        if missing:
            raise MissingTopicsError(missing, hint)

    def get(self, topic: str) -> tuple[np.ndarray, np.ndarray]:
        """(t [s] (n,), records (n,))."""
        if topic not in self._cache:
            times, recs, _ = self.reader.decode(topic)
            self._cache[topic] = ((times - self.t0) * 1e-9, recs)
        return self._cache[topic]


def _latest(times: np.ndarray, at: np.ndarray) -> np.ndarray:
    """Index of the newest of ``times`` at or before each of ``at`` (-1 if none)."""
    return np.searchsorted(times, at, side="right") - 1


def _figure(nrows: int = 1, ncols: int = 1, size: tuple[float, float] = (10, 4)):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(nrows, ncols, figsize=size, squeeze=False)
    return plt, fig, axes


def _save(plt, fig, out: Path, name: str, tight: bool = True) -> str:
    if tight:
        fig.tight_layout()
    else:  # tight_layout costs seconds on a grid of panels
        fig.subplots_adjust(left=0.06, right=0.99, bottom=0.08, top=0.95, wspace=0.25,
                            hspace=0.45)
    fig.savefig(out / name, dpi=100)
    plt.close(fig)
    return name


def plot_orientation(data: _Data, out: Path, _args: argparse.Namespace) -> tuple[str, dict]:
    # scored on the simulation's true pose when the log has it (a real hand's log: the sensor's)
    scored = "object_pose_true" if data.has("object_pose_true") else "object_pose"
    data.need(scored, "goal")
    t, pose = data.get(scored)
    tg, goal = data.get("goal")
    idx = _latest(tg, t)
    valid = idx >= 0
    if not valid.any():
        raise MissingTopicsError(["goal (none before the last object pose)"])
    t, pose, g = t[valid], pose[valid], goal[idx[valid]]
    plt, fig, axes = _figure()
    ax = axes[0, 0]
    fixed = g["mode"] == 0
    metrics: dict = {"pose_topic": scored}
    if fixed.any():
        tf = t[fixed]
        rad = task_metrics.orientation_error(pose["quaternion"][fixed], g["quaternion"][fixed])
        err, success_deg = np.degrees(rad), task_metrics.SUCCESS_DEG
        ax.plot(tf, err, label="orientation error")
        ax.axhline(success_deg, color="gray", ls="--", lw=0.8, label=f"{success_deg:g} deg")
        ax.set_ylabel("orientation error [deg]")
        hit = task_metrics.first_below(tf, rad, np.radians(success_deg))
        metrics.update({
            "final_deg": float(err[-1]), "min_deg": float(np.nanmin(err)),
            "mean_deg": float(np.nanmean(err)), "final_rad": float(rad[-1]),
            "time_to_success_s": hit, "success": hit is not None,
        })
    if (~fixed).any():  # constant-velocity goals: angular velocity tracking
        tv, q = t[~fixed], pose["quaternion"][~fixed]
        if len(tv) > 1:
            q = q / np.linalg.norm(q, axis=1, keepdims=True)
            dt = np.diff(tv)
            omega = so3.log(so3.mul(q[1:], so3.conj(q[:-1]))) / \
                np.where(dt > 0, dt, np.nan)[:, None]  # hand frame: q_k+1 q_k^-1
            target = g["angular_velocity"][~fixed][1:]
            err = np.linalg.norm(omega - target, axis=1)
            ax2 = ax.twinx() if fixed.any() else ax
            ax2.plot(tv[1:], np.linalg.norm(omega, axis=1), label="|omega| measured")
            ax2.plot(tv[1:], np.linalg.norm(target, axis=1), "--", label="|omega| goal")
            ax2.set_ylabel("angular velocity [rad/s]")
            ax2.legend(loc="upper right")
            metrics["angular_velocity_error_mean_rad_s"] = float(np.nanmean(err))
    ax.set_xlabel("time [s]")
    ax.set_title("object orientation error")
    ax.legend(loc="upper left")
    return _save(plt, fig, out, "orientation_error.png"), metrics


def plot_joints(data: _Data, out: Path, _args: argparse.Namespace) -> tuple[str, dict]:
    data.need("joint_state", "joint_command")
    t, js = data.get("joint_state")
    tc, jc = data.get("joint_command")
    q, qd = js["q"], jc["q_d"]
    n = min(q.shape[1], qd.shape[1])
    ncols = 4
    nrows = -(-n // ncols)
    plt, fig, axes = _figure(nrows, ncols, (14, 2.2 * nrows + 0.6))
    idx = _latest(tc, t)
    ok = idx >= 0
    err = q[ok, :n] - qd[idx[ok], :n]
    for j in range(nrows * ncols):
        ax = axes[j // ncols, j % ncols]
        if j >= n:
            ax.axis("off")
            continue
        ax.plot(t, q[:, j], lw=1, label="q")
        ax.step(tc, qd[:, j], where="post", lw=1, ls="--", label="q_d")
        ax.set_title(f"joint {j}", fontsize=9)
        ax.tick_params(labelsize=7)
        if j == 0:
            ax.legend(fontsize=7)
    fig.supxlabel("time [s]")
    fig.supylabel("joint position [rad; m for a slide, e.g. a wrist]")
    metrics: dict = {"rms_error_rad": np.sqrt(np.nanmean(err**2, axis=0)).tolist()
                     if ok.any() else None}
    if len(t) > 2:  # Table II's figure: q resampled at ACC_RATE (10 Hz), as in inhand eval
        metrics[JOINT_ACC_KEY] = task_metrics.joint_acceleration(t, q)
    return _save(plt, fig, out, "joints.png", tight=False), metrics


def _bands(ax, t: np.ndarray, on: np.ndarray, y: float, height: float, color: str,
           label: str) -> None:
    """Draw the intervals where ``on`` holds as one bar row from ``y`` to ``y + height``."""
    if not len(t):
        return
    edges = np.flatnonzero(np.diff(np.concatenate([[0], on.astype(int), [0]])))
    ends = np.append(t, t[-1])
    spans = [(ends[a], ends[b] - ends[a]) for a, b in zip(edges[::2], edges[1::2], strict=True)]
    if spans:
        ax.broken_barh(spans, (y, height), color=color, label=label)


def planned_forces(plans: np.ndarray, at_ns: np.ndarray) -> np.ndarray:
    """Planned force (len(at), nc, 3) at each time: knot k = floor((t - t0) / h) of the newest
    plan with t0 <= t (NaN before the first plan or past its horizon)."""
    order = np.argsort(plans["t0"], kind="stable")
    plans = plans[order]
    idx = _latest(plans["t0"], at_ns)
    nc = plans["forces"].shape[2]
    out = np.full((len(at_ns), nc, 3), np.nan)
    ok = idx >= 0
    p = plans[idx[ok]]
    k = np.floor((at_ns[ok] - p["t0"]) * 1e-9 / np.where(p["h"] > 0, p["h"], np.inf))
    horizon = plans["forces"].shape[1]
    inside = (k >= 0) & (k < horizon)
    rows = np.flatnonzero(ok)[inside]
    out[rows] = p["forces"][inside, k[inside].astype(int)]
    return out


def _reference_tracking(ref: np.ndarray, measured: np.ndarray, tracked: np.ndarray) -> dict:
    """Reference-force tracking error of one fingertip over the force-tracked ticks: ref,
    measured (n,) [N], tracked (n,) bool. Relative errors over ticks with ref > 0."""
    n = len(tracked)
    out: dict = {"force_tracked_fraction": float(np.mean(tracked)) if n else None,
                 "ref_force_median_relative_error": None, "ref_force_rms_error_n": None,
                 "ref_force_mean_error_n": None, "ref_force_mean_n": None,
                 "measured_force_mean_n": None}
    if not tracked.any():
        return out
    r, m = ref[tracked], measured[tracked]
    err = m - r
    pos = r > 0
    out.update({
        "ref_force_median_relative_error": float(np.median(np.abs(err[pos]) / r[pos]))
        if pos.any() else None,
        "ref_force_rms_error_n": float(np.sqrt(np.mean(err**2))),
        "ref_force_mean_error_n": float(np.mean(err)),
        "ref_force_mean_n": float(np.mean(r)), "measured_force_mean_n": float(np.mean(m)),
    })
    return out


def _real_contact(data: _Data, t: np.ndarray) -> np.ndarray | None:
    """The tactile ``in_contact`` flags (len(t), nc) bool of the newest reading at each time
    (False before the first one), None without ``tactile``."""
    if not data.has("tactile"):
        return None
    tt, tac = data.get("tactile")
    idx = _latest(tt, t)
    return np.where((idx >= 0)[:, None], tac["in_contact"][np.maximum(idx, 0)] > 0, False)


def plot_contacts(data: _Data, out: Path, _args: argparse.Namespace) -> tuple[str, dict]:
    data.need("tracker/reference", hint="no tracker, or a log from before the tracker published "
              "its reference; planner_forces.png shows the raw planner force instead")
    t, rec = data.get("tracker/reference")
    ref, measured = rec["force_ref"], rec["force_measured"]
    tracked = rec["active"] > 0  # Table III; never in JSC
    real = _real_contact(data, t)
    nc = ref.shape[1]
    plt, fig, axes = _figure(nc, 1, (11, 2.4 * nc + 0.6))
    per_tip = []
    fmax = max(float(np.nanmax(np.concatenate([ref.ravel(), measured.ravel(), [0.0]]))), 0.5)
    for i in range(nc):
        ax = axes[i, 0]
        figures = _reference_tracking(ref[:, i], measured[:, i], tracked[:, i])
        ax.fill_between(t, 0, 1, where=tracked[:, i], step="post", color="tab:green",
                        alpha=0.15, lw=0, transform=ax.get_xaxis_transform(),
                        label="force-tracked (Table III)")
        ax.step(t, ref[:, i], where="post", lw=1, ls="--", label="reference (eq. 24)")
        ax.plot(t, measured[:, i], lw=1, label="measured")
        low = min(0.0, float(np.nanmin(measured[:, i], initial=0.0)))
        if real is not None:
            _bands(ax, t, real[:, i], low - 0.12 * fmax, 0.08 * fmax, "tab:gray",
                   "real contact (tactile)")
            figures["contact_agreement"] = float(np.mean(tracked[:, i] == real[:, i])) \
                if len(t) else None
            figures["real_contact_fraction"] = float(np.mean(real[:, i])) if len(t) else None
            low -= 0.15 * fmax
        per_tip.append(figures)
        ax.set_ylim(low, 1.15 * fmax)
        ax.set_ylabel(f"fingertip {i} [N]")
        rel, rms = figures["ref_force_median_relative_error"], figures["ref_force_rms_error_n"]
        if rel is not None:
            ax.set_title(f"force-tracked {figures['force_tracked_fraction']:.0%} of the ticks: "
                         f"median relative error {rel:.0%}, RMS {rms:.2f} N", fontsize=8)
        if i == 0:
            ax.legend(fontsize=7, ncol=4, loc="upper right")
    axes[-1, 0].set_xlabel("time [s]")
    fig.suptitle("tracker's reference vs measured normal force (tracker/reference)")
    status = rec["status"]
    metrics = {
        "source": "tracker/reference", "solves": len(t),
        "hfmc_fraction": float(np.mean(rec["mode"] == 0)) if len(t) else None,
        "qp_iterations_p50": float(np.median(rec["iterations"])) if len(t) else None,
        "qp_iterations_max": int(np.max(rec["iterations"])) if len(t) else None,
        "qp_iteration_limit": int(np.sum(status == 7)), "qp_failed": int(np.sum(status == 0)),
        "fingertips": per_tip,
    }
    return _save(plt, fig, out, "contact_forces.png"), metrics


def plot_planner_forces(data: _Data, out: Path, args: argparse.Namespace) -> tuple[str, dict]:
    data.need("tactile", "plan")
    t, tac = data.get("tactile")
    _, plans = data.get("plan")
    measured = np.linalg.norm(tac["force"], axis=2)
    at_ns = np.round(t * 1e9).astype(np.int64) + data.t0
    planned = np.linalg.norm(planned_forces(plans, at_ns), axis=2)
    nc = measured.shape[1]
    plt, fig, axes = _figure(nc, 1, (11, 2.4 * nc + 0.6))
    per_tip = []
    fmax = np.nanmax(np.concatenate([measured.ravel(), planned.ravel(), [1.0]]))
    for i in range(nc):
        ax = axes[i, 0]
        ax.plot(t, planned[:, i], "--", lw=1, label="raw planner |f| (CQDC, before eq. 24)")
        ax.plot(t, measured[:, i], lw=1, label="measured |f|")
        plan_on = np.nan_to_num(planned[:, i]) > args.force_threshold
        real_on = tac["in_contact"][:, i] > 0
        _bands(ax, t, plan_on, -0.13 * fmax, 0.1 * fmax, "tab:blue", "raw planned contact")
        _bands(ax, t, real_on, -0.26 * fmax, 0.1 * fmax, "tab:orange", "real contact")
        ax.set_ylim(-0.3 * fmax, 1.1 * fmax)
        ax.set_ylabel(f"fingertip {i} [N]")
        if i == 0:
            ax.legend(fontsize=7, ncol=4, loc="upper right")
        per_tip.append({
            "raw_contact_agreement": float(np.mean(plan_on == real_on)) if len(t) else None,
            "raw_planned_contact_fraction": float(np.mean(plan_on)) if len(t) else None,
            "real_contact_fraction": float(np.mean(real_on)) if len(t) else None,
        })
    axes[-1, 0].set_xlabel("time [s]")
    fig.suptitle("RAW planner contact force (not the tracked reference) vs measured")
    return _save(plt, fig, out, "planner_forces.png"), {"fingertips": per_tip}


def plot_timing(data: _Data, out: Path, _args: argparse.Namespace) -> tuple[str, dict]:
    topics = sorted(t for t in data.types if t.startswith("status/") and data.has(t)
                    and data.types[t].name == "status")
    if not topics:
        raise MissingTopicsError(["status/*"])
    plt, fig, axes = _figure(1, 3, (15, 4))
    metrics: dict = {}
    worst = max(float(np.nanmax(data.get(t)[1]["late_p99"])) for t in topics)
    bins = np.linspace(0.0, max(worst * 1e3, 1e-3), 31)  # the same bins for every node
    for topic in topics:
        node = topic[len("status/"):]
        t, hb = data.get(topic)
        (line,) = axes[0, 0].plot(t, hb["late_p99"] * 1e3, label=f"{node} p99")
        color = line.get_color()
        axes[0, 0].plot(t, hb["late_p50"] * 1e3, ":", color=color, label=f"{node} p50")
        axes[0, 1].hist(hb["late_p99"] * 1e3, bins=bins, histtype="step", color=color,
                        label=node)
        axes[0, 2].step(t, hb["overruns"], where="post", color=color, label=node)
        metrics[node] = {"late_p50_ms": float(np.median(hb["late_p50"]) * 1e3),
                         "late_p99_ms": float(np.max(hb["late_p99"]) * 1e3),
                         "exec_p99_ms": float(np.max(hb["exec_p99"]) * 1e3),
                         "overruns": int(hb["overruns"][-1]), "skipped": int(hb["skipped"][-1]),
                         "rate_hz": float(hb["rate"][-1])}
    axes[0, 0].set(title="lateness over time", xlabel="time [s]", ylabel="lateness [ms]")
    axes[0, 1].set(title="lateness p99 per heartbeat", xlabel="lateness [ms]",
                   ylabel="heartbeats")
    axes[0, 2].set(title="overruns", xlabel="time [s]", ylabel="overruns (cumulative)")
    for ax in axes[0]:
        ax.legend(fontsize=7)
    return _save(plt, fig, out, "timing.png"), metrics


PLOTS: dict[str, Callable[[_Data, Path, argparse.Namespace], tuple[str, dict]]] = {
    "orientation": plot_orientation,
    "joints": plot_joints,
    "contacts": plot_contacts,
    "planner_forces": plot_planner_forces,
    "timing": plot_timing,
}


def make_report(reader: LogReader, out: Path, args: argparse.Namespace,
                progress: Progress | None = None, names: tuple[str, ...] = tuple(PLOTS)) -> dict:
    """Write every plot (of ``names``) that the log's topics allow, and metrics.json; returns
    the metrics."""
    out.mkdir(parents=True, exist_ok=True)
    data = _Data(reader)
    span = reader.time_range() or (0, 0)
    metrics: dict = {"log": str(reader.path), "recovery": reader.recovery.summary(),
                     "truncated": reader.recovery.truncated,
                     "duration_s": (span[1] - span[0]) * 1e-9, "plots": [], "missing": {}}
    for i, name in enumerate(names):
        fn = PLOTS[name]
        if progress is not None:
            progress.update(i, f"report: {name}")
        try:
            png, figures = fn(data, out, args)
        except MissingTopicsError as exc:
            metrics["missing"][name] = exc.topics
            if exc.hint:
                metrics.setdefault("notes", {})[name] = exc.hint
            continue
        metrics["plots"].append(png)
        metrics[name] = figures
    (out / "metrics.json").write_text(json.dumps(metrics, indent=2, allow_nan=True) + "\n")
    return metrics


def run(args: argparse.Namespace) -> int:
    if not args.force_threshold >= 0:
        raise UserError(f"--force-threshold must be >= 0, got {args.force_threshold}")
    size = os.path.getsize(args.log) if os.path.isfile(args.log) else 0
    with Progress(size, "reading log") as bar:
        reader = open_log(args.log, progress=lambda done, _total: bar.update(done))
    out = Path(args.out) if args.out else reader.path.with_name(reader.path.stem + "_report")
    try:
        with Progress(len(PLOTS), "report") as bar:
            metrics = make_report(reader, out, args, bar)
    except OSError as exc:
        raise UserError(f"cannot write the report to {out}: {exc.strerror}") from None
    if reader.recovery.truncated:
        print(f"note: {reader.recovery.summary()}")
    notes = metrics.get("notes", {})
    for name, topics in metrics["missing"].items():
        hint = f" ({notes[name]})" if name in notes else ""
        print(f"{name}: not plotted, the log has no {' / '.join(topics)}{hint}")
    print(f"wrote {', '.join(metrics['plots']) or 'no plot'} and metrics.json to {out}")
    return 0
