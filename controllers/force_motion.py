"""Contact force-motion model with the coupling effect (paper Sec. II-C.1, Appendix E).

Forces follow docs/conventions.md: ``f`` is the force the object exerts ON the fingertip, in
the hand frame, so a pressing contact has ``n . f > 0`` with ``n`` the object's outward normal. The
paper's ``Lambda_ext`` is the force the finger applies to the object, ``Lambda_ext = -f``; the
stiffness matrices below are the paper's, ``dLambda_ext = K dP_d``, hence ``df = -K dP_d``.

Sign of the coupling term (eqs. 4, 20, 21), derived from first principles
-------------------------------------------------------------------------
Per contact, ``lambda_i = Kbar_i (p_d,i - p_c,i)`` (eq. 15/17): the force on the object grows
with how far the finger's desired point ``p_d`` sits inside the object past the contact point
``p_c``. The contact points move with the object, ``dP_c = G^T dx_u`` (eq. 3), and under the
quasi-static assumption the resultant wrench the fingers apply balances a constant external
wrench, so its change vanishes (eq. 20)::

    G dLambda = G Kbar (dP_d - G^T dx_u) = 0
    =>  dx_u / dP_d = + (G Kbar G^T)^-1 G Kbar                      (21, corrected sign)
    =>  K_coup = dLambda / dP_d = Kbar (I - G^T dx_u/dP_d)
               = Kbar - Kbar G^T (G Kbar G^T)^-1 G Kbar             (4, corrected sign)

The paper prints ``-`` in (21) and hence ``+`` in (4) (and the authors' code uses ``+``). The
``-`` of (4) is the physical one, as two checks show: (i) one finger pushing a free object
(``G = I`` on translations) gets ``K_coup = 0`` (the object just moves away) instead of
``2 Kbar``; (ii) ``G K_coup = 0``: a finger motion changes the contact forces only by internal
(self-balancing) forces, which is exactly what equilibrium demands. ``tests/controllers``
holds it against MuJoCo (dLambda/dP_d measured by pushing one finger of a grasp).

Constrained objects: ``G`` keeps only the rows of the object's free directions (a basis
``S`` of its motion, ``G_S = S^T G``), and of those only the ones along which the contacts
hold the object (the range of ``G_S Kbar G_S^T``). Directions outside that range move the
object without changing any force (``v^T G Kbar G^T v = 0`` implies ``Kbar G^T v = 0`` for
PSD ``Kbar``), so dropping them leaves ``G Kbar G^T`` full rank and ``K_coup`` unchanged.
A fixed object has no rows: ``K_coup = Kbar``.

Friction matters for the coupling. With Table III's ``K_e = k_e n n^T`` every contact is
rank one, and a free object held by fewer than 7 such contacts (4 fingertips) has no internal
force (``G N`` has full column rank): then ``K_coup = 0`` exactly, no finger motion could change
a force, and the MPC does nothing. Real (and MuJoCo) fingertips stick by friction, which the
tangential stiffness ``k_t`` of ``mpc.MpcParams`` adds to ``K_e``; with it eq. (4) matches the
forces MuJoCo measures when each finger of an Allegro grasp is pushed (the signs of every
cross-coupling term included), see ``tests/evals/test_grasp_eval.py``.
"""

from __future__ import annotations

import numpy as np
from numba import njit


def contact_stiffness(J_s: np.ndarray, K_P: np.ndarray, K_e: np.ndarray) -> np.ndarray:
    """Equivalent stiffness of one contact, eq. (15): ``(I + K_e K_r^-1)^-1 K_e``.

    J_s (3, nq) contact point Jacobian; K_P (nq,) or (nq, nq) joint stiffness;
    K_e (3, 3) environment stiffness. Returns Kbar_s (3, 3), ``K_r^-1 = J_s K_P^-1 J_s^T``.
    """
    K_P = np.asarray(K_P, dtype=float)
    Kp_inv_JT = (J_s / K_P).T if K_P.ndim == 1 else np.linalg.solve(K_P, J_s.T)
    K_r_inv = J_s @ Kp_inv_JT
    return np.linalg.solve(np.eye(3) + K_e @ K_r_inv, K_e)


@njit(cache=True, error_model="numpy")
def stacked_stiffness(J: np.ndarray, K_P: np.ndarray, K_e: np.ndarray) -> np.ndarray:
    """Decoupled stiffness of all contacts, eqs. (17)-(19): ``blkdiag(Kbar_s,1, ...)``.

    J (nc, 3, nq) contact Jacobians; K_P (nq,) diagonal joint stiffness; K_e (nc, 3, 3).
    Returns (3nc, 3nc); each block is eq. (15). Compiled (numba), as is the rest of the
    per-tick model: it runs at every tracker tick, where numpy's per-call overhead dominates.
    """
    nc = J.shape[0]
    Kbar = np.zeros((3 * nc, 3 * nc))
    for i in range(nc):
        K_r_inv = (J[i] / K_P) @ np.ascontiguousarray(J[i].T)
        Kbar[3 * i : 3 * i + 3, 3 * i : 3 * i + 3] = np.linalg.solve(
            np.eye(3) + K_e[i] @ K_r_inv, K_e[i])
    return Kbar


@njit(cache=True, error_model="numpy")
def grasp_matrix(points: np.ndarray, center: np.ndarray) -> np.ndarray:
    """Grasp matrix of point contacts, eq. (3): ``w = G Lambda``, ``dP_c = G^T dx_u``.

    points (nc, 3) contact points, center (3,) the object's reference point, both in the hand
    frame. Returns G (6, 3nc): rows force (3) then torque about ``center`` (3), the torque
    block of contact i being ``[p_i - center]_x``; ``dx_u`` is the object twist (translation,
    rotation vector) in the hand frame.
    """
    nc = points.shape[0]
    G = np.zeros((6, 3 * nc))
    for i in range(nc):
        rx, ry, rz = points[i, 0] - center[0], points[i, 1] - center[1], points[i, 2] - center[2]
        j = 3 * i
        G[0, j], G[1, j + 1], G[2, j + 2] = 1.0, 1.0, 1.0
        G[3, j + 1], G[3, j + 2] = -rz, ry
        G[4, j], G[4, j + 2] = rz, -rx
        G[5, j], G[5, j + 1] = -ry, rx
    return G


def reduce_grasp_matrix(
    G: np.ndarray, Kbar: np.ndarray, motion_basis: np.ndarray | None = None, rtol: float = 1e-9
) -> np.ndarray:
    """Rows of G for the object's free directions along which the contacts hold it (App. E.3).

    G (6, 3nc); Kbar (3nc, 3nc); motion_basis S (6, m) spans the object's allowed twists
    (None: free object, S = I; hinge: the axis twist; fixed: shape (6, 0)). Returns
    G_r (r, 3nc) with ``G_r Kbar G_r^T`` full rank r <= m.
    """
    return held_rows(free_rows(G, motion_basis), Kbar, rtol)


def free_rows(G: np.ndarray, motion_basis: np.ndarray | None) -> np.ndarray:
    """``G_S = S^T G`` (m, 3nc): the rows of G for the object's allowed twists S (6, m)
    (None: a free object, G itself)."""
    return np.ascontiguousarray(G if motion_basis is None else motion_basis.T @ G, dtype=float)


@njit(cache=True, error_model="numpy")
def held_rows(G_S: np.ndarray, Kbar: np.ndarray, rtol: float = 1e-9) -> np.ndarray:
    """Of the free rows G_S (m, 3nc), the combinations along which the contacts hold the
    object: G_r (r, 3nc), ``G_r Kbar G_r^T`` full rank (see :func:`reduce_grasp_matrix`)."""
    if G_S.shape[0] == 0:
        return G_S
    M = G_S @ Kbar @ np.ascontiguousarray(G_S.T)
    w, V = np.linalg.eigh(0.5 * (M + M.T))
    keep = w > rtol * w[-1] if w[-1] > 0 else np.zeros(w.size, np.bool_)
    return np.ascontiguousarray(V[:, keep].T) @ G_S


def coupled_stiffness(
    Kbar: np.ndarray, G: np.ndarray, motion_basis: np.ndarray | None = None
) -> np.ndarray:
    """Coupled stiffness ``K_coup = dLambda/dP_d`` through the object, eq. (4) (sign corrected).

    Kbar (3nc, 3nc) from :func:`stacked_stiffness`; G (6, 3nc) from :func:`grasp_matrix`;
    motion_basis as in :func:`reduce_grasp_matrix`. Returns (3nc, 3nc):
    ``Kbar - Kbar G_r^T (G_r Kbar G_r^T)^-1 G_r Kbar`` (see the module docstring).
    """
    return coupled_stiffness_free_rows(Kbar, free_rows(G, motion_basis))


@njit(cache=True, error_model="numpy")
def coupled_stiffness_free_rows(Kbar: np.ndarray, G_S: np.ndarray) -> np.ndarray:
    """:func:`coupled_stiffness` from the free rows ``G_S`` (m, 3nc) of :func:`free_rows`."""
    G_r = held_rows(G_S, Kbar)
    if G_r.shape[0] == 0:
        return Kbar.copy()
    KGt = Kbar @ np.ascontiguousarray(G_r.T)
    return Kbar - KGt @ np.linalg.solve(G_r @ KGt, np.ascontiguousarray(KGt.T))


@njit(cache=True, error_model="numpy")
def continuous_dynamics(
    J: np.ndarray,
    K_P: np.ndarray,
    K_D: np.ndarray,
    K_coup: np.ndarray,
    force_basis: np.ndarray,
    f: np.ndarray,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Linear force-motion model, eq. (5), in the state ``s = [q; q_d; lam]``.

    ``ds = A s + B u + c``. J (3nc, nq) stacked contact Jacobian (eq. 19); K_P, K_D (nq,)
    diagonal joint gains; K_coup (3nc, 3nc). With ``f = -Lambda_ext`` (docs/conventions.md)::

        dq   = u + K_D^-1 (K_P (q_d - q) + J^T f)
        dq_d = u
        df   = -K_coup J u

    The force enters the state in the coordinates ``lam = F^T f`` of an orthonormal basis
    F = force_basis (3nc, m) (F = I: the full model); the rest of the measured force f (3nc,),
    ``f - F F^T f``, is held constant and enters c (f = 0: no constant term). With Table III's
    ``K_e = k_e n n^T``, ``K_coup`` maps into the span of the normals
    (``Kbar_s = k n n^T / (1 + k n^T K_r^-1 n)``),
    so F = blkdiag(n_i) (lam = normal forces) is exact; with a tangential (friction) stiffness
    too, the normal forces are still exact and only the change of the tangential forces'
    torque on the fingers (J^T df_t) is left out. Returns A (ns, ns), B (ns, nq), c (ns,),
    ns = 2 nq + m.
    """
    F = force_basis
    nq, m = J.shape[1], F.shape[1]
    ns = 2 * nq + m
    A = np.zeros((ns, ns))
    B = np.zeros((ns, nq))
    Jt = np.ascontiguousarray(J.T)
    JtF = Jt @ F
    for i in range(nq):
        A[i, i], A[i, nq + i] = -K_P[i] / K_D[i], K_P[i] / K_D[i]
        A[i, 2 * nq :] = JtF[i] / K_D[i]
        B[i, i] = B[nq + i, i] = 1.0
    Ft = np.ascontiguousarray(F.T)
    B[2 * nq :] = -Ft @ (K_coup @ J)
    c = np.zeros(ns)
    c[:nq] = (Jt @ (f - F @ (Ft @ f))) / K_D
    return A, B, c


@njit(cache=True, error_model="numpy")
def discretize(
    A: np.ndarray, B: np.ndarray, c: np.ndarray, dt: float
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Forward-Euler discretisation on the MPC grid: ``s_{k+1} = (I + dt A) s_k + dt (B u_k + c)``.

    The fastest time constant of eq. (5) is K_D/K_P (0.25 s with the paper's gains), well above
    dt = 0.03 s, so Euler is accurate and keeps the QP pattern sparse.
    """
    return np.eye(A.shape[0]) + dt * A, dt * B, dt * c
