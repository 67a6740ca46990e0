"""The closed-form sphere-shape geometry of planners/contacts.py against coal.distance."""

from __future__ import annotations

import coal
import numpy as np
import pytest

from inhand.models import load_scene
from inhand.planners.contacts import _shape_dims, _shape_kind, _sphere_shape_pairs

SHAPES = {
    "sphere": coal.Sphere(0.03),
    "box": coal.Box(0.12, 0.08, 0.06),
    "capsule": coal.Capsule(0.012, 0.08),
    "cylinder": coal.Cylinder(0.03, 0.06),
}


def _random_rotation(rng: np.random.Generator) -> np.ndarray:
    q, r = np.linalg.qr(rng.normal(size=(3, 3)))
    q = q * np.sign(np.diag(r))
    return q if np.linalg.det(q) > 0 else -q


def _closed_form(shape: coal.CollisionGeometry, radius: float, centres: np.ndarray,
                 Rb: np.ndarray, pb: np.ndarray) -> tuple[np.ndarray, ...]:
    """The kernel on B states of one pair: sphere A at centres (B, 3) on joint 0 (identity),
    shape B at (Rb, pb) on joint 1."""
    n = centres.shape[0]
    R = np.zeros((n, 2, 3, 3))
    R[:, 0] = np.eye(3)
    R[:, 1] = Rb
    p = np.zeros((n, 2, 3))
    p[:, 0] = centres
    p[:, 1] = pb
    phi, normal = np.empty((n, 1)), np.empty((n, 1, 3))
    pa_out, pb_out = np.empty((n, 1, 3)), np.empty((n, 1, 3))
    kind = np.array([_shape_kind(coal.Sphere(radius), shape)])
    _sphere_shape_pairs(R, p, np.array([0]), np.array([1]), np.zeros((1, 3)), np.zeros((1, 3)),
                        np.eye(3)[None], np.array([radius]), kind, _shape_dims(shape)[None],
                        phi, normal, pa_out, pb_out)
    return phi[:, 0], normal[:, 0], pa_out[:, 0], pb_out[:, 0]


@pytest.mark.parametrize("name", list(SHAPES))
def test_sphere_against_shape_matches_coal(name):
    """Signed distance, normal (B to A) and witness points, outside and in penetration up to
    twice the fingertip's radius (its centre inside the shape), as coal.distance reports them."""
    rng = np.random.default_rng(7)
    shape, radius = SHAPES[name], 0.01
    Rb, pb = _random_rotation(rng), rng.normal(scale=0.1, size=3)
    dims = _shape_dims(shape)
    extent = dims + (dims[0] if name in ("sphere", "capsule", "cylinder") else 0.0)
    local = rng.uniform(-1.0, 1.0, size=(3000, 3)) * (extent + 0.03)
    centres = local @ Rb.T + pb
    phi, normal, point_a, point_b = _closed_form(shape, radius, centres, Rb, pb)
    req, res = coal.DistanceRequest(), coal.DistanceResult()
    req.enable_signed_distance = True
    TB = coal.Transform3s(Rb, pb)
    checked = inside = 0
    for b, c in enumerate(centres):
        res.clear()
        d = coal.distance(coal.Sphere(radius), coal.Transform3s(np.eye(3), c), shape, TB, req, res)
        if d < -2.0 * radius:    # far deeper than a fingertip gets
            continue
        checked += 1
        inside += d < -radius    # the sphere's centre inside the shape
        if name == "cylinder" and d < -radius:
            # coal takes the side for a centre inside a cylinder; the least depth is the nearer
            # surface (side or cap)
            rho, z = np.hypot(*local[b, :2]), abs(local[b, 2])
            assert phi[b] == pytest.approx(-min(dims[0] - rho, dims[1] - z) - radius, abs=1e-9)
            continue
        assert phi[b] == pytest.approx(d, abs=1e-6), (name, local[b])
        np.testing.assert_allclose(normal[b], -res.normal, atol=1e-5, err_msg=f"{name} {local[b]}")
        np.testing.assert_allclose(point_a[b], res.getNearestPoint1(), atol=1e-5)
        np.testing.assert_allclose(point_b[b], res.getNearestPoint2(), atol=1e-5)
    assert checked > 500 and inside > 20      # centres outside and inside were compared


def test_pairs_of_two_non_spheres_are_left_to_coal():
    assert _shape_kind(coal.Box(1, 1, 1), coal.Box(1, 1, 1)) == -1
    assert _shape_kind(coal.Cylinder(1, 1), coal.Box(1, 1, 1)) == -1
    assert _shape_kind(coal.Sphere(1), coal.Box(1, 1, 1)) == 1


@pytest.mark.parametrize(("name", "local", "depth"), [
    ("capsule", (0.0, 0.0, 0.0), 0.012),       # on the axis: the side is the nearest surface
    ("capsule", (0.0, 0.0, 0.03), 0.012),
    ("sphere", (0.0, 0.0, 0.0), 0.03),
    ("box", (0.06, 0.04, 0.0), 0.0),           # on an edge
    ("box", (0.0, 0.0, 0.0), 0.03),            # the centre: the nearest face (z)
    ("cylinder", (0.0, 0.0, 0.0), 0.03),       # on the axis
    ("cylinder", (0.03, 0.0, 0.03), 0.0),      # on the rim
])
def test_degenerate_centres_have_a_consistent_normal_and_witness(name, local, depth):
    """A centre on a shape's centre, axis, edge or rim: phi is minus the depth, and the
    witness point on B is on B's surface, ``depth`` from the centre along the normal."""
    shape, radius = SHAPES[name], 0.01
    c = np.array(local, float)[None]
    phi, normal, point_a, point_b = _closed_form(shape, radius, c, np.eye(3), np.zeros(3))
    assert phi[0] == pytest.approx(-depth - radius, abs=1e-12)
    np.testing.assert_allclose(np.linalg.norm(normal[0]), 1.0, atol=1e-12)
    np.testing.assert_allclose(point_b[0], c[0] + depth * normal[0], atol=1e-12)
    np.testing.assert_allclose(point_a[0], c[0] - radius * normal[0], atol=1e-12)
    req, res = coal.DistanceRequest(), coal.DistanceResult()
    req.enable_signed_distance = True
    probe = point_b[0] + 1e-4 * normal[0]     # just outside, along the outward normal
    d = coal.distance(coal.Sphere(1e-6), coal.Transform3s(np.eye(3), probe), shape,
                      coal.Transform3s(), req, res)
    assert d == pytest.approx(1e-4 - 1e-6, abs=1e-9)   # point_b is on B's surface


@pytest.mark.parametrize(("name", "env_pairs"), [
    ("leap_open_door", 0),       # the handle turns about its axis over the plate: inert
    ("leap_open_box", 1),        # the lid against the box: kept
    ("leap_rotate_card", 4),     # the card's supports on the table: kept
])
def test_an_object_environment_pair_no_dof_can_move_is_left_out(name: str,
                                                                env_pairs: int) -> None:
    from inhand.planners.cqdc import CqdcModel

    scene = load_scene(name)
    contacts = CqdcModel(scene).contacts
    assert int((contacts.slot < 0).sum()) == env_pairs
    assert int((contacts.slot >= 0).sum()) == len(scene.fingertip_geoms) * len(
        scene.object_geoms + scene.env_geoms)      # every fingertip pair stays
