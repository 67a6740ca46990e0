"""Message types: layouts from parameters, schema, fingerprint, description round trip."""

import json

import numpy as np
import pytest

from inhand.core import messages as m
from inhand.core.errors import UserError

ALL = [m.joint_state(16), m.joint_command(16), m.tactile(4), m.object_pose(), m.goal(),
       m.plan(19, 16, 4, 10), m.tracker_reference(4), m.status(), m.event()]


@pytest.mark.parametrize("mtype", ALL, ids=lambda t: t.name)
def test_header_first_and_zero_record(mtype: m.MessageType) -> None:
    assert mtype.dtype.names[0] == "header"
    assert mtype.dtype["header"].names == ("stamp", "seq")
    assert mtype.dtype["header"]["stamp"] == np.dtype("<i8")
    assert mtype.dtype["header"]["seq"] == np.dtype("<u8")
    rec = mtype.zeros()
    assert rec.shape == () and rec.dtype == mtype.dtype and rec["header"]["seq"] == 0


@pytest.mark.parametrize("mtype", ALL, ids=lambda t: t.name)
def test_description_round_trip_through_json(mtype: m.MessageType) -> None:
    again = m.MessageType.from_description(json.loads(json.dumps(mtype.describe())))
    assert again == mtype
    assert again.fingerprint() == mtype.fingerprint()
    assert hash(again) == hash(mtype)


def test_sizes_are_parameters_and_change_the_fingerprint() -> None:
    js = m.joint_state(7)
    assert js.dtype["q"].shape == (7,) and js.dtype["effort"].base == np.dtype("<f8")
    assert m.joint_state(7) == js
    assert m.joint_state(8) != js
    assert m.joint_state(8).fingerprint() != js.fingerprint()
    p = m.plan(nx=5, nu=3, nc=2, horizon=4)
    assert p.dtype["x"].shape == (5, 5) and p.dtype["u"].shape == (4, 3)
    assert p.dtype["forces"].shape == (4, 2, 3) and p.dtype["phi"].shape == (4, 2)
    assert p.dtype["normals"].shape == (2, 3) and p.dtype["iterations"] == np.dtype("<i4")
    tac = m.tactile(3)
    assert tac.dtype["in_contact"].base == np.dtype("u1") and tac.dtype["point"].shape == (3, 3)


def test_schema_describes_arrays_with_shapes() -> None:
    schema = m.tactile(2).schema()
    assert schema["title"] == "tactile" and schema["type"] == "object"
    force = schema["properties"]["force"]
    assert force["minItems"] == force["maxItems"] == 2
    assert force["items"]["minItems"] == 3 and force["items"]["items"] == {"type": "number"}
    assert schema["properties"]["in_contact"]["items"] == {"type": "integer"}
    assert schema["properties"]["header"]["required"] == ["stamp", "seq"]
    ev = m.event().schema()["properties"]["text"]
    assert ev == {"type": "string", "maxLength": 256}


def test_to_dict_from_dict_round_trip() -> None:
    g = m.goal()
    rec = g.zeros()
    rec["position"] = [0.1, 0.2, 0.3]
    rec["quaternion"] = [0, 0, 0, 1]
    rec["mode"] = 1
    rec["header"]["seq"] = 9
    d = g.to_dict(rec)
    assert d["quaternion"] == [0.0, 0.0, 0.0, 1.0] and d["header"]["seq"] == 9
    back = g.from_dict(json.loads(json.dumps(d)))
    assert back.tobytes() == rec.tobytes()
    ev = m.event().from_dict({"kind": "crash", "text": "planner died"})
    assert m.event().to_dict(ev)["text"] == "planner died"
    with pytest.raises(UserError, match="unknown field 'nope'"):
        g.from_dict({"nope": 1})


def test_define_custom_type() -> None:
    w = m.define("wrench", [("force", "<f8", (3,)), ("torque", "<f8", 3), ("valid", "u1")])
    assert w.dtype.names == ("header", "force", "torque", "valid")
    assert w.dtype["torque"].shape == (3,)


@pytest.mark.parametrize("bad", [0, -1, 2.5, "4", True])
def test_bad_sizes_are_user_errors(bad: object) -> None:
    with pytest.raises(UserError, match="n_joints"):
        m.joint_state(bad)


def test_bad_description_and_missing_header_are_user_errors() -> None:
    with pytest.raises(UserError):
        m.MessageType.from_description({"name": "x"})
    with pytest.raises(UserError, match="first field"):
        m.MessageType("x", np.dtype([("a", "<f8")]))
