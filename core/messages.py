"""Typed, fixed-layout bus records: numpy structured dtypes with a header (stamp, seq).

A :class:`MessageType` is a name plus a packed little-endian structured dtype whose first field is
``header = (stamp <i8 [ns of the run clock], seq <u8)``. The type derives everything else from the
layout: a JSON Schema (for MCAP and tools), a fingerprint (for type checks between publisher and
subscriber) and a plain description that rebuilds the type in another process (recorder, player).

Sizes (joints, contacts, horizon) are parameters of the factory functions, never constants.
Arrays are float64 unless a field is an index, a flag or a count (docs/conventions.md).
"""

from __future__ import annotations

import hashlib
import json
from dataclasses import dataclass
from typing import Any

import numpy as np

from inhand.core.errors import UserError

HEADER = ("header", [("stamp", "<i8"), ("seq", "<u8")])
_F8 = "<f8"
# a description received from elsewhere (a publisher's type query, a log) is refused beyond these
MAX_RECORD_BYTES = 4 << 20          # far above any record of inhand (a plan: ~5-60 KB)
MAX_DEPTH = 8                      # nesting of structs
_KINDS = "biufS"                   # bool, integers, floats, fixed-width bytes

# a field spec: (name, dtype string, shape) or (name, dtype string) for a scalar
FieldSpec = tuple


@dataclass(frozen=True)
class MessageType:
    """A bus record type. Frozen; two types with the same name and layout compare equal."""

    name: str
    dtype: np.dtype

    def __post_init__(self) -> None:
        dt = np.dtype(self.dtype)
        if not dt.names or dt.names[0] != "header" or dt["header"] != np.dtype(HEADER[1]):
            raise UserError(f"message type {self.name!r}: first field must be {HEADER}")
        object.__setattr__(self, "dtype", dt)

    @property
    def itemsize(self) -> int:
        """Bytes of one record."""
        return self.dtype.itemsize

    def zeros(self) -> np.ndarray:
        """A writable 0-d record of this type, all zeros."""
        return np.zeros((), dtype=self.dtype)

    def describe(self) -> dict:
        """A JSON-able description (name + layout) that :meth:`from_description` rebuilds."""
        return {"name": self.name, "fields": _describe_fields(self.dtype)}

    @staticmethod
    def from_description(d: dict) -> MessageType:
        """Rebuild a type from :meth:`describe` output (e.g. announced by a publisher); UserError
        unless it is one: little-endian bool/int/float/bytes fields, structs nested at most
        MAX_DEPTH deep, records of at most MAX_RECORD_BYTES."""
        try:
            dt = np.dtype(_fields_from_description(d["fields"], MAX_DEPTH))
            if dt.itemsize > MAX_RECORD_BYTES:
                raise ValueError(f"records of {dt.itemsize} B, more than {MAX_RECORD_BYTES}")
            return MessageType(str(d["name"]), dt)
        except (KeyError, TypeError, ValueError, OverflowError) as exc:
            raise UserError(f"invalid message type description: {exc}") from None

    def fingerprint(self) -> str:
        """Stable 16-hex-digit hash of name + layout (independent of process and host)."""
        text = json.dumps(self.describe(), sort_keys=True, separators=(",", ":"))
        return hashlib.sha256(text.encode()).hexdigest()[:16]

    def schema(self) -> dict:
        """JSON Schema (draft 2020-12) of a record as :meth:`to_dict` renders it."""
        body = _schema_of(self.dtype)
        return {"$schema": "https://json-schema.org/draft/2020-12/schema", "title": self.name,
                **body}

    def to_dict(self, record: np.ndarray) -> dict:
        """The record as plain Python values (nested dicts / lists), matching :meth:`schema`."""
        return _to_builtin(np.asarray(record, dtype=self.dtype)[()], self.dtype)

    def from_dict(self, values: dict) -> np.ndarray:
        """A new 0-d record from :meth:`to_dict` output (missing fields stay zero)."""
        rec = self.zeros()
        _fill(rec, values)
        return rec

    def __repr__(self) -> str:
        return f"MessageType({self.name!r}, {self.itemsize} B, {self.fingerprint()})"


def define(name: str, fields: list[FieldSpec]) -> MessageType:
    """A message type from ``[(name, dtype, shape), ...]``; the header is prepended.

    Example: ``define("wrench", [("force", "<f8", (3,)), ("torque", "<f8", (3,))])``.
    """
    spec: list[Any] = [HEADER]
    for f in fields:
        fname, fdtype, *rest = f
        shape = rest[0] if rest else ()
        shape = (shape,) if isinstance(shape, int | np.integer) else tuple(shape)
        if any((not isinstance(s, int | np.integer)) or s < 0 for s in shape):
            raise UserError(f"message type {name!r}: field {fname!r} has a bad shape {shape}")
        base = np.dtype(fdtype)
        spec.append((fname, base.newbyteorder("<") if base.byteorder == ">" else base, shape))
    return MessageType(name, np.dtype(spec))


def _count(label: str, value: Any, minimum: int = 1) -> int:
    if isinstance(value, bool) or not isinstance(value, int | np.integer) or value < minimum:
        raise UserError(f"{label} must be an integer >= {minimum}, got {value!r}")
    return int(value)


def joint_state(n_joints: int) -> MessageType:
    """Joint positions q [rad], velocities dq [rad/s], efforts [N m], each (n_joints,)."""
    n = _count("n_joints", n_joints)
    return define("joint_state", [("q", _F8, (n,)), ("dq", _F8, (n,)), ("effort", _F8, (n,))])


def joint_command(n_joints: int) -> MessageType:
    """Commanded joint positions q_d [rad], (n_joints,); state_age [s]: how old (run clock) the
    joint_state it answers was when it was published, the producer's sensor-to-command
    latency (0: not measured, e.g. an open-loop producer)."""
    n = _count("n_joints", n_joints)
    return define("joint_command", [("q_d", _F8, (n,)), ("state_age", _F8)])


def tactile(n_contacts: int) -> MessageType:
    """Per-fingertip force [N] (on the fingertip), normal, point [m] (nc,3) in the hand frame,
    in_contact flag (nc,) u1."""
    nc = _count("n_contacts", n_contacts)
    return define("tactile", [("force", _F8, (nc, 3)), ("normal", _F8, (nc, 3)),
                              ("point", _F8, (nc, 3)), ("in_contact", "u1", (nc,))])


def object_pose() -> MessageType:
    """Object position (3,) [m] and quaternion (4,) (x, y, z, w) in the hand frame."""
    return define("object_pose", [("position", _F8, (3,)), ("quaternion", _F8, (4,))])


def object_state(nq_u: int, nv_u: int) -> MessageType:
    """The object's joint configuration q (nq_u,) and velocity dq (nv_u,) in the scene's order
    (hinge [rad], slide [m], planar [m, m, rad]; docs/conventions.md)."""
    nq, nv = _count("nq_u", nq_u), _count("nv_u", nv_u)
    return define("object_state", [("q", _F8, (nq,)), ("dq", _F8, (nv,))])


def door_state() -> MessageType:
    """The simulated door (open-door task): angle [rad] of the leaf on its hinge (0 closed,
    opening positive), velocity [rad/s], pull [rad] the door frame's turn (the wrist's pull as
    seen from the hand), latched u1 (1 while the latch holds the door closed)."""
    return define("door_state", [("angle", _F8), ("velocity", _F8), ("pull", _F8),
                                 ("latched", "u1")])


def goal() -> MessageType:
    """Target pose (position (3,), quaternion (4,) x,y,z,w), mode u1 (0 fixed target pose,
    1 constant velocity), angular_velocity (3,) [rad/s] and velocity (3,) [m/s; a Euclidean
    object joint (hinge, slide, planar): its first nq_u entries are the joint rates]."""
    return define("goal", [("position", _F8, (3,)), ("quaternion", _F8, (4,)), ("mode", "u1"),
                           ("angular_velocity", _F8, (3,)), ("velocity", _F8, (3,))])


def plan(nx: int, nu: int, nc: int, horizon: int) -> MessageType:
    """A CIMPC plan over N = horizon knots: t0 [ns], h [s], x (N+1,nx), u (N,nu),
    forces (N,nc,3) [N], normals (nc,3), points (N,nc,3) [m], phi (N,nc) [m], solve stats."""
    nx, nu = _count("nx", nx), _count("nu", nu)
    nc, n = _count("nc", nc, 0), _count("horizon", horizon)
    return define("plan", [
        ("t0", "<i8"), ("h", _F8), ("x", _F8, (n + 1, nx)), ("u", _F8, (n, nu)),
        ("forces", _F8, (n, nc, 3)), ("normals", _F8, (nc, 3)), ("points", _F8, (n, nc, 3)),
        ("phi", _F8, (n, nc)), ("cost", _F8), ("iterations", "<i4"), ("solve_time", _F8),
        ("status", "u1"),
    ])


def tracker_reference(n_contacts: int) -> MessageType:
    """The force reference a tracker solve used, per contact: force_ref (nc,) [N] the eq. (24)
    reference normal-force magnitude at the MPC's first knot (tick start + lead + dt), normal (nc,3)
    the unit normals it is tracked along (hand frame), active (nc,) u1 force-tracked (Table III
    threshold), force_measured (nc,) [N] the measured normal force, mode u1 (0 HFMC, 1 JSC,
    2 joints only: the fallback without a usable tactile reading), iterations i4 and status u1
    of the QP solve (OSQP's code: 1 solved, 2 solved inaccurate, 7 iteration limit; 0 any other,
    a failed solve)."""
    nc = _count("n_contacts", n_contacts)
    return define("tracker_reference", [
        ("force_ref", _F8, (nc,)), ("normal", _F8, (nc, 3)), ("active", "u1", (nc,)),
        ("force_measured", _F8, (nc,)), ("mode", "u1"), ("iterations", "<i4"), ("status", "u1"),
    ])


def status() -> MessageType:
    """A node heartbeat: timing figures in seconds, counts, state, measured rate [Hz].
    ``rejected``: the node's own count of bad input; ``bus_rejected``: bus input its process
    dropped as malformed or foreign (:attr:`inhand.runtime.bus.Bus.rejected`); ``untriggered``:
    the steps of a node with a ``trigger`` that went on its time-out instead."""
    return define("status", [
        ("node", "S32"), ("pid", "<i4"), ("ticks", "<u8"), ("period", _F8), ("budget", _F8),
        ("exec_p50", _F8), ("exec_p99", _F8), ("late_p50", _F8), ("late_p99", _F8),
        ("overruns", "<u8"), ("skipped", "<u8"), ("nonfinite", "<u8"), ("rejected", "<u8"),
        ("state", "u1"), ("rate", _F8), ("bus_rejected", "<u8"), ("untriggered", "<u8"),
    ])


def event() -> MessageType:
    """A supervisor event: kind, node, text (UTF-8 bytes, zero padded)."""
    return define("event", [("kind", "S32"), ("node", "S32"), ("text", "S256")])


# --- layout <-> description / schema ---------------------------------------------------------

def _describe_fields(dt: np.dtype) -> list[dict]:
    out = []
    for name in dt.names:
        sub = dt.fields[name][0]
        shape = list(sub.shape)
        base = sub.base if sub.shape else sub
        if base.names is not None:
            out.append({"name": name, "fields": _describe_fields(base), "shape": shape})
        else:
            out.append({"name": name, "dtype": base.str, "shape": shape})
    return out


def _fields_from_description(fields: list[dict], depth: int) -> list[tuple]:
    if not isinstance(fields, list) or not fields or depth < 0:
        raise ValueError("fields must be a non-empty list, structs nested at most "
                         f"{MAX_DEPTH} deep")
    spec = []
    for f in fields:
        if "fields" in f:
            base = np.dtype(_fields_from_description(f["fields"], depth - 1))
        else:
            base = np.dtype(str(f["dtype"]))
            if base.kind not in _KINDS or base.byteorder == ">":
                raise ValueError(f"field dtype {base.str} is not one of a bus record")
        shape = f.get("shape", [])
        if not isinstance(shape, list) or any(isinstance(n, bool) or not isinstance(n, int)
                                              or n < 0 for n in shape):
            raise ValueError(f"bad shape {shape!r}")
        spec.append((str(f["name"]), base, tuple(shape)))
    return spec


def _schema_of(dt: np.dtype) -> dict:
    if dt.shape:
        inner = _schema_of(dt.base)
        for n in reversed(dt.shape):
            inner = {"type": "array", "items": inner, "minItems": n, "maxItems": n}
        return inner
    if dt.names is not None:
        return {"type": "object", "properties": {n: _schema_of(dt.fields[n][0]) for n in dt.names},
                "required": list(dt.names), "additionalProperties": False}
    if dt.kind == "f":
        return {"type": "number"}
    if dt.kind in "iu":
        return {"type": "integer"}
    if dt.kind == "b":
        return {"type": "boolean"}
    if dt.kind == "S":
        return {"type": "string", "maxLength": dt.itemsize}
    raise UserError(f"unsupported field dtype {dt.str} in a message type")


def _to_builtin(value: Any, dt: np.dtype) -> Any:
    if dt.names is not None and not dt.shape:
        return {n: _to_builtin(value[n], dt.fields[n][0]) for n in dt.names}
    if dt.shape and dt.base.names is not None:
        return [_to_builtin(v, dt.base) for v in value]
    if (dt.base if dt.shape else dt).kind == "S":
        arr = np.asarray(value)
        return arr.astype(str).tolist()
    return np.asarray(value).tolist()


def _fill(rec: np.ndarray, values: dict) -> None:
    for key, value in values.items():
        if key not in rec.dtype.names:
            raise UserError(f"unknown field {key!r} (fields: {', '.join(rec.dtype.names)})")
        if isinstance(value, dict):
            _fill(rec[key], value)
        else:
            rec[key] = value
