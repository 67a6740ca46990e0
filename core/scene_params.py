"""Typed scene parameters: the planning and task settings of a scene file's ``params`` block,
parsed once (``inhand.models.load_scene`` exposes them as ``Scene.planning`` and
``Scene.task``), with their defaults here only.

Bad values are one-line UserErrors naming the key. Keys that are not planning or task settings
(``weights``, ``tracker``, ``q_init``, ...) are left to their readers.
"""

from __future__ import annotations

import math
import numbers
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from inhand.core.errors import UserError

BETA1 = 0.5        # warm-start shift factor (App. D.1)
SUCCESS_DEG = 8.0  # paper: success when the minimum orientation error is below 8 degrees
# the DDP line-search rules a scene may pick (inhand.planners.ddp.LINE_SEARCHES has each)
LINE_SEARCHES = ("inhand", "crocoddyl")


@dataclass(frozen=True)
class PlanningParams:
    """The CIMPC's and its CQDC model's settings (paper Sec. III, App. B-D)."""

    h: float = 0.1                 # s, planning time step
    horizon: int = 10              # N knots
    ddp_iterations: int = 2        # Box-DDP iterations per tick
    # the DDP line search's rules (inhand.planners.ddp.LINE_SEARCHES): "inhand" or "crocoddyl"
    line_search: str = "inhand"
    # |u| per planning step (control bounds): rad for a hinge, m for a slide (the wrist's);
    # scalar or per hand joint
    u_bound: float | tuple[float, ...] = 0.05
    beta1: float = BETA1           # warm-start shift (x tau)
    kappa: float = 100.0           # log-barrier weight of eq. (8)
    # joint stiffness (scalar or per hand joint): N m/rad for a hinge, N/m for a slide
    K_a: float | tuple[float, ...] = 200.0
    mass_scale: float = 5.0        # "unactuated mass scale" of M_u (<= 0: unscaled)
    mu: float | tuple[float, ...] = 1.0      # friction coefficient (scalar or per fingertip)
    mu_env: float = 1.0            # friction coefficient of object-environment contacts
    # log-barrier weight of object-environment contacts (None: kappa). The smoothing's force at
    # a distance 1/(kappa phi) would float a light object above its table: a card of 10 g
    # needs kappa_env ~ 1e5 to rest within 0.5 mm of it
    kappa_env: float | None = None
    phi_active: float = 0.1        # m, contacts with phi <= phi_active enter the problem
    newton_tol: float = 1e-6       # Newton decrement^2 / 2 stopping threshold
    fd_eps: float = 1e-8           # perturbation of the numerical differences of eq. (10)
    gravity: tuple[float, float, float] | None = None   # m/s^2 (None: the MJCF's)
    x_ref_a: tuple[float, ...] | None = None   # finger regulation reference (default q_init)
    # monitored self-collision pairs (App. C.3): "auto" or pairs of fingertip geom names
    self_collision_pairs: str | tuple[tuple[str, str], ...] = "auto"
    # goal hold [deg]: (enter, leave) errors of the mode that regulates the fingers to where
    # they are once a fixed target is reached (None: always toward x_ref_a)
    hold_deg: tuple[float, ...] | None = None
    # m: in the hold, a fingertip farther than this from the object (planning model) goes back
    # to its x_ref_a posture, so the held grasp has every finger on the object (None: stays)
    hold_gap: float | None = None
    # in the hold, the finger regulation weight of the fingers hold_gap sends back is at least
    # this on every running knot (None: the weights' profile, whose small first three quarters
    # let each plan put a lifted finger back only at its horizon's end)
    hold_finger_reg: float | None = None
    # Box-DDP iterations per tick in the goal hold (None: ddp_iterations there too), so that
    # the approach and the way back after a push can converge further than the hold
    hold_ddp_iterations: int | None = None
    # treat a fingertip that the measured state puts inside the object (planning model) as
    # touching it: each tick's penetration at x0 is subtracted from that pair's distance over
    # the horizon (a simulated or real object smaller than its model)
    compensate_penetration: bool = False
    # m (None: off): treat a fingertip that the tactile sensors report touching, but that the
    # measured state puts outside the object (planning model) by less than this, as touching
    # it: each tick's gap at x0 is subtracted from that pair's distance over the horizon (a
    # simulated or real object larger than its model)
    compensate_gap: float | None = None

    @classmethod
    def from_params(cls, params: Mapping[str, Any], where: str = "scene") -> PlanningParams:
        """From a scene's ``params`` mapping; missing keys take the defaults above."""
        p, d = _Reader(params, where), cls()
        return cls(
            h=p.number("h", d.h, "> 0"), horizon=p.integer("horizon", d.horizon),
            ddp_iterations=p.integer("ddp_iterations", d.ddp_iterations),
            line_search=p.choice("line_search", d.line_search, LINE_SEARCHES),
            u_bound=p.numbers("u_bound", d.u_bound, "> 0"), beta1=p.number("beta1", d.beta1),
            kappa=p.number("kappa", d.kappa, "> 0"), K_a=p.numbers("K_a", d.K_a, "> 0"),
            mass_scale=p.number("mass_scale", d.mass_scale, "any"), mu=p.numbers("mu", d.mu),
            mu_env=p.number("mu_env", d.mu_env),
            kappa_env=p.number("kappa_env", d.kappa_env, "> 0"),
            phi_active=p.number("phi_active", d.phi_active, "> 0"),
            newton_tol=p.number("newton_tol", d.newton_tol, "> 0"),
            fd_eps=p.number("fd_eps", d.fd_eps, "> 0"), gravity=p.vector("gravity", 3),
            x_ref_a=p.vector("x_ref_a" if "x_ref_a" in params else "q_init"),
            self_collision_pairs=p.pairs("self_collision_pairs"),
            hold_deg=_hold(p.vector("hold_deg", 2), where),
            hold_gap=p.number("hold_gap", d.hold_gap, "> 0"),
            hold_finger_reg=p.number("hold_finger_reg", d.hold_finger_reg, "> 0"),
            hold_ddp_iterations=p.integer("hold_ddp_iterations", d.hold_ddp_iterations),
            compensate_penetration=p.flag("compensate_penetration",
                                          d.compensate_penetration),
            compensate_gap=p.number("compensate_gap", d.compensate_gap, "> 0"))


def per_joint(value: float | tuple[float, ...], n: int, key: str) -> np.ndarray:
    """A scalar or per-joint parameter as (n,) floats; a list of another length is a one-line
    error naming ``key``."""
    v = np.asarray(value, float)
    if v.ndim > 1 or (v.ndim == 1 and v.size != n):
        raise UserError(f"params.{key} must be a number or a list of {n} (one per hand joint), "
                        f"got {v.size} values")
    return np.broadcast_to(v, (n,)).copy()


def _hold(values: tuple[float, ...] | None, where: str) -> tuple[float, ...] | None:
    if values is not None and not 0 < values[0] <= values[1]:
        raise UserError(f"{where}: params.hold_deg must be [enter, leave] with "
                        f"0 < enter <= leave, got {list(values)}")
    return values


@dataclass(frozen=True)
class TaskParams:
    """The task protocol of a scene (its ``params.task`` block)."""

    success_error_deg: float = SUCCESS_DEG   # success: minimum orientation error below this
    step: float | None = None    # largest move of the object reference per knot [rad or m]
    # the object's target joint configuration [rad or m]: the door handle's angle (the latch),
    # a board's (x, y, yaw)
    target: float | tuple[float, ...] | None = None

    @classmethod
    def from_params(cls, params: Mapping[str, Any], where: str = "scene") -> TaskParams:
        """From a scene's ``params`` mapping (its ``task`` block; missing: the defaults)."""
        task = params.get("task") or {}
        if not isinstance(task, Mapping):
            raise UserError(f"{where}: params.task must be a mapping, got {task!r}")
        p = _Reader(task, where, "params.task")
        return cls(success_error_deg=p.number("success_error_deg", SUCCESS_DEG, "> 0"),
                   step=p.number("step", None, "> 0"),
                   target=p.numbers("target", None, "any"))


class _Reader:
    """Typed reads of one mapping with one-line errors naming ``<where>: <prefix>.<key>``."""

    def __init__(self, values: Mapping[str, Any], where: str, prefix: str = "params") -> None:
        self.values, self.where, self.prefix = values, where, prefix

    def _bad(self, key: str, what: str) -> UserError:
        return UserError(f"{self.where}: {self.prefix}.{key} must be {what}, got "
                         f"{self.values[key]!r}")

    def number(self, key: str, default: float | None, sign: str = ">= 0") -> float | None:
        """A finite float: ``sign`` "> 0", ">= 0" or "any"; ``default`` when missing (or
        null)."""
        v = self.values.get(key)
        if v is None:
            return default
        if not _is_number(v) or not math.isfinite(v) or not _signed(v, sign):
            raise self._bad(key, "a number" + ("" if sign == "any" else f" {sign}"))
        return float(v)

    def choice(self, key: str, default: str, names: tuple[str, ...]) -> str:
        """One of ``names``; ``default`` when missing (or null)."""
        v = self.values.get(key)
        if v is None:
            return default
        if v not in names:
            raise self._bad(key, "one of " + ", ".join(names))
        return v

    def integer(self, key: str, default: int) -> int:
        """An integer >= 1 (an integral float counts)."""
        v = self.values.get(key)
        if v is None:
            return default
        if not _is_number(v) or not math.isfinite(v) or not float(v).is_integer() or v < 1:
            raise self._bad(key, "an integer >= 1")
        return int(v)

    def numbers(self, key: str, default: float, sign: str = ">= 0"
                ) -> float | tuple[float, ...]:
        """A number or a non-empty list of numbers (each ``sign``)."""
        v = self.values.get(key)
        if v is None:
            return default
        items = list(v) if _is_sequence(v) else [v]
        if not items or not all(_is_number(x) and math.isfinite(x) and _signed(x, sign)
                                for x in items):
            raise self._bad(key, f"a number or a list of numbers {sign}")
        return tuple(float(x) for x in items) if _is_sequence(v) else float(v)

    def vector(self, key: str, size: int | None = None) -> tuple[float, ...] | None:
        """A list of finite numbers (of ``size`` if given); None when missing."""
        v = self.values.get(key)
        if v is None:
            return None
        if not _is_sequence(v) or (size is not None and len(v) != size) or \
                not all(_is_number(x) and math.isfinite(x) for x in v):
            raise self._bad(key, f"a list of {size or 'finite'} numbers")
        return tuple(float(x) for x in v)

    def flag(self, key: str, default: bool) -> bool:
        """true or false; ``default`` when missing."""
        v = self.values.get(key)
        if v is None:
            return default
        if not isinstance(v, bool):
            raise self._bad(key, "true or false")
        return v

    def pairs(self, key: str) -> str | tuple[tuple[str, str], ...]:
        """"auto" (also when missing) or a list of pairs of names."""
        v = self.values.get(key)
        if v is None or (isinstance(v, str) and v == "auto"):
            return "auto"
        if not _is_sequence(v) or not all(
                _is_sequence(pair) and len(pair) == 2 and
                all(isinstance(n, str) for n in pair) for pair in v):
            raise self._bad(key, '"auto" or a list of pairs of geom names')
        return tuple((a, b) for a, b in v)


def _is_number(v: Any) -> bool:
    return isinstance(v, numbers.Real) and not isinstance(v, bool | np.bool_)


def _is_sequence(v: Any) -> bool:
    return isinstance(v, list | tuple | np.ndarray)


def _signed(v: float, sign: str) -> bool:
    return sign == "any" or (v > 0 if sign == "> 0" else v >= 0)
