"""CDR codec and schemas: bit-exact round trips, and every recorded message checked against its
channel's schema by an independent decoder (mcap-ros2-support, built from the .msg text)."""

from __future__ import annotations

import math
import re
import struct
from types import SimpleNamespace

import numpy as np
import pytest

from inhand.bench.recorder import default_topics, synthetic_run
from inhand.core import messages
from inhand.core.errors import UserError
from inhand.runtime.logread import LogReader
from inhand.runtime.mcap_codec import CdrCodec, CodecError, codec_for, view_channels
from inhand.runtime.recorder import McapRecorder

ALL_TYPES = [messages.joint_state(16), messages.joint_command(7), messages.tactile(4),
             messages.object_pose(), messages.goal(), messages.plan(20, 16, 4, 10),
             messages.status(), messages.event(), messages.tracker_reference(4)]

SPECIAL = np.array([np.nan, -np.nan, np.inf, -np.inf, -0.0, 5e-324, np.finfo(float).max,
                    np.finfo(float).tiny])
# a NaN with a payload: copying as float would keep it too, but arithmetic would not
PAYLOAD_NAN = np.frombuffer(bytes.fromhex("0100000000f8ff7f"), "<f8")[0]


def _random_record(mtype: messages.MessageType, rng: np.random.Generator) -> np.ndarray:
    """Random bytes everywhere (every bit pattern), specials in float fields, text in strings."""
    rec = np.frombuffer(rng.bytes(mtype.itemsize), np.uint8).copy().view(mtype.dtype).reshape(())
    for name in mtype.dtype.names[1:]:
        sub = mtype.dtype[name]
        base = sub.base if sub.shape else sub
        if base.kind == "S":
            rec[name] = b"planner \xce\xba"[: base.itemsize]
        elif base.kind == "f":
            flat = rec[name].reshape(-1)
            k = min(flat.size, SPECIAL.size)
            flat[:k] = SPECIAL[:k]
            flat[-1] = PAYLOAD_NAN
            rec[name] = flat.reshape(rec[name].shape)
        elif base.kind == "b":
            rec[name] = True
    return rec


@pytest.mark.parametrize("mtype", ALL_TYPES, ids=lambda m: m.name)
def test_round_trip_is_bit_exact(mtype: messages.MessageType) -> None:
    codec = codec_for(mtype)
    rng = np.random.default_rng(1)
    records = [_random_record(mtype, rng) for _ in range(5)]
    for rec in records:
        data = codec.encode(rec)
        assert data[:4] == b"\x00\x01\x00\x00"
        assert codec.decode(data).tobytes() == rec.tobytes()
    batch = codec.decode_many([codec.encode(r) for r in records])
    assert batch.tobytes() == b"".join(r.tobytes() for r in records)


def test_cdr_layout_aligns_each_primitive_to_its_size() -> None:
    # header (16 B), then uint8 at 16, pad to 24 for float64, then 3 float64
    mtype = messages.define("probe", [("flag", "u1"), ("v", "<f8", (3,))])
    codec = codec_for(mtype)
    rec = mtype.zeros()
    rec["header"]["seq"] = 7
    rec["flag"] = 1
    rec["v"] = [1.0, np.nan, -np.inf]
    data = codec.encode(rec)
    assert codec.fixed_size == len(data) == 4 + 24 + 24
    assert data[4 + 8:4 + 16] == (7).to_bytes(8, "little")
    assert data[4 + 16] == 1 and data[4 + 17:4 + 24] == bytes(7)
    assert np.frombuffer(data[4 + 24:], "<f8").tobytes() == rec["v"].tobytes()


def test_strings_are_cdr_strings() -> None:
    codec = codec_for(messages.event())
    rec = messages.event().zeros()
    rec["kind"], rec["node"], rec["text"] = b"restart", b"planner", b"exit code 1"
    data = codec.encode(rec)
    # after the 16-byte header: uint32 length incl. NUL, the bytes, the NUL
    assert data[4 + 16:4 + 20] == (8).to_bytes(4, "little") and data[4 + 20:4 + 28] == b"restart\0"
    assert codec.decode(data).tobytes() == rec.tobytes()


def test_bad_bytes_raise_codec_error() -> None:
    codec = codec_for(messages.object_pose())
    data = codec.encode(messages.object_pose().zeros())
    with pytest.raises(CodecError):
        codec.decode(data[:-1])
    with pytest.raises(CodecError):
        codec.decode(b"\x00\x00" + data[2:])  # big-endian encapsulation: not ours
    status = codec_for(messages.status())
    good = status.encode(messages.status().zeros())
    bad = good[:20] + (1000).to_bytes(4, "little") + good[24:]  # string longer than its field
    with pytest.raises(CodecError):
        status.decode(bad)


def test_unsupported_dtype_is_a_user_error() -> None:
    with pytest.raises(UserError, match="no CDR encoding"):
        CdrCodec("c", np.dtype([("header", [("stamp", "<i8"), ("seq", "<u8")]), ("z", "<c16")]))


def test_schema_text_names_shapes() -> None:
    text = codec_for(messages.plan(20, 16, 4, 10)).schema_text
    assert "float64[120] forces  # shape (10, 4, 3)" in text
    assert "MSG: inhand_msgs/Header" in text and "int64 stamp" in text


@pytest.fixture(scope="module")
def recorded(tmp_path_factory: pytest.TempPathFactory):
    """A real MCAP of a synthetic default run with every message type (plus an event and a
    tracker reference)."""
    path = tmp_path_factory.mktemp("codec") / "run.mcap"
    rec = McapRecorder(path)
    fed: dict[str, list[np.ndarray]] = {}
    for topic, mtype, record in synthetic_run(2.0):
        rec.feed(topic, mtype, record)
        fed.setdefault(topic, []).append(np.array(record, copy=True))
    ev = messages.event().zeros()
    ev["header"]["stamp"], ev["header"]["seq"] = 1_700_000_001_000_000_000, 1
    ev["kind"], ev["node"], ev["text"] = b"restart", b"planner", b"crashed, restarting"
    rec.feed("events", messages.event(), ev)
    fed["events"] = [ev.copy()]
    ref = messages.tracker_reference(4).zeros()
    ref["header"]["stamp"], ref["header"]["seq"] = 1_700_000_001_000_000_000, 1
    ref["force_ref"], ref["normal"] = [1.5, 0.0, 2.0, 0.2], np.eye(4, 3)
    ref["active"] = [1, 0, 1, 0]
    ref["force_measured"], ref["iterations"], ref["status"] = [1.4, 0.0, 2.2, 0.1], 23, 1
    rec.feed("tracker/reference", messages.tracker_reference(4), ref)
    fed["tracker/reference"] = [ref.copy()]
    rec.close()
    return path, fed


def _as_value(x: object) -> object:
    """mcap_ros2 values -> comparable Python values."""
    if isinstance(x, bytes):  # uint8[] arrays
        return list(x)
    if isinstance(x, list | tuple):
        return [_as_value(v) for v in x]
    return x


def _same(a: object, b: object) -> bool:
    if isinstance(a, float) and isinstance(b, float):
        return (math.isnan(a) and math.isnan(b)) or a == b
    if isinstance(a, list):
        return isinstance(b, list) and len(a) == len(b) and all(map(_same, a, b))
    return a == b


# --- an independent decoder driven only by the .msg text (no dtype, no inhand code) ---------

_PRIM = {"bool": "?", "byte": "B", "char": "b", "int8": "b", "uint8": "B", "int16": "h",
         "uint16": "H", "int32": "i", "uint32": "I", "int64": "q", "uint64": "Q",
         "float32": "f", "float64": "d"}


def _short(name: str) -> str:
    parts = name.split("/")
    return f"{parts[0]}/{parts[-1]}"


def _parse_msgdefs(schema_name: str, text: str) -> tuple[str, dict[str, list]]:
    """{pkg/Type: [(type, array_len (None scalar, -1 unbounded), field)]} of a ros2msg text."""
    defs: dict[str, list] = {}
    current = _short(schema_name)
    for section in re.split(r"^=+\s*$", text, flags=re.MULTILINE):
        fields = []
        for raw in section.splitlines():
            line = raw.split("#", 1)[0].strip()
            if line.startswith("MSG:"):
                current = _short(line.split()[1])
            elif line and "=" not in line:  # constants are not serialized
                ftype, fname = line.split()[:2]
                m = re.fullmatch(r"([\w/]+)(?:\[(\d*)\])?", ftype)
                assert m, line
                size = None if m.group(2) is None else int(m.group(2) or -1)
                base = m.group(1)
                if base not in _PRIM and base != "string" and "/" not in base:
                    base = f"{current.split('/')[0]}/{base}"
                fields.append((base, size, fname))
        if fields:
            defs[current] = fields
    return _short(schema_name), defs


class _Cdr:
    def __init__(self, data: bytes, defs: dict[str, list]) -> None:
        assert data[:4] == b"\x00\x01\x00\x00", "CDR little endian, no options"
        self.data, self.pos, self.defs = data, 4, defs

    def _prim(self, code: str):
        size = struct.calcsize(code)
        self.pos += (-(self.pos - 4)) % size
        (value,) = struct.unpack_from("<" + code, self.data, self.pos)
        self.pos += size
        return value

    def _one(self, ftype: str):
        if ftype in _PRIM:
            return self._prim(_PRIM[ftype])
        if ftype == "string":
            n = self._prim("I")
            raw = self.data[self.pos:self.pos + n]
            assert n >= 1 and raw[-1:] == b"\0", "CDR strings end with a NUL"
            self.pos += n
            return raw[:-1].decode("utf-8")
        return self.struct(ftype)

    def struct(self, name: str) -> SimpleNamespace:
        out = SimpleNamespace()
        for ftype, size, fname in self.defs[name]:
            if size is None:
                setattr(out, fname, self._one(ftype))
            else:
                n = self._prim("I") if size < 0 else size
                setattr(out, fname, [self._one(ftype) for _ in range(n)])
        return out


def _text_decoded(path):
    """(schema, channel, decoded) of every message, decoded from the schema text alone."""
    from mcap.reader import make_reader

    cache: dict[int, tuple[str, dict]] = {}
    with open(path, "rb") as f:
        for schema, channel, message in make_reader(f).iter_messages():
            if schema.id not in cache:
                cache[schema.id] = _parse_msgdefs(schema.name, schema.data.decode())
            top, defs = cache[schema.id]
            cdr = _Cdr(message.data, defs)
            decoded = cdr.struct(top)
            assert cdr.pos == len(message.data), f"{channel.topic}: bytes left after the schema"
            yield schema, channel, decoded


def _ros2_decoded(path):
    mcap_ros2 = pytest.importorskip("mcap_ros2.decoder",
                                    reason="mcap-ros2-support (test extra) is not installed")
    from mcap.reader import make_reader

    with open(path, "rb") as f:
        reader = make_reader(f, decoder_factories=[mcap_ros2.DecoderFactory()])
        for schema, channel, _message, decoded in reader.iter_decoded_messages():
            yield schema, channel, decoded


@pytest.mark.parametrize("decoder", [_text_decoded, _ros2_decoded],
                         ids=["msg-text-decoder", "mcap-ros2-support"])
def test_every_recorded_message_validates_against_its_schema(recorded, decoder) -> None:
    path, fed = recorded
    counts: dict[str, int] = {}
    for schema, channel, decoded in decoder(path):
        assert schema.encoding == "ros2msg" and channel.message_encoding == "cdr"
        i = counts.get(channel.topic, 0)
        counts[channel.topic] = i + 1
        source_topic = channel.metadata.get("inhand.view_of", channel.topic)
        src = fed[source_topic][i]
        if channel.topic == source_topic:  # a bus record: every field as published
            for name in src.dtype.names[1:]:
                want = src[name]
                got = getattr(decoded, name)
                if want.dtype.kind == "S":
                    assert got == want.item().decode()
                else:
                    assert _same(_as_value(got), want.reshape(-1).tolist()
                                 if want.shape else want.item()), (channel.topic, name)
            assert decoded.header.stamp == int(src["header"]["stamp"])
        elif schema.name.endswith("PoseInFrame"):
            p, q = decoded.pose.position, decoded.pose.orientation
            assert [p.x, p.y, p.z] == src["position"].tolist()
            assert [q.x, q.y, q.z, q.w] == src["quaternion"].tolist()
            assert decoded.frame_id == "hand"
            sec, ns = divmod(int(src["header"]["stamp"]), 10**9)
            assert (decoded.timestamp.sec, decoded.timestamp.nanosec) == (sec, ns)
        elif schema.name.endswith("FrameTransform"):
            t, q = decoded.translation, decoded.rotation
            assert [t.x, t.y, t.z] == src["position"].tolist()
            assert [q.x, q.y, q.z, q.w] == src["quaternion"].tolist()
            assert (decoded.parent_frame_id, decoded.child_frame_id) == ("hand", source_topic)
        elif schema.name.endswith("PosesInFrame"):
            points = [[p.position.x, p.position.y, p.position.z] for p in decoded.poses]
            assert points == src["point"].tolist()
        else:
            pytest.fail(f"unexpected schema {schema.name}")
    expected = {t: len(v) for t, v in fed.items()}
    for t in ("object_pose", "object_pose_true", "goal"):
        expected[f"{t}/pose"] = expected[f"{t}/tf"] = expected[t]
    expected["tactile/points"] = expected["tactile"]
    assert counts == expected


def test_log_reads_back_bit_identical(recorded) -> None:
    path, fed = recorded
    reader = LogReader(path)
    assert reader.recovery.complete and not reader.recovery.bad_chunks
    for topic, records in fed.items():
        _, got, bad = reader.decode(topic)
        assert bad == 0
        assert got.tobytes() == b"".join(r.tobytes() for r in records), topic


def test_views_only_for_poses_and_points() -> None:
    topics = {t: m for t, (m, _) in default_topics().items()}
    assert [v.topic for v in view_channels("object_pose", topics["object_pose"])] == \
        ["object_pose/pose", "object_pose/tf"]
    assert [v.topic for v in view_channels("tactile", topics["tactile"])] == ["tactile/points"]
    assert view_channels("joint_state", topics["joint_state"]) == []
    assert view_channels("plan", topics["plan"]) == []


def test_text_decoder_catches_a_schema_that_does_not_match() -> None:
    """The validation can fail: a schema one element short leaves bytes over."""
    mtype = messages.joint_state(16)
    codec = codec_for(mtype)
    data = codec.encode(_random_record(mtype, np.random.default_rng(2)))
    top, defs = _parse_msgdefs(codec.schema_name, codec.schema_text.replace(
        "float64[16] effort", "float64[15] effort"))
    cdr = _Cdr(data, defs)
    cdr.struct(top)
    assert cdr.pos == len(data) - 8
    top, defs = _parse_msgdefs(codec.schema_name, codec.schema_text)
    cdr = _Cdr(data, defs)
    cdr.struct(top)
    assert cdr.pos == len(data)
