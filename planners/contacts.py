"""Candidate point contacts of a scene: signed distances, normals, witness points, Jacobians.

Pairs, in this order: every fingertip sphere against every object geometry and every fixed
environment geometry, then every support geometry of the object (by default its geometries;
spheres on its underside for an object on a table) against every environment geometry. For a
pair (A, B) the normal ``n`` points from B to A (outward from the object, toward the
fingertip: docs/conventions.md), ``phi`` is the signed distance (negative in penetration), and the
relative Jacobian ``J = J_pA - J_pB`` (3, nv) maps generalised velocities to the velocity of
A's witness point relative to B's, in the world (= hand) frame, so ``n^T J`` is d(phi)/dt.

A sphere against a sphere, box, capsule or cylinder (every fingertip pair) uses the closed form,
compiled over a batch of states; any other pair (two non-spheres: object against environment)
goes through ``coal.distance`` (signed distance, witness points; coal's normal points from A to B).
Kinematics as Pinocchio's ``data.J`` (joint Jacobians, world frame) and joint placements
``data.oMi`` (computed by ``cqdc_kinematics`` for whole batches), so the point Jacobian is
``S_j (J_v - [p]x J_w)`` with ``S_j`` the support (ancestor dofs) of the body's joint: the
hand's tree structure, also used to know which dofs can move which contact (eq. 10).
"""

from __future__ import annotations

from dataclasses import dataclass

import coal
import numpy as np
import pinocchio as pin
from numba import njit

from inhand.core.errors import UserError
from inhand.planners.cqdc_kinematics import TreeKinematics, compose


@dataclass(frozen=True)
class Contacts:
    """Contact geometry of B states and P pairs.

    phi (B, P); normal (B, P, 3); point_a, point_b (B, P, 3) witness points on A and B;
    J (B, P, 3, nv) relative point Jacobians.
    """

    phi: np.ndarray
    normal: np.ndarray
    point_a: np.ndarray
    point_b: np.ndarray
    J: np.ndarray


@dataclass(frozen=True)
class Kinematics:
    """Joint placements and joint Jacobians of B states.

    R (B, nj, 3, 3), p (B, nj, 3) world placements of the joints (``data.oMi``);
    Jw (B, 6, nv) as Pinocchio's ``data.J`` (linear rows first, world frame).
    """

    R: np.ndarray
    p: np.ndarray
    Jw: np.ndarray


def _geom_index(gmodel: pin.GeometryModel, name: str) -> int:
    for k, obj in enumerate(gmodel.geometryObjects):
        if obj.name == name:
            return k
    names = ", ".join(o.name for o in gmodel.geometryObjects)
    raise UserError(f"geometry {name!r} is not in the model (has: {names})")


INERT_SAMPLES = 16   # random configurations at which an object-environment pair is tested


class ContactSet:
    """The candidate pairs of a scene and their evaluation (constant; share read-only).

    slot (P,): fingertip slot of each pair, -1 for object-environment pairs. An
    object-environment pair that no dof can bring closer or farther (|n^T J| = 0 at
    ``INERT_SAMPLES`` random configurations over the joint ranges, unlimited joints within
    +-pi: a door handle turning about its axis over the door plate) is left out: it could never
    enter a problem (``CqdcModel.problem`` leaves out, per state, pairs inert there).
    """

    def __init__(self, model: pin.Model, gmodel: pin.GeometryModel,
                 fingertip_geoms: tuple[str, ...], object_geoms: tuple[str, ...],
                 env_geoms: tuple[str, ...],
                 support_geoms: tuple[str, ...] | None = None) -> None:
        self.nv = model.nv
        tips = [_geom_index(gmodel, g) for g in fingertip_geoms]
        objs = [_geom_index(gmodel, g) for g in object_geoms]
        envs = [_geom_index(gmodel, g) for g in env_geoms]
        supports = objs if support_geoms is None else [_geom_index(gmodel, g)
                                                        for g in support_geoms]
        for k, g in zip(tips, fingertip_geoms, strict=True):
            if not isinstance(gmodel.geometryObjects[k].geometry, coal.Sphere):
                raise UserError(f"fingertip geometry {g!r} must be a sphere")
        pairs = [(a, b, slot) for slot, a in enumerate(tips) for b in objs + envs]
        pairs += [(a, b, -1) for a in supports for b in envs]
        self.n_slots = len(tips)
        self._setup(model, gmodel, pairs, objs)
        if self.slot.min(initial=0) < 0:
            rng = np.random.default_rng(0)
            lo = np.clip(model.lowerPositionLimit, -np.pi, np.pi)
            hi = np.clip(model.upperPositionLimit, -np.pi, np.pi)
            X = np.array([pin.normalize(model, rng.uniform(lo, hi))     # unit quaternions
                          for _ in range(INERT_SAMPLES)])
            c = self.evaluate(self.kinematics(X))
            rate = np.abs(np.einsum("bpk,bpkn->bpn", c.normal, c.J)).max(axis=(0, 2))
            kept = [p for p, r in zip(pairs, rate, strict=True) if p[2] >= 0 or r > 1e-9]
            if len(kept) < len(pairs):
                self._setup(model, gmodel, kept, objs)

    def _setup(self, model: pin.Model, gmodel: pin.GeometryModel,
               pairs: list[tuple[int, int, int]], objs: list[int]) -> None:
        """The tables of the pairs (geometry a, geometry b, slot)."""
        self.geom_a = np.array([p[0] for p in pairs], dtype=int)
        self.geom_b = np.array([p[1] for p in pairs], dtype=int)
        self.slot = np.array([p[2] for p in pairs], dtype=int)
        self.tip_object = np.array([p[2] >= 0 and p[1] in objs for p in pairs])   # (P,) bool
        self.n_pairs = len(pairs)
        geoms = sorted({*self.geom_a.tolist(), *self.geom_b.tolist()})
        objects = [gmodel.geometryObjects[g] for g in geoms]
        self.geometry = {g: o.geometry for g, o in zip(geoms, objects, strict=True)}
        self.tree = TreeKinematics(model)
        gjoint = {g: o.parentJoint for g, o in zip(geoms, objects, strict=True)}
        self.joint_a = np.array([gjoint[g] for g in self.geom_a], dtype=int)
        self.joint_b = np.array([gjoint[g] for g in self.geom_b], dtype=int)
        # geometry placements in their joint frames
        local = {g: o.placement for g, o in zip(geoms, objects, strict=True)}
        self.pa_local = np.array([local[g].translation for g in self.geom_a])
        self.Ra_local = np.array([local[g].rotation for g in self.geom_a])
        self.pb_local = np.array([local[g].translation for g in self.geom_b])
        self.Rb_local = np.array([local[g].rotation for g in self.geom_b])
        # support masks: dofs that move each joint (the tree structure)
        support = np.zeros((model.njoints, model.nv))
        for j in range(model.njoints):
            for s in model.supports[j]:
                if s == 0:
                    continue
                jm = model.joints[s]
                support[j, jm.idx_v:jm.idx_v + jm.nv] = 1.0
        self.mask_a = support[self.joint_a]  # (P, nv)
        self.mask_b = support[self.joint_b]
        moved = self.moved_by()
        self.ncol = moved.sum(axis=1).astype(np.int64)  # nonzero Jacobian columns per pair
        self.cols = np.zeros((self.n_pairs, max(int(self.ncol.max(initial=0)), 1)), np.int64)
        for i in range(self.n_pairs):
            self.cols[i, :self.ncol[i]] = np.flatnonzero(moved[i])
        # a sphere A against a sphere, box, capsule or cylinder B: closed form (SHAPE_KINDS);
        # any other pair (object-environment pairs of two non-spheres) through coal
        self.shape_b = np.array([_shape_kind(self.geometry[a], self.geometry[b])
                                 for a, b in zip(self.geom_a, self.geom_b, strict=True)], np.int64)
        closed = self.shape_b >= 0
        self.radius_a = np.array([self.geometry[a].radius if cf else 0.0
                                  for a, cf in zip(self.geom_a, closed, strict=True)])
        self.dims_b = np.array([_shape_dims(self.geometry[b]) if cf else np.zeros(3)
                                for b, cf in zip(self.geom_b, closed, strict=True)]).reshape(-1, 3)
        self._coal_pairs = np.flatnonzero(~closed)
        self._request = coal.DistanceRequest()  # read-only; results are per call (thread-safe)
        self._request.enable_signed_distance = True

    def slot_dofs(self) -> np.ndarray:
        """(n_slots, nv) bool: the dofs that move each fingertip slot (its finger's joints)."""
        out = np.zeros((self.n_slots, self.nv), bool)
        for i in np.flatnonzero(self.slot >= 0):
            out[self.slot[i]] |= self.mask_a[i] > 0
        return out

    def object_distances(self, x: np.ndarray, offset: np.ndarray | None = None) -> np.ndarray:
        """(n_slots,) [m] each fingertip's signed distance to the object (its nearest object
        geometry) at the configuration x (nq,), less the pairs' offsets (P,) if given."""
        phi = self.pair_distances(x) if offset is None else self.pair_distances(x) - offset
        out = np.full(self.n_slots, np.inf)
        np.minimum.at(out, self.slot[self.tip_object], phi[self.tip_object])
        return out

    def pair_distances(self, x: np.ndarray) -> np.ndarray:
        """(P,) [m] the signed distance of every pair at the configuration x (nq,)."""
        return self.evaluate(self.kinematics(np.asarray(x, float)[None])).phi[0]

    def moved_by(self) -> np.ndarray:
        """(P, nv) bool: dof j can move pair i (j supports body A or body B)."""
        return (self.mask_a + self.mask_b) > 0

    def kinematics(self, X: np.ndarray) -> Kinematics:
        """Joint placements and Jacobians of the states X (B, nq), one compiled call."""
        return Kinematics(*self.tree.forward(X))

    def evaluate(self, kin: Kinematics) -> Contacts:
        """Signed distances, normals, witness points and relative Jacobians of all pairs."""
        B, P = kin.R.shape[0], self.n_pairs
        phi = np.empty((B, P))
        normal = np.empty((B, P, 3))
        point_a = np.empty((B, P, 3))
        point_b = np.empty((B, P, 3))
        J = np.empty((B, P, 3, self.nv))
        _sphere_shape_pairs(kin.R, kin.p, self.joint_a, self.joint_b, self.pa_local,
                            self.pb_local, self.Rb_local, self.radius_a, self.shape_b,
                            self.dims_b, phi, normal, point_a, point_b)
        if self._coal_pairs.size:
            self._coal(kin, phi, normal, point_a, point_b)
        _relative_jacobians(kin.Jw, point_a, point_b, self.mask_a, self.mask_b, J)
        return Contacts(phi, normal, point_a, point_b, J)

    def _coal(self, kin: Kinematics, phi, normal, point_a, point_b) -> None:
        """The non-sphere pairs of every state through coal.distance (any convex shapes)."""
        ids = self._coal_pairs
        B, K = phi.shape[0], ids.size
        RA, pA = np.empty((B, K, 3, 3)), np.empty((B, K, 3))
        RB, pB = np.empty((B, K, 3, 3)), np.empty((B, K, 3))
        _placements(kin.R, kin.p, self.joint_a[ids], self.Ra_local[ids], self.pa_local[ids], RA, pA)
        _placements(kin.R, kin.p, self.joint_b[ids], self.Rb_local[ids], self.pb_local[ids], RB, pB)
        req, res = self._request, coal.DistanceResult()
        TA, TB = coal.Transform3s(), coal.Transform3s()
        for k, i in enumerate(ids):
            ga, gb = self.geometry[self.geom_a[i]], self.geometry[self.geom_b[i]]
            for b in range(B):
                TA.setRotation(RA[b, k])
                TA.setTranslation(pA[b, k])
                TB.setRotation(RB[b, k])
                TB.setTranslation(pB[b, k])
                res.clear()
                phi[b, i] = coal.distance(ga, TA, gb, TB, req, res)
                normal[b, i] = -res.normal
                point_a[b, i] = res.getNearestPoint1()
                point_b[b, i] = res.getNearestPoint2()


@njit(cache=True, error_model="numpy")
def _placements(R, p, joint, R_local, p_local, R_out, p_out):
    """World placements (B, K, 3, 3), (B, K, 3) of K geometries on the given joints."""
    for b in range(R.shape[0]):
        for k in range(joint.shape[0]):
            compose(R[b, joint[k]], p[b, joint[k]], R_local[k], p_local[k], R_out[b, k],
                    p_out[b, k])


SHAPE_KINDS = {coal.Sphere: 0, coal.Box: 1, coal.Capsule: 2, coal.Cylinder: 3}


def _shape_kind(a: coal.CollisionGeometry, b: coal.CollisionGeometry) -> int:
    """The closed-form kind of the pair (A, B): B's SHAPE_KINDS code if A is a sphere, else -1."""
    return SHAPE_KINDS.get(type(b), -1) if isinstance(a, coal.Sphere) else -1


def _shape_dims(g: coal.CollisionGeometry) -> np.ndarray:
    """(3,) [m] a closed-form shape's size: sphere (r, 0, 0), box half sides, capsule and
    cylinder (r, half length along local z, 0)."""
    if isinstance(g, coal.Sphere):
        return np.array([g.radius, 0.0, 0.0])
    if isinstance(g, coal.Box):
        return np.array(g.halfSide, float)
    return np.array([g.radius, g.halfLength, 0.0])


@njit(cache=True, error_model="numpy")
def _point_shape(c, kind, dims, n, q):
    """Signed distance of the point c (3,) to a shape centred at the origin of its frame (the
    shape's local frame); writes the outward unit normal n (3,) at the nearest surface point q.
    Inside, the nearest surface is the one of least depth (a box's face, a cylinder's side or
    cap): as coal reports a sphere's penetration, except that coal takes a cylinder's side for
    a centre inside it even where a cap is nearer."""
    if kind == 0 or kind == 2:                      # sphere; capsule: a sphere swept along z
        s = 0.0 if kind == 0 else min(max(c[2], -dims[1]), dims[1])
        d = np.sqrt(c[0] ** 2 + c[1] ** 2 + (c[2] - s) ** 2)
        if d > 1e-12:
            n[0], n[1], n[2] = c[0] / d, c[1] / d, (c[2] - s) / d
        else:   # on the centre or the capsule's axis: radial (along z, a capsule's is deeper)
            n[0], n[1], n[2] = 1.0, 0.0, 0.0
        q[0], q[1], q[2] = dims[0] * n[0], dims[0] * n[1], s + dims[0] * n[2]
        return d - dims[0]
    if kind == 1:                                   # box of half sides dims
        outside = False
        for k in range(3):
            q[k] = min(max(c[k], -dims[k]), dims[k])
            outside = outside or abs(c[k]) > dims[k]
        if outside:
            d = np.sqrt((c[0] - q[0]) ** 2 + (c[1] - q[1]) ** 2 + (c[2] - q[2]) ** 2)
            for k in range(3):
                n[k] = (c[k] - q[k]) / d
            return d
        face, depth = 0, dims[0] - abs(c[0])
        for k in range(1, 3):
            if dims[k] - abs(c[k]) < depth:
                face, depth = k, dims[k] - abs(c[k])
        sign = 1.0 if c[face] >= 0.0 else -1.0
        for k in range(3):
            n[k] = 0.0
        n[face] = sign
        q[face] = sign * dims[face]
        return -depth
    # cylinder: radius dims[0], half length dims[1] along z
    rho = np.sqrt(c[0] ** 2 + c[1] ** 2)
    ux, uy = (c[0] / rho, c[1] / rho) if rho > 1e-12 else (1.0, 0.0)
    sz = 1.0 if c[2] >= 0.0 else -1.0
    r_out, z_out = rho > dims[0], abs(c[2]) > dims[1]
    if not r_out and not z_out:                     # inside: the side or a cap, least depth
        if dims[0] - rho < dims[1] - abs(c[2]):
            n[0], n[1], n[2] = ux, uy, 0.0
            q[0], q[1], q[2] = dims[0] * ux, dims[0] * uy, c[2]
            return rho - dims[0]
        n[0], n[1], n[2] = 0.0, 0.0, sz
        q[0], q[1], q[2] = c[0], c[1], sz * dims[1]
        return abs(c[2]) - dims[1]
    rq = dims[0] if r_out else rho
    q[0], q[1], q[2] = rq * ux, rq * uy, sz * dims[1] if z_out else c[2]
    d = np.sqrt((c[0] - q[0]) ** 2 + (c[1] - q[1]) ** 2 + (c[2] - q[2]) ** 2)
    for k in range(3):
        n[k] = (c[k] - q[k]) / d
    return d


@njit(cache=True, error_model="numpy")
def _sphere_shape_pairs(R, p, joint_a, joint_b, pa_local, pb_local, Rb_local, ra, kind, dims,
                        phi, normal, point_a, point_b):
    """Closed-form geometry of every pair of a sphere A (radius ra) and a shape B (``kind``,
    ``dims``); pairs with kind < 0 are left to coal. The sphere's centre goes into B's frame,
    the point-to-shape distance less ra is phi, and n, the witness points come back out."""
    B, P = phi.shape
    ca, rel, c, n, q = np.empty(3), np.empty(3), np.empty(3), np.empty(3), np.empty(3)
    Rb, pb = np.empty((3, 3)), np.empty(3)
    for b in range(B):
        for i in range(P):
            if kind[i] < 0:
                continue
            ja, jb = joint_a[i], joint_b[i]
            compose(R[b, jb], p[b, jb], Rb_local[i], pb_local[i], Rb, pb)
            for k in range(3):
                ca[k] = p[b, ja, k]
                for m in range(3):
                    ca[k] += R[b, ja, k, m] * pa_local[i, m]
                rel[k] = ca[k] - pb[k]
            for k in range(3):                      # c = Rb^T (ca - pb)
                c[k] = Rb[0, k] * rel[0] + Rb[1, k] * rel[1] + Rb[2, k] * rel[2]
            phi[b, i] = _point_shape(c, kind[i], dims[i], n, q) - ra[i]
            for k in range(3):
                nk = Rb[k, 0] * n[0] + Rb[k, 1] * n[1] + Rb[k, 2] * n[2]
                normal[b, i, k] = nk
                point_a[b, i, k] = ca[k] - ra[i] * nk
                point_b[b, i, k] = pb[k] + Rb[k, 0] * q[0] + Rb[k, 1] * q[1] + Rb[k, 2] * q[2]


@njit(cache=True, error_model="numpy")
def _relative_jacobians(Jw, point_a, point_b, mask_a, mask_b, J):
    """J = S_a (J_v - [p_a]x J_w) - S_b (J_v - [p_b]x J_w) for every pair (world frame)."""
    B, P = point_a.shape[:2]
    nv = Jw.shape[2]
    for b in range(B):
        for i in range(P):
            ax, ay, az = point_a[b, i, 0], point_a[b, i, 1], point_a[b, i, 2]
            bx, by, bz = point_b[b, i, 0], point_b[b, i, 1], point_b[b, i, 2]
            for a in range(nv):
                vx, vy, vz = Jw[b, 0, a], Jw[b, 1, a], Jw[b, 2, a]
                wx, wy, wz = Jw[b, 3, a], Jw[b, 4, a], Jw[b, 5, a]
                sa, sb = mask_a[i, a], mask_b[i, a]
                # v_p = v_O + w x p
                J[b, i, 0, a] = sa * (vx + wy * az - wz * ay) - sb * (vx + wy * bz - wz * by)
                J[b, i, 1, a] = sa * (vy + wz * ax - wx * az) - sb * (vy + wz * bx - wx * bz)
                J[b, i, 2, a] = sa * (vz + wx * ay - wy * ax) - sb * (vz + wx * by - wy * bx)


@njit(cache=True, error_model="numpy")
def slot_summary(LAM, phi, normal, point_a, slot, h, forces, phis, normals, points):
    """Per fingertip slot: the sum of its pairs' forces (LAM / h) and the nearest pair's geometry.

    LAM, normal, point_a (B, P, 3); phi (B, P); slot (P,). Outputs forces, normals, points
    (B, nc, 3) and phis (B, nc).
    """
    B, P = phi.shape
    nc = phis.shape[1]
    for b in range(B):
        for k in range(nc):
            phis[b, k] = np.inf
            for c in range(3):
                forces[b, k, c] = 0.0
        for i in range(P):
            k = slot[i]
            if k < 0:
                continue
            for c in range(3):
                forces[b, k, c] += LAM[b, i, c] / h
            if phi[b, i] < phis[b, k]:
                phis[b, k] = phi[b, i]
                for c in range(3):
                    normals[b, k, c] = normal[b, i, c]
                    points[b, k, c] = point_a[b, i, c]
