"""MCAP encoding of bus records: ROS 2 ``.msg`` schemas + CDR messages, plus Foxglove pose views.

Choice of encoding
------------------
Every bus channel is written with schema encoding ``ros2msg`` and message encoding ``cdr``
(XCDR1, little endian: the 4-byte encapsulation header ``00 01 00 00``, then each primitive
aligned to its own size, at most 8, counted from the end of that header). Foxglove decodes
this natively (its built-in ROS 2 support) with no extension, and, unlike JSON, it carries
float64 bit for bit, NaN and Inf included. Protobuf would do the same but needs a new
dependency and generated descriptors; JSON cannot carry NaN/Inf.

A record type maps to one ``.msg`` definition: nested structs become nested message types
(the header becomes ``inhand_msgs/Header``), an n-d array becomes a fixed-size 1-d array of
its elements in row-major order (the shape is in a comment and in the channel metadata, so
Foxglove's Plot panel addresses any element as ``.forces[7]``), a fixed-width bytes field
(``S32``) becomes a CDR ``string``. The channel metadata also carries the
``MessageType.describe()`` JSON, which rebuilds the exact numpy dtype on reading.

Encoding is a byte gather: the layout (where each record byte goes in the CDR stream) is
computed once per type (and per combination of string lengths), then one numpy fancy-index
copy encodes a record or decodes a whole batch of records of one channel. Values are copied
as bytes, never converted, hence bit-exact.

Foxglove views
--------------
Poses are also written under the well-known Foxglove ROS 2 schemas (field lists as published
in foxglove/schemas, ``schemas/ros2``) so that the 3D panel shows them:

- a type with ``position (3,)`` and ``quaternion (4,)`` (``object_pose``, ``goal``): a
  ``foxglove_msgs/msg/PoseInFrame`` on ``<topic>/pose`` and a
  ``foxglove_msgs/msg/FrameTransform`` ``hand -> <topic>`` on ``<topic>/tf``;
- a type with contact ``point (nc, 3)`` (``tactile``): a ``foxglove_msgs/msg/PosesInFrame``
  of the contact points on ``<topic>/points``.

Quaternions are (x, y, z, w) both on the bus and in these schemas, mapped by field name.
"""

from __future__ import annotations

import json
import re
import struct
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np

from inhand.core.errors import UserError
from inhand.core.messages import MessageType

SCHEMA_ENCODING = "ros2msg"
MESSAGE_ENCODING = "cdr"
ENCAPSULATION = b"\x00\x01\x00\x00"  # CDR_LE, no options
FRAME = "hand"  # docs/conventions.md: the planning world is the hand frame
SEPARATOR = "=" * 80

# channel metadata keys
META_TYPE = "inhand.type"  # MessageType.describe() as JSON
META_VIEW_OF = "inhand.view_of"  # topic a Foxglove view channel was derived from

_PRIMITIVES = {
    ("f", 4): "float32", ("f", 8): "float64",
    ("i", 1): "int8", ("i", 2): "int16", ("i", 4): "int32", ("i", 8): "int64",
    ("u", 1): "uint8", ("u", 2): "uint16", ("u", 4): "uint32", ("u", 8): "uint64",
    ("b", 1): "bool",
}


class CodecError(ValueError):
    """A message's bytes do not match its channel's layout."""


@dataclass(frozen=True)
class _Leaf:
    """One primitive field (or fixed array of primitives) of a record, flattened."""

    offset: int  # byte offset in the record
    size: int  # element size, bytes
    count: int  # number of elements
    string: bool  # an S<n> field: a CDR string per element (size = n)


def _leaves(dt: np.dtype, base_offset: int = 0) -> list[_Leaf]:
    out: list[_Leaf] = []
    for name in dt.names:
        sub, offset = dt.fields[name][:2]
        base = sub.base if sub.shape else sub
        count = int(np.prod(sub.shape)) if sub.shape else 1
        if base.names is not None:
            for i in range(count):
                out += _leaves(base, base_offset + offset + i * base.itemsize)
            continue
        if base.kind == "S":
            out.append(_Leaf(base_offset + offset, base.itemsize, count, True))
        elif (base.kind, base.itemsize) in _PRIMITIVES and base.byteorder != ">":
            out.append(_Leaf(base_offset + offset, base.itemsize, count, False))
        else:
            raise UserError(f"field {name!r} has dtype {base.str}, which has no CDR encoding")
    return out


def _align(pos: int, size: int) -> int:
    return pos + (-pos) % size


@dataclass(frozen=True)
class _Layout:
    """Where the record bytes go in one CDR message (for given string lengths)."""

    size: int  # CDR message bytes, encapsulation header included
    src: np.ndarray  # record byte indices (int64)
    dst: np.ndarray  # CDR byte indices, same length
    template: np.ndarray  # uint8 (size,): header, string length prefixes; zeros elsewhere
    prefix_at: np.ndarray  # int64: CDR byte indices of the string length prefixes


def _make_layout(leaves: Sequence[_Leaf], lengths: Sequence[int]) -> _Layout:
    src: list[np.ndarray] = []
    dst: list[np.ndarray] = []
    prefixes: list[tuple[int, int]] = []
    pos, k = 0, 0  # pos counts from the end of the encapsulation header
    for leaf in leaves:
        if leaf.string:
            for i in range(leaf.count):
                n = lengths[k]
                k += 1
                pos = _align(pos, 4)
                prefixes.append((pos, n + 1))  # CDR string length includes the NUL
                pos += 4
                start = leaf.offset + i * leaf.size
                src.append(np.arange(start, start + n))
                dst.append(np.arange(pos, pos + n))
                pos += n + 1
        else:
            pos = _align(pos, min(leaf.size, 8))
            nbytes = leaf.size * leaf.count
            src.append(np.arange(leaf.offset, leaf.offset + nbytes))
            dst.append(np.arange(pos, pos + nbytes))
            pos += nbytes
    size = 4 + pos
    template = np.zeros(size, np.uint8)
    template[:4] = np.frombuffer(ENCAPSULATION, np.uint8)
    for at, value in prefixes:
        template[4 + at:8 + at] = np.frombuffer(struct.pack("<I", value), np.uint8)
    prefix_at = np.array([4 + at + k for at, _ in prefixes for k in range(4)], np.int64)
    return _Layout(size, np.concatenate(src).astype(np.int64) if src else np.zeros(0, np.int64),
                   4 + np.concatenate(dst).astype(np.int64) if dst else np.zeros(0, np.int64),
                   template, prefix_at)


class CdrCodec:
    """CDR encoder/decoder and ``.msg`` schema for one numpy structured dtype.

    ``schema_name``/``schema_text`` default to ones generated from the dtype; pass them to
    encode a dtype that mirrors a published schema (the Foxglove views).
    """

    def __init__(self, name: str, dtype: np.dtype, schema_name: str | None = None,
                 schema_text: str | None = None) -> None:
        self.dtype = np.dtype(dtype)
        self._leaves = _leaves(self.dtype)
        self._strings = [leaf for leaf in self._leaves if leaf.string]
        self._layouts: dict[tuple[int, ...], _Layout] = {}
        self.schema_name = schema_name or f"inhand_msgs/msg/{_camel(name)}"
        self.schema_text = schema_text or _msg_text(name, self.dtype)

    @property
    def fixed_size(self) -> int | None:
        """CDR bytes of every message if the type has no strings, else None."""
        return None if self._strings else self._layout(()).size

    def _layout(self, lengths: tuple[int, ...]) -> _Layout:
        layout = self._layouts.get(lengths)
        if layout is None:
            if len(self._layouts) > 256:  # many distinct string lengths: bound the cache
                self._layouts.clear()
            layout = self._layouts[lengths] = _make_layout(self._leaves, lengths)
        return layout

    def encode(self, record: np.ndarray) -> bytes:
        """CDR bytes of one record (a 0-d array, or a record scalar, of this dtype)."""
        rec = np.ascontiguousarray(record).reshape(-1)  # (1,): a view of bytes is allowed
        if rec.dtype != self.dtype or rec.size != 1:
            raise CodecError(f"expected one record of {self.dtype}, got {rec.size} of "
                             f"{rec.dtype}")
        raw = rec.view(np.uint8)
        lengths = self._string_lengths(raw)
        layout = self._layout(lengths)
        out = layout.template.copy()
        out[layout.dst] = raw[layout.src]
        return out.tobytes()

    def _string_lengths(self, raw: np.ndarray) -> tuple[int, ...]:
        lengths = []
        for leaf in self._strings:
            for i in range(leaf.count):
                start = leaf.offset + i * leaf.size
                chunk = raw[start:start + leaf.size]
                nz = np.flatnonzero(chunk)
                lengths.append(int(nz[-1]) + 1 if nz.size else 0)  # numpy drops trailing NULs
        return tuple(lengths)

    def _lengths_in(self, data: bytes) -> tuple[tuple[int, ...], int]:
        """String lengths of a CDR message of this type, and its expected size."""
        if not self._strings:
            return (), self._layout(()).size
        lengths: list[int] = []
        pos = 0
        for leaf in self._leaves:
            if not leaf.string:
                pos = _align(pos, min(leaf.size, 8)) + leaf.size * leaf.count
                continue
            for _ in range(leaf.count):
                pos = _align(pos, 4)
                if 4 + pos + 4 > len(data):
                    raise CodecError("message ends inside a string length")
                (n,) = struct.unpack_from("<I", data, 4 + pos)
                if n == 0 or n - 1 > leaf.size:
                    raise CodecError(f"string of {n} bytes in a field of {leaf.size}")
                lengths.append(n - 1)
                pos += 4 + n
        return tuple(lengths), 4 + pos

    def _check(self, data: bytes) -> _Layout:
        if len(data) < 4 or data[:2] != ENCAPSULATION[:2]:
            raise CodecError("not little-endian CDR (bad encapsulation header)")
        lengths, size = self._lengths_in(data)
        if len(data) < size:
            raise CodecError(f"message of {len(data)} bytes, its layout needs {size}")
        return self._layout(lengths)

    def decode(self, data: bytes) -> np.ndarray:
        """One record (0-d array of this dtype) from CDR bytes."""
        return self.decode_many([data])[0].reshape(())

    def decode_many(self, datas: Sequence[bytes]) -> np.ndarray:
        """Records (n,) of this dtype from n CDR messages; raises CodecError on a bad one."""
        if datas and len({len(d) for d in datas}) == 1:
            buf = np.frombuffer(b"".join(datas), np.uint8).reshape(len(datas), -1)
            return self.decode_array(buf)
        out = np.zeros(len(datas), self.dtype)
        for i, data in enumerate(datas):
            out[i] = self.decode_array(np.frombuffer(data, np.uint8)[None, :])[0]
        return out

    def decode_array(self, buf: np.ndarray) -> np.ndarray:
        """Records (n,) from n CDR messages of one size, the rows of ``buf`` (n, size) uint8."""
        n = len(buf)
        out = np.zeros((n, self.dtype.itemsize), np.uint8)
        if n == 0:
            return out.view(self.dtype).reshape(0)
        if np.any(buf[:, :2] != np.frombuffer(ENCAPSULATION[:2], np.uint8)):
            raise CodecError("not little-endian CDR (bad encapsulation header)")
        first = self._check(buf[0].tobytes())
        # one layout for all rows when their string length prefixes equal the first row's
        same = np.all(buf[:, first.prefix_at] == buf[0, first.prefix_at], axis=1) \
            if len(first.prefix_at) else np.ones(n, bool)
        groups: dict[int, tuple[_Layout, list[int]]] = {id(first): (first, [])}
        for i in range(n):
            layout = first if same[i] else self._check(buf[i].tobytes())
            groups.setdefault(id(layout), (layout, []))[1].append(i)
        for layout, rows in groups.values():
            if rows:
                sel = np.asarray(rows)
                out[sel[:, None], layout.src] = buf[sel[:, None], layout.dst]
        return out.view(self.dtype).reshape(n)


# --- .msg text generation ---------------------------------------------------------------------

def _camel(name: str) -> str:
    parts = [p for p in re.split(r"[^A-Za-z0-9]+", name) if p]
    text = "".join(p[:1].upper() + p[1:] for p in parts) or "Record"
    return text if text[0].isalpha() else "T" + text


def _field_name(name: str) -> str:
    """A valid ROS 2 field name (lower snake case, no double or trailing underscore)."""
    text = re.sub(r"[^a-z0-9]+", "_", name.lower())
    text = re.sub(r"_+", "_", text).strip("_")
    return text if text[:1].isalpha() else "f_" + (text or "field")


def _msg_text(name: str, dt: np.dtype) -> str:
    """The ``.msg`` definition of a record type, dependencies appended after separators."""
    definitions: dict[str, str] = {}
    top = _definition(_camel(name), dt, definitions, f"inhand record type {name!r}")
    parts = [top]
    for full, text in definitions.items():
        parts.append(f"{SEPARATOR}\nMSG: {full}\n{text}")
    return "\n".join(parts)


def _definition(type_name: str, dt: np.dtype, definitions: dict[str, str], title: str) -> str:
    lines = [f"# {title}: numpy dtype {dt.itemsize} bytes; n-d arrays flattened row-major"]
    used: set[str] = set()
    for name in dt.names:
        sub = dt.fields[name][0]
        base = sub.base if sub.shape else sub
        count = int(np.prod(sub.shape)) if sub.shape else 1
        fname = _field_name(name)
        while fname in used:
            fname += "_x"
        used.add(fname)
        if base.names is not None:
            nested = "Header" if name == "header" else type_name + _camel(name)
            text = _definition(nested, base, definitions, f"{name} of {type_name}")
            full = f"inhand_msgs/{nested}"
            while full in definitions and definitions[full] != text:
                full += "X"
            definitions[full] = text
            ftype = full
        elif base.kind == "S":
            ftype = "string"
        else:
            ftype = _PRIMITIVES[(base.kind, base.itemsize)]
        suffix = f"[{count}]" if sub.shape else ""
        notes = []
        if len(sub.shape) > 1:
            notes.append(f"shape {tuple(sub.shape)}")
        if base.kind == "S":
            notes.append(f"at most {base.itemsize} bytes")
        if fname != name:
            notes.append(f"field {name!r}")
        comment = f"  # {', '.join(notes)}" if notes else ""
        lines.append(f"{ftype}{suffix} {fname}{comment}")
    return "\n".join(lines)


# --- channels ---------------------------------------------------------------------------------

@dataclass(frozen=True)
class ChannelSpec:
    """What a writer registers for one topic: schema, encoding, metadata, and an encoder
    (default: a ``ros2msg`` schema and ``cdr`` messages; the scene views are ``jsonschema`` and
    ``json``)."""

    topic: str
    schema_name: str
    schema_text: str
    metadata: dict
    encode: Callable[[np.ndarray], bytes]
    schema_encoding: str = SCHEMA_ENCODING
    message_encoding: str = MESSAGE_ENCODING


def record_channel(topic: str, mtype: MessageType) -> ChannelSpec:
    """The lossless channel of a bus topic."""
    codec = codec_for(mtype)
    meta = {META_TYPE: json.dumps(mtype.describe(), separators=(",", ":"))}
    return ChannelSpec(topic, codec.schema_name, codec.schema_text, meta, codec.encode)


_CODECS: dict[MessageType, CdrCodec] = {}


def codec_for(mtype: MessageType) -> CdrCodec:
    """The (cached) codec of a message type."""
    codec = _CODECS.get(mtype)
    if codec is None:
        codec = _CODECS[mtype] = CdrCodec(mtype.name, mtype.dtype)
    return codec


def type_from_metadata(metadata: dict) -> MessageType | None:
    """The MessageType recorded in a channel's metadata, or None if absent/invalid."""
    text = metadata.get(META_TYPE)
    if not text:
        return None
    try:
        return MessageType.from_description(json.loads(text))
    except (UserError, ValueError, TypeError):
        return None


# Foxglove well-known schemas (ROS 2 flavour), dependencies appended as in rosbag2.
_TIME = "int32 sec\nuint32 nanosec"
_VECTOR3 = "float64 x\nfloat64 y\nfloat64 z"
_QUATERNION = "float64 x 0\nfloat64 y 0\nfloat64 z 0\nfloat64 w 1"
_POSE = "geometry_msgs/Point position\ngeometry_msgs/Quaternion orientation"


def _with_deps(text: str, deps: Sequence[tuple[str, str]]) -> str:
    return "\n".join([text, *(f"{SEPARATOR}\nMSG: {n}\n{t}" for n, t in deps)])


_POSE_DEPS = [("builtin_interfaces/Time", _TIME), ("geometry_msgs/Pose", _POSE),
              ("geometry_msgs/Point", _VECTOR3), ("geometry_msgs/Quaternion", _QUATERNION)]
POSE_IN_FRAME = _with_deps(
    "builtin_interfaces/Time timestamp\nstring frame_id\ngeometry_msgs/Pose pose", _POSE_DEPS)
POSES_IN_FRAME = _with_deps(
    "builtin_interfaces/Time timestamp\nstring frame_id\ngeometry_msgs/Pose[] poses", _POSE_DEPS)
FRAME_TRANSFORM = _with_deps(
    "builtin_interfaces/Time timestamp\nstring parent_frame_id\nstring child_frame_id\n"
    "geometry_msgs/Vector3 translation\ngeometry_msgs/Quaternion rotation",
    [("builtin_interfaces/Time", _TIME), ("geometry_msgs/Vector3", _VECTOR3),
     ("geometry_msgs/Quaternion", _QUATERNION)])

_TIME_DT = [("sec", "<i4"), ("nanosec", "<u4")]
_XYZ_DT = [("x", "<f8"), ("y", "<f8"), ("z", "<f8")]
_XYZW_DT = [*_XYZ_DT, ("w", "<f8")]
_POSE_DT = [("position", _XYZ_DT), ("orientation", _XYZW_DT)]
_POSE_IN_FRAME = CdrCodec("pose_in_frame", np.dtype(
    [("timestamp", _TIME_DT), ("frame_id", "S64"), ("pose", _POSE_DT)]),
    "foxglove_msgs/msg/PoseInFrame", POSE_IN_FRAME)
_FRAME_TRANSFORM = CdrCodec("frame_transform", np.dtype(
    [("timestamp", _TIME_DT), ("parent_frame_id", "S64"), ("child_frame_id", "S128"),
     ("translation", _XYZ_DT), ("rotation", _XYZW_DT)]),
    "foxglove_msgs/msg/FrameTransform", FRAME_TRANSFORM)


def _poses_codec(n: int) -> CdrCodec:
    # a CDR sequence is a uint32 count followed by its elements
    return CdrCodec("poses_in_frame", np.dtype(
        [("timestamp", _TIME_DT), ("frame_id", "S64"), ("count", "<u4"),
         ("poses", _POSE_DT, (n,))]),
        "foxglove_msgs/msg/PosesInFrame", POSES_IN_FRAME)


def _stamp(rec: np.ndarray, out: np.ndarray) -> None:
    stamp = int(rec["header"]["stamp"])
    out["timestamp"]["sec"], out["timestamp"]["nanosec"] = divmod(max(stamp, 0), 1_000_000_000)


def _set_pose(dst: np.ndarray, position: np.ndarray, quaternion: np.ndarray) -> None:
    for i, axis in enumerate("xyz"):
        dst["position"][axis] = position[i]
    for i, axis in enumerate("xyzw"):
        dst["orientation"][axis] = quaternion[i]


def _is_pose(dt: np.dtype) -> bool:
    names = dt.names or ()
    return ("position" in names and "quaternion" in names
            and dt["position"].shape == (3,) and dt["quaternion"].shape == (4,))


def view_channels(topic: str, mtype: MessageType) -> list[ChannelSpec]:
    """The Foxglove view channels derived from a bus topic (empty if it holds no pose)."""
    meta = {META_VIEW_OF: topic}
    dt = mtype.dtype
    views: list[ChannelSpec] = []
    if _is_pose(dt):
        def pose(rec: np.ndarray) -> bytes:
            out = np.zeros((), _POSE_IN_FRAME.dtype)
            _stamp(rec, out)
            out["frame_id"] = FRAME.encode()
            _set_pose(out["pose"], rec["position"], rec["quaternion"])
            return _POSE_IN_FRAME.encode(out)

        def transform(rec: np.ndarray) -> bytes:
            out = np.zeros((), _FRAME_TRANSFORM.dtype)
            _stamp(rec, out)
            out["parent_frame_id"] = FRAME.encode()
            out["child_frame_id"] = topic.encode()[:128]
            for i, axis in enumerate("xyz"):
                out["translation"][axis] = rec["position"][i]
            for i, axis in enumerate("xyzw"):
                out["rotation"][axis] = rec["quaternion"][i]
            return _FRAME_TRANSFORM.encode(out)

        views.append(ChannelSpec(f"{topic}/pose", _POSE_IN_FRAME.schema_name,
                                 _POSE_IN_FRAME.schema_text, meta, pose))
        views.append(ChannelSpec(f"{topic}/tf", _FRAME_TRANSFORM.schema_name,
                                 _FRAME_TRANSFORM.schema_text, meta, transform))
    names = dt.names or ()
    if "point" in names and len(dt["point"].shape) == 2 and dt["point"].shape[1] == 3:
        n = dt["point"].shape[0]
        codec = _poses_codec(n)
        identity = np.array([0.0, 0.0, 0.0, 1.0])

        def points(rec: np.ndarray) -> bytes:
            out = np.zeros((), codec.dtype)
            _stamp(rec, out)
            out["frame_id"] = FRAME.encode()
            out["count"] = n
            for i in range(n):
                _set_pose(out["poses"][i], rec["point"][i], identity)
            return codec.encode(out)

        views.append(ChannelSpec(f"{topic}/points", codec.schema_name, codec.schema_text,
                                 meta, points))
    return views
