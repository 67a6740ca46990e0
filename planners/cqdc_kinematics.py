"""Batched forward kinematics and joint Jacobians of a Pinocchio model, compiled with numba.

The CQDC model evaluates contacts at many states per call (a batch of rollouts, plus one
perturbed state per colour group for eq. 10); a Pinocchio pass per state from Python costs
more than the arithmetic. This kernel reproduces ``pinocchio.computeJointJacobians`` (joint
placements ``data.oMi`` and ``data.J``, the world-frame joint Jacobians, linear rows first) for
the joint types the scene loader builds: revolute and prismatic (aligned or not), spherical
(quaternion x, y, z, w; local angular velocity) and free-flyer (local linear and angular
velocity). Any other joint type is refused at construction. ``integrate`` is
``pinocchio.integrate`` for the same joints (quaternion times exp3, SE3 times exp6) over a
batch. A test holds both equal to Pinocchio.
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin
from numba import njit

from inhand.core.errors import UserError

REVOLUTE, PRISMATIC, SPHERICAL, FREE = 0, 1, 2, 3
_AXES = {"X": (1.0, 0.0, 0.0), "Y": (0.0, 1.0, 0.0), "Z": (0.0, 0.0, 1.0)}


class TreeKinematics:
    """Joint tables of a Pinocchio model for ``forward``."""

    def __init__(self, model: pin.Model) -> None:
        nj = model.njoints
        self.nv = model.nv
        self.kind = np.zeros(nj, dtype=np.int64)
        self.axis = np.zeros((nj, 3))
        self.parent = np.array(model.parents, dtype=np.int64)
        self.idx_q = np.array(model.idx_qs, dtype=np.int64)
        self.idx_v = np.array(model.idx_vs, dtype=np.int64)
        self.R0 = np.zeros((nj, 3, 3))
        self.p0 = np.zeros((nj, 3))
        self.R0[0] = np.eye(3)
        for j in range(1, nj):
            jm = model.joints[j]
            name = jm.shortname()
            self.R0[j] = model.jointPlacements[j].rotation
            self.p0[j] = model.jointPlacements[j].translation
            if name in ("JointModelRX", "JointModelRY", "JointModelRZ"):
                self.kind[j], self.axis[j] = REVOLUTE, _AXES[name[-1]]
            elif name in ("JointModelPX", "JointModelPY", "JointModelPZ"):
                self.kind[j], self.axis[j] = PRISMATIC, _AXES[name[-1]]
            elif name == "JointModelRevoluteUnaligned":
                self.kind[j], self.axis[j] = REVOLUTE, jm.extract().axis
            elif name == "JointModelPrismaticUnaligned":
                self.kind[j], self.axis[j] = PRISMATIC, jm.extract().axis
            elif name == "JointModelSpherical":
                self.kind[j] = SPHERICAL
            elif name == "JointModelFreeFlyer":
                self.kind[j] = FREE
            else:
                raise UserError(f"joint {model.names[j]!r}: type {name} is not supported by CQDC")

    def integrate(self, X: np.ndarray, DX: np.ndarray) -> np.ndarray:
        """X (B, nq) (+) DX (B, nv) -> (B, nq), as ``pinocchio.integrate`` row by row."""
        out = np.empty_like(X)
        _integrate(self.kind, self.idx_q, self.idx_v, X, DX, out)
        return out

    def forward(self, X: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """X (B, nq) -> R (B, nj, 3, 3), p (B, nj, 3) world joint placements, J (B, 6, nv)."""
        B, nj = X.shape[0], self.kind.shape[0]
        R = np.empty((B, nj, 3, 3))
        p = np.empty((B, nj, 3))
        J = np.zeros((B, 6, self.nv))
        _forward(self.kind, self.axis, self.parent, self.idx_q, self.idx_v, self.R0, self.p0,
                 X, R, p, J)
        return R, p, J


@njit(cache=True, error_model="numpy")
def _quat_matrix(x, y, z, w, out):
    """Rotation matrix of the unit quaternion (x, y, z, w)."""
    out[0, 0] = 1 - 2 * (y * y + z * z)
    out[0, 1] = 2 * (x * y - z * w)
    out[0, 2] = 2 * (x * z + y * w)
    out[1, 0] = 2 * (x * y + z * w)
    out[1, 1] = 1 - 2 * (x * x + z * z)
    out[1, 2] = 2 * (y * z - x * w)
    out[2, 0] = 2 * (x * z - y * w)
    out[2, 1] = 2 * (y * z + x * w)
    out[2, 2] = 1 - 2 * (x * x + y * y)


@njit(cache=True, error_model="numpy")
def compose(Ra, pa, Rb, pb, R_out, p_out):
    """The placement (Ra, pa) * (Rb, pb): R_out = Ra Rb (3, 3), p_out = pa + Ra pb (3,)."""
    for k in range(3):
        s = pa[k]
        for m in range(3):
            s += Ra[k, m] * pb[m]
            t = 0.0
            for n in range(3):
                t += Ra[k, n] * Rb[n, m]
            R_out[k, m] = t
        p_out[k] = s


@njit(cache=True, error_model="numpy")
def _motion_column(J, b, c, px, py, pz, wx, wy, wz):
    """J[b, :, c] = the world-frame twist of a unit rotation about w through p: (p x w, w)."""
    J[b, 0, c] = py * wz - pz * wy
    J[b, 1, c] = pz * wx - px * wz
    J[b, 2, c] = px * wy - py * wx
    J[b, 3, c] = wx
    J[b, 4, c] = wy
    J[b, 5, c] = wz


@njit(cache=True, error_model="numpy")
def _forward(kind, axis, parent, idx_q, idx_v, R0, p0, X, R, p, J):
    B = X.shape[0]
    nj = kind.shape[0]
    Rm = np.empty((3, 3))
    Rl = np.empty((3, 3))
    for b in range(B):
        for k in range(3):
            p[b, 0, k] = 0.0
            for m in range(3):
                R[b, 0, k, m] = 1.0 if k == m else 0.0
        for j in range(1, nj):
            P = parent[j]
            # placement of the joint frame before its motion: oMi[parent] * jointPlacement
            compose(R[b, P], p[b, P], R0[j], p0[j], Rm, p[b, j])
            iq, iv = idx_q[j], idx_v[j]
            if kind[j] == REVOLUTE:
                th = X[b, iq]
                c, s_ = np.cos(th), np.sin(th)
                ax, ay, az = axis[j, 0], axis[j, 1], axis[j, 2]
                Rl[0, 0] = c + (1 - c) * ax * ax
                Rl[0, 1] = (1 - c) * ax * ay - s_ * az
                Rl[0, 2] = (1 - c) * ax * az + s_ * ay
                Rl[1, 0] = (1 - c) * ay * ax + s_ * az
                Rl[1, 1] = c + (1 - c) * ay * ay
                Rl[1, 2] = (1 - c) * ay * az - s_ * ax
                Rl[2, 0] = (1 - c) * az * ax - s_ * ay
                Rl[2, 1] = (1 - c) * az * ay + s_ * ax
                Rl[2, 2] = c + (1 - c) * az * az
            elif kind[j] == PRISMATIC:
                for k in range(3):
                    for m in range(3):
                        Rl[k, m] = 1.0 if k == m else 0.0
                        p[b, j, k] += Rm[k, m] * axis[j, m] * X[b, iq]
            elif kind[j] == SPHERICAL:
                _quat_matrix(X[b, iq], X[b, iq + 1], X[b, iq + 2], X[b, iq + 3], Rl)
            else:  # FREE: translation then quaternion
                for k in range(3):
                    for m in range(3):
                        p[b, j, k] += Rm[k, m] * X[b, iq + m]
                _quat_matrix(X[b, iq + 3], X[b, iq + 4], X[b, iq + 5], X[b, iq + 6], Rl)
            for k in range(3):
                for m in range(3):
                    t = 0.0
                    for n in range(3):
                        t += Rm[k, n] * Rl[n, m]
                    R[b, j, k, m] = t
            px, py, pz = p[b, j, 0], p[b, j, 1], p[b, j, 2]
            if kind[j] == REVOLUTE or kind[j] == PRISMATIC:
                wx = wy = wz = 0.0
                for m in range(3):
                    wx += R[b, j, 0, m] * axis[j, m]
                    wy += R[b, j, 1, m] * axis[j, m]
                    wz += R[b, j, 2, m] * axis[j, m]
                if kind[j] == REVOLUTE:  # v_O = p x w
                    _motion_column(J, b, iv, px, py, pz, wx, wy, wz)
                else:
                    J[b, 0, iv] = wx
                    J[b, 1, iv] = wy
                    J[b, 2, iv] = wz
            else:
                off = 0
                if kind[j] == FREE:  # local linear velocity columns
                    for m in range(3):
                        for k in range(3):
                            J[b, k, iv + m] = R[b, j, k, m]
                    off = 3
                for m in range(3):  # local angular velocity columns
                    _motion_column(J, b, iv + off + m, px, py, pz, R[b, j, 0, m], R[b, j, 1, m],
                                   R[b, j, 2, m])


@njit(cache=True, error_model="numpy")
def _exp_coefficients(wx, wy, wz):
    """sin(t/2)/t, cos(t/2), (1 - cos t)/t^2, (t - sin t)/t^3 for t = |w| (series near 0)."""
    t2 = wx * wx + wy * wy + wz * wz
    if t2 < 1e-12:
        return 0.5 - t2 / 48.0, 1.0 - t2 / 8.0, 0.5 - t2 / 24.0, 1.0 / 6.0 - t2 / 120.0
    t = np.sqrt(t2)
    return (np.sin(0.5 * t) / t, np.cos(0.5 * t), (1.0 - np.cos(t)) / t2,
            (t - np.sin(t)) / (t2 * t))


@njit(cache=True, error_model="numpy")
def _quat_exp_mul(X, b, iq, wx, wy, wz, sh, ch, out):
    """out[b, iq:iq+4] = X[b, iq:iq+4] * exp(w) (x, y, z, w order), normalised."""
    ex, ey, ez, ew = sh * wx, sh * wy, sh * wz, ch
    qx, qy, qz, qw = X[b, iq], X[b, iq + 1], X[b, iq + 2], X[b, iq + 3]
    rx = qw * ex + qx * ew + qy * ez - qz * ey
    ry = qw * ey - qx * ez + qy * ew + qz * ex
    rz = qw * ez + qx * ey - qy * ex + qz * ew
    rw = qw * ew - qx * ex - qy * ey - qz * ez
    inv = 1.0 / np.sqrt(rx * rx + ry * ry + rz * rz + rw * rw)
    out[b, iq], out[b, iq + 1], out[b, iq + 2], out[b, iq + 3] = (rx * inv, ry * inv, rz * inv,
                                                                  rw * inv)


@njit(cache=True, error_model="numpy")
def _integrate(kind, idx_q, idx_v, X, DX, out):
    R = np.empty((3, 3))
    for b in range(X.shape[0]):
        for j in range(1, kind.shape[0]):
            iq, iv = idx_q[j], idx_v[j]
            if kind[j] == REVOLUTE or kind[j] == PRISMATIC:
                out[b, iq] = X[b, iq] + DX[b, iv]
            elif kind[j] == SPHERICAL:
                wx, wy, wz = DX[b, iv], DX[b, iv + 1], DX[b, iv + 2]
                sh, ch, _, _ = _exp_coefficients(wx, wy, wz)
                _quat_exp_mul(X, b, iq, wx, wy, wz, sh, ch, out)
            else:  # FREE: M exp6(v, w) with v, w local
                vx, vy, vz = DX[b, iv], DX[b, iv + 1], DX[b, iv + 2]
                wx, wy, wz = DX[b, iv + 3], DX[b, iv + 4], DX[b, iv + 5]
                sh, ch, c1, c2 = _exp_coefficients(wx, wy, wz)
                # V v = v + c1 w x v + c2 w x (w x v)
                cx, cy, cz = wy * vz - wz * vy, wz * vx - wx * vz, wx * vy - wy * vx
                dx, dy, dz = wy * cz - wz * cy, wz * cx - wx * cz, wx * cy - wy * cx
                tx, ty, tz = vx + c1 * cx + c2 * dx, vy + c1 * cy + c2 * dy, vz + c1 * cz + c2 * dz
                _quat_matrix(X[b, iq + 3], X[b, iq + 4], X[b, iq + 5], X[b, iq + 6], R)
                for k in range(3):
                    out[b, iq + k] = X[b, iq + k] + R[k, 0] * tx + R[k, 1] * ty + R[k, 2] * tz
                _quat_exp_mul(X, b, iq + 3, wx, wy, wz, sh, ch, out)
