"""The smoothed CQDC contact model (paper Appendix B, eqs. 7-10; Pang et al.).

Quasi-dynamic time stepping ``x+ = f(x, u) = x (+) h v`` where ``v`` solves the log-barrier
smoothed SOCP of eq. (8) (see ``cqdc_solver``) with

- ``Q = blkdiag(M_u scaled, K_a h^2)`` (object dofs first, as in ``x = [x_u; x_a]``); the
  object's mass matrix is scaled as in the reference code: its largest diagonal entry becomes
  ``min(K_a) h^2 / mass_scale`` (``mass_scale`` <= 0: the unscaled mass matrix),
- ``c = -h [tau_u; K_a u]``: the joint stiffness pulls the hand toward the commanded position
  ``q_a + u`` (``tau = K_a (q_a_cmd - q_a)``); ``tau_u`` is gravity on the object. The hand is
  taken as gravity-compensated (position-controlled servos), so no gravity acts on it,
- one point contact per candidate pair (``contacts.ContactSet``), active when ``phi <= phi_active``
  (0.1 m) and the dofs can change its distance (``n^T J != 0``), friction coefficient ``mu``
  (``mu_env`` and the barrier weight ``kappa_env`` for object-environment pairs: a table).

Paper notation: eq. (7)'s ``dx`` is this ``v`` (a velocity) and its ``phi_i`` is ``phi_i / h``,
which is how the authors' code (Pang's quasistatic simulator) states the problem; ``kappa``
keeps its meaning (log-barrier weight, 100 in the paper).

Forces are the cone duals divided by h: the force the object (or the environment) exerts on
the fingertip, in the hand frame, positive along the outward normal when pressing
(docs/conventions.md). Gradients (eq. 9) by the implicit function theorem on the stationarity
condition ``F(v, x, u) = Q v + c - sum_i J_i^T lambda_i = 0``: ``dv = -H^-1 dF``, with
``dF/dx`` from numerical differences of the contact geometry (J, n, phi; eq. 10) that perturb
several dofs at once when they move disjoint sets of contacts (the hand's tree structure: one
joint of every finger per evaluation), the duals' response to it linearised in closed form
(``_contact_differences``), and ``dF/du`` in closed form.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
import pinocchio as pin

from inhand.core.errors import UserError
from inhand.core.scene_params import per_joint
from inhand.planners import cqdc_solver
from inhand.planners.contacts import Contacts, ContactSet, slot_summary

# the scene parameters of the model (``Scene.planning``; ``CqdcModel(scene, **overrides)``)
PARAMETERS = ("h", "kappa", "kappa_env", "K_a", "mass_scale", "mu", "mu_env", "phi_active",
              "newton_tol", "fd_eps")


@dataclass(frozen=True)
class StepResult:
    """One step, or B steps (``step_batch``: every field with a leading B axis).

    x_next (nq,); forces (nc, 3) [N, on the fingertip, hand frame]; normals (nc, 3) (outward
    from the object); points (nc, 3) (witness point on the fingertip); phi (nc,) [m] (per
    fingertip slot: the nearest pair's geometry, the sum of its pairs' forces); v (nv,) the
    solved velocity; status (0 = converged, see cqdc_solver); iterations; env_forces (ne, 3)
    [N, hand frame] the force each object-environment pair (``ContactSet.slot == -1``, in pair
    order: support geometry by environment geometry) exerts on the object (a table's normal
    and friction forces)."""

    x_next: np.ndarray
    forces: np.ndarray
    normals: np.ndarray
    points: np.ndarray
    phi: np.ndarray
    v: np.ndarray
    status: int | np.ndarray
    iterations: int | np.ndarray
    env_forces: np.ndarray


@dataclass(frozen=True)
class Problem:
    """The smoothed SOCP of B states: Q (B, nv, nv), c (B, nv), contacts of all pairs, active
    (B, P). Stationarity: Q v + c = sum_i J_i^T lambda_i."""

    Q: np.ndarray
    c: np.ndarray
    contacts: Contacts
    active: np.ndarray


class CqdcData:
    """Per-user workspace: Pinocchio data (not thread-safe; one per thread or process)."""

    def __init__(self, model: pin.Model) -> None:
        self.pin = model.createData()
        # (P,) [m] subtracted from each pair's signed distance, or None: the user's estimate of
        # the model's geometric error (``Cimpc.phi_offset``: compensate_penetration, _gap)
        self.phi_offset: np.ndarray | None = None


class CqdcModel:
    """The CQDC dynamics of one scene (constant after construction; share it read-only).

    nq, nv: configuration / tangent sizes of x = [x_u; x_a]; nu = nq_a; nc = fingertip slots.
    """

    def __init__(self, scene: Any, **overrides: Any) -> None:
        unknown = set(overrides) - set(PARAMETERS)
        if unknown:
            raise UserError(f"unknown CQDC parameter(s): {', '.join(sorted(unknown))}")
        p = scene.with_params(**overrides).planning
        self.model, gmodel = scene.pin_model()
        self.nq, self.nv = self.model.nq, self.model.nv
        self.nq_u, self.nv_u, self.nu = scene.nq_u, scene.nv_u, scene.nq_a
        if self.nv - self.nv_u != self.nu or self.nq - self.nq_u != self.nu:
            raise UserError("CQDC needs 1-dof hand joints after the object's joints")
        if p.gravity is not None:
            self.model.gravity = pin.Motion(np.r_[p.gravity, 0.0, 0.0, 0.0])
        self.h = p.h
        self.kappa = p.kappa
        self.phi_active = p.phi_active
        self.newton_tol = p.newton_tol
        self.fd_eps = p.fd_eps
        self.K_a = per_joint(p.K_a, self.nu, "K_a")
        self.contacts = ContactSet(self.model, gmodel, tuple(scene.fingertip_geoms),
                                   tuple(scene.object_geoms), tuple(scene.env_geoms),
                                   tuple(scene.support_geoms) or None)
        self.nc = self.contacts.n_slots
        mu_tip = np.broadcast_to(np.asarray(p.mu, dtype=float), (self.nc,))
        slot = self.contacts.slot
        self.mu = np.where(slot >= 0, mu_tip[np.maximum(slot, 0)], p.mu_env)
        # per-pair barrier weights kappa / kappa_i: object-environment pairs smoothed with
        # their own kappa_env (a stiffer table: its force at a distance does not lift a light
        # object off it)
        kappa_env = p.kappa if p.kappa_env is None else p.kappa_env
        self.barrier_weight = np.where(slot >= 0, 1.0, p.kappa / kappa_env)
        self._mass_scale = p.mass_scale
        data = self.model.createData()
        # the object's mass matrix and gravity at random configurations: what does not change
        # with the configuration (a card on slides and a vertical hinge through its centre of
        # mass) is computed once, not per state
        samples = [pin.randomConfiguration(self.model, -np.ones(self.nq), np.ones(self.nq))
                   for _ in range(8)]
        masses = [self._object_mass(data, x) for x in samples]
        self._mass_varies = any(not np.allclose(M, masses[0], rtol=1e-12, atol=1e-15)
                                for M in masses)
        gravity = [self.h * pin.computeGeneralizedGravity(self.model, data, x)[:self.nv_u]
                   for x in samples]
        self._object_gravity = self.nv_u > 0 and any(np.abs(g).max() > 1e-12 for g in gravity)
        self._gravity_varies = any(not np.allclose(g, gravity[0], rtol=1e-12, atol=1e-15)
                                   for g in gravity)
        self._c_gravity = gravity[0] if self.nv_u else np.zeros(0)   # when constant
        self._Q = np.zeros((self.nv, self.nv))
        self._Q[self.nv_u:, self.nv_u:] = np.diag(self.K_a * self.h**2)
        self._Q[:self.nv_u, :self.nv_u] = self._object_mass(data, pin.neutral(self.model))
        self._dc_du = np.zeros((self.nv, self.nu))
        self._dc_du[self.nv_u:] = -self.h * np.diag(self.K_a)
        self._groups = self._colour_groups()
        structure = (self._Q != 0).astype(float)  # Q's pattern; the object's block as dense
        structure[:self.nv_u, :self.nv_u] = 1.0
        self._perm = np.empty(self.nv, dtype=np.int64)
        self._first = np.empty(self.nv, dtype=np.int64)
        cqdc_solver.profile(structure, self.contacts.cols, self.contacts.ncol, self._perm,
                            self._first)
        self._group_of = np.empty(self.nv, dtype=int)
        for g, dofs in enumerate(self._groups):
            self._group_of[dofs] = g
        self._moved = self.contacts.moved_by().astype(float)  # (P, nv)
        self._perturb = np.zeros((len(self._groups), self.nv))  # one tangent step per group
        for g, dofs in enumerate(self._groups):
            self._perturb[g, dofs] = self.fd_eps

    # ---------------------------------------------------------------- configuration manifold
    def integrate(self, x: np.ndarray, dx: np.ndarray) -> np.ndarray:
        """x (+) dx: x (nq,), dx (nv,) -> (nq,); quaternions stay unit."""
        return pin.integrate(self.model, np.asarray(x, float), np.asarray(dx, float))

    def difference(self, x0: np.ndarray, x1: np.ndarray) -> np.ndarray:
        """x1 (-) x0: the tangent dx (nv,) with x0 (+) dx = x1."""
        return pin.difference(self.model, np.asarray(x0, float), np.asarray(x1, float))

    def make_data(self) -> CqdcData:
        return CqdcData(self.model)

    # ---------------------------------------------------------------- the problem (eq. 8)
    def _object_mass(self, data: pin.Data, x: np.ndarray) -> np.ndarray:
        M_u = pin.crba(self.model, data, x)[:self.nv_u, :self.nv_u]
        M_u = np.triu(M_u) + np.triu(M_u, 1).T
        if self._mass_scale > 0 and self.nv_u:
            M_u = M_u * (self.K_a.min() * self.h**2 / M_u.diagonal().max() / self._mass_scale)
        return M_u

    def _object_terms(self, data: pin.Data, X: np.ndarray, U: np.ndarray | None) -> tuple:
        """Q (B, nv, nv) and c (B, nv) of the states X (B, nq), commands U (B, nu) or None."""
        B = X.shape[0]
        Q = np.repeat(self._Q[None], B, axis=0)
        c = np.zeros((B, self.nv))
        if self._object_gravity and not self._gravity_varies:   # c_u = -h tau_u = h g_u
            c[:, :self.nv_u] = self._c_gravity
        for b in range(B) if self._mass_varies or self._gravity_varies else ():
            if self._mass_varies:
                Q[b, :self.nv_u, :self.nv_u] = self._object_mass(data, X[b])
            if self._object_gravity:
                c[b, :self.nv_u] = self.h * pin.computeGeneralizedGravity(
                    self.model, data, X[b])[:self.nv_u]
        if U is not None:
            c[:, self.nv_u:] = -self.h * U * self.K_a
        return Q, c

    def problem(self, data: CqdcData, X: np.ndarray, U: np.ndarray) -> Problem:
        """Assemble the smoothed SOCPs of the states X (B, nq) and commands U (B, nu)."""
        X, U = self._check(X, U)
        Q, c = self._object_terms(data.pin, X, U)
        contacts = self._contacts(data, X)
        # active: near enough, and the dofs can change the pair's distance (a pair whose normal
        # the joints already constrain, e.g. a hinged handle over a plate, a planar board on a
        # table, would only add friction at a distance, or be infeasible in penetration)
        rate = np.abs(np.einsum("bpk,bpkn->bpn", contacts.normal, contacts.J)).max(axis=2)
        return Problem(Q, c, contacts, (contacts.phi <= self.phi_active) & (rate > 1e-9))

    def _contacts(self, data: CqdcData, X: np.ndarray) -> Contacts:
        """The contact geometry of the states X (B, nq), with ``data.phi_offset`` applied."""
        contacts = self.contacts.evaluate(self.contacts.kinematics(X))
        if data.phi_offset is not None:
            contacts.phi[:] -= data.phi_offset
        return contacts

    def _check(self, X: np.ndarray, U: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        X = np.ascontiguousarray(X, dtype=float)
        U = np.ascontiguousarray(U, dtype=float)
        if X.ndim != 2 or X.shape[1] != self.nq or U.shape != (X.shape[0], self.nu):
            raise UserError(f"CQDC expects X (B, {self.nq}) and U (B, {self.nu}); "
                            f"got {X.shape} and {U.shape}")
        if not (np.isfinite(X).all() and np.isfinite(U).all()):
            raise UserError("CQDC got a non-finite state or command")
        return X, U

    def _solve(self, prob: Problem) -> tuple[np.ndarray, ...]:
        B = prob.c.shape[0]
        P = self.contacts.n_pairs
        V = np.empty((B, self.nv))
        LAM = np.empty((B, P, 3))
        H = np.empty((B, self.nv, self.nv))
        status = np.empty(B, dtype=np.int64)
        iters = np.empty(B, dtype=np.int64)
        con = prob.contacts
        cs = self.contacts
        cqdc_solver.solve_batch(prob.Q, prob.c, con.J, cs.cols, cs.ncol, self._perm, self._first,
                                con.normal, con.phi / self.h, self.mu, self.barrier_weight,
                                prob.active, self.kappa,
                                self.newton_tol, V, LAM, H, status, iters)
        return V, LAM, H, status, iters

    # ---------------------------------------------------------------- forward
    def step_batch(self, data: CqdcData, X: np.ndarray, U: np.ndarray) -> StepResult:
        """B forward steps: X (B, nq), U (B, nu) -> StepResult of B steps."""
        prob = self.problem(data, X, U)
        V, LAM, _, status, iters = self._solve(prob)
        return self._result(np.asarray(X, float), prob, V, LAM, status, iters)

    def step(self, data: CqdcData, x: np.ndarray, u: np.ndarray) -> StepResult:
        """One forward step x+ = f(x, u): x (nq,), u (nu,) -> StepResult."""
        r = self.step_batch(data, np.asarray(x, float)[None], np.asarray(u, float)[None])
        return StepResult(r.x_next[0], r.forces[0], r.normals[0], r.points[0], r.phi[0],
                          r.v[0], int(r.status[0]), int(r.iterations[0]), r.env_forces[0])

    def _result(self, X, prob, V, LAM, status, iters) -> StepResult:
        B = X.shape[0]
        con = prob.contacts
        Xn = self.contacts.tree.integrate(X, self.h * V)
        forces = np.empty((B, self.nc, 3))
        normals = np.empty((B, self.nc, 3))
        points = np.empty((B, self.nc, 3))
        phis = np.empty((B, self.nc))
        slot_summary(LAM, con.phi, con.normal, con.point_a, self.contacts.slot, self.h, forces,
                     phis, normals, points)
        env_forces = LAM[:, self.contacts.slot < 0] / self.h
        return StepResult(Xn, forces, normals, points, phis, V, status, iters, env_forces)

    # ---------------------------------------------------------------- gradients (eqs. 9-10)
    def _colour_groups(self) -> list[np.ndarray]:
        """Dofs perturbed together: their contact sets (and the object's own terms) disjoint."""
        moved = self.contacts.moved_by()  # (P, nv)
        groups: list[list[int]] = []
        used: list[np.ndarray] = []
        for j in range(self.nv):
            terms = np.r_[moved[:, j], j < self.nv_u]
            for g, u in zip(groups, used, strict=True):
                if not (u & terms).any():
                    g.append(j)
                    u |= terms
                    break
            else:
                groups.append([j])
                used.append(terms.copy())
        return [np.array(g) for g in groups]

    def derivatives_batch(self, data: CqdcData, X: np.ndarray,
                          U: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """A (B, nv, nv) = d x+/d x, Bu (B, nv, nu) = d x+/d u in the tangent spaces (eq. 9)."""
        X, U = self._check(X, U)
        B, nv = X.shape[0], self.nv
        prob = self.problem(data, X, U)
        V, LAM, H, _, _ = self._solve(prob)
        eps = self.fd_eps
        G = len(self._groups)
        # perturbed states: every group of every state
        Xp = self.contacts.tree.integrate(np.repeat(X, G, axis=0), np.tile(self._perturb, (B, 1)))
        conp = self._contacts(data, Xp)
        Qp, cp = self._object_terms(data.pin, Xp, None)
        Qp = Qp.reshape(B, G, nv, nv)
        cp = cp.reshape(B, G, nv)
        c0 = prob.c.copy()
        c0[:, self.nv_u:] = 0.0  # U's part of c does not depend on x
        dgen = self._contact_differences(prob, conp, V, LAM) / eps  # (B, G, P, nv)
        dF = np.zeros((B, nv, nv + self.nu))
        # column j: the pairs dof j moves, from the evaluation that perturbed j
        dF[:, :, :nv] = -np.einsum("bjpn,pj->bnj", dgen[:, self._group_of], self._moved)
        for j in range(self.nv_u):  # the object's own terms (its mass matrix and gravity)
            g = self._group_of[j]
            dF[:, :, j] += (np.einsum("bij,bj->bi", Qp[:, g] - prob.Q, V) + cp[:, g] - c0) / eps
        dF[:, :, nv:] = self._dc_du
        dv = -np.linalg.solve(H, dF)  # (B, nv, nv + nu)
        A = np.empty((B, nv, nv))
        Bu = np.empty((B, nv, self.nu))
        for b in range(B):
            dq = self.h * V[b]
            Jq = pin.dIntegrate(self.model, X[b], dq, pin.ARG0)
            Jv = pin.dIntegrate(self.model, X[b], dq, pin.ARG1) * self.h
            A[b] = Jq + Jv @ dv[b, :, :nv]
            Bu[b] = Jv @ dv[b, :, nv:]
        return A, Bu

    def derivatives(self, data: CqdcData, x: np.ndarray,
                    u: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """A (nv, nv) = d x+/d x and B (nv, nu) = d x+/d u at (x, u), tangent spaces (eq. 9)."""
        A, Bu = self.derivatives_batch(data, np.asarray(x, float)[None],
                                       np.asarray(u, float)[None])
        return A[0], Bu[0]

    def _contact_differences(self, prob: Problem, conp: Contacts, V: np.ndarray,
                             LAM: np.ndarray) -> np.ndarray:
        """The change of every pair's J_i^T lambda_i (B, G, P, nv) at the velocities V (B, nv)
        from the states of ``prob`` to their perturbed states (``conp``: B * G states, the
        groups of each state in turn): the geometry (J, n, phi) by its difference, the
        barrier's response to it in closed form, lambda(w, n) linearised at the solution
        (duals LAM (B, P, 3)). A loaded contact's barrier is far too curved for a difference
        of lambda itself: a card pressed on its table moved its height column by 90 %."""
        con, active = prob.contacts, prob.active
        B, P = con.phi.shape
        G = conp.phi.shape[0] // B
        shape = (B, G, P)
        mu2 = (self.mu ** 2)[None, None, :, None]
        n0 = con.normal[:, None]                                          # (B, 1, P, 3)
        gn0 = (con.phi / self.h)[..., None] * con.normal
        w0 = np.einsum("bpkn,bn->bpk", con.J, V)[:, None] + gn0[:, None]  # (B, 1, P, 3)
        dJ = conp.J.reshape(*shape, 3, self.nv) - con.J[:, None]
        dn = conp.normal.reshape(*shape, 3) - n0
        gnp = (conp.phi / self.h).reshape(shape)[..., None] * conp.normal.reshape(*shape, 3)
        dw = np.einsum("bgpkn,bn->bgpk", dJ, V) + gnp - gn0[:, None]
        wn = np.einsum("bgpk,bgpk->bgp", w0, n0)[..., None]
        Ww = (1 + mu2) * wn * n0 - mu2 * w0                # W(n) w
        alpha = np.einsum("bgpk,bgpk->bgp", w0, Ww)[..., None]
        dn_w = np.einsum("bgpk,bgpk->bgp", dn, w0)[..., None]
        # lambda = 2 wt W w / (kappa alpha): its change with w and with n (through W)
        dWw = (1 + mu2) * (np.einsum("bgpk,bgpk->bgp", n0, dw)[..., None] * n0 + dn * wn
                           + n0 * dn_w) - mu2 * dw
        dalpha = 2 * np.einsum("bgpk,bgpk->bgp", Ww, dw)[..., None] + \
            2 * (1 + mu2) * wn * dn_w
        inside = (alpha > 0) & (wn > 0)
        # a state outside its cones (no strictly feasible point: no motion, no force) has none
        feasible = np.all(inside | ~active[:, None, :, None], axis=2, keepdims=True)
        ok = active[:, None, :, None] & inside & feasible
        scale = 2 * self.barrier_weight[None, None, :, None] / self.kappa
        with np.errstate(divide="ignore", invalid="ignore"):
            dlam = np.where(ok, scale * (dWw / alpha - Ww * dalpha / alpha ** 2), 0.0)
        lam = np.where(active[..., None], LAM, 0.0)
        return np.einsum("bgpkn,bpk->bgpn", dJ, lam) + np.einsum("bpkn,bgpk->bgpn", con.J, dlam)
