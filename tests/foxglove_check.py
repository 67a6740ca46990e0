"""Checking Foxglove messages independently of the code that wrote them.

Importable from every test module: pytest puts this folder on ``sys.path`` (rootdir conftest).
JSON messages validate with ``jsonschema`` against the schema their channel carries and are
rebuilt as foxglove-sdk's own message classes (whose constructors refuse unknown fields and
wrong types); CDR messages decode with mcap-ros2-support's decoder.
"""

from __future__ import annotations

import functools
import json
from collections import defaultdict
from pathlib import Path

import pytest

# field name -> the foxglove-sdk class of its value when that is an object (a list: of its
# items); JointState's ``position`` is a number
_FIELD_CLASS = {
    "timestamp": "Timestamp", "lifetime": "Duration", "translation": "Vector3",
    "rotation": "Quaternion", "pose": "Pose", "position": "Vector3", "orientation": "Quaternion",
    "color": "Color", "colors": "Color", "size": "Vector3", "points": "Point3",
    "transforms": "FrameTransform", "joints": "JointState", "entities": "SceneEntity",
    "deletions": "SceneEntityDeletion", "metadata": "KeyValuePair", "arrows": "ArrowPrimitive",
    "cubes": "CubePrimitive", "spheres": "SpherePrimitive", "cylinders": "CylinderPrimitive",
    "lines": "LinePrimitive", "triangles": "TriangleListPrimitive", "texts": "TextPrimitive",
    "models": "ModelPrimitive",
}
_ENUMS = {("LinePrimitive", "type"): "LinePrimitiveLineType",
          ("SceneEntityDeletion", "type"): "SceneEntityDeletionType"}


def sdk_message(schema_name: str, value: dict):
    """``value`` (a decoded JSON message) rebuilt as foxglove-sdk's class of ``schema_name``
    (``foxglove.SceneUpdate``); TypeError on a field or type the class does not have."""
    from foxglove import messages

    def build(cls_name: str, v):
        if cls_name in ("Timestamp", "Duration"):
            return getattr(messages, cls_name)(sec=v["sec"], nsec=v["nsec"])
        cls = getattr(messages, cls_name)
        kwargs = {}
        for key, item in v.items():
            enum = _ENUMS.get((cls_name, key))
            if enum is not None:
                members = [getattr(getattr(messages, enum), n) for n in dir(getattr(messages, enum))
                           if n[:1].isupper()]
                (kwargs[key],) = [m for m in members if int(m) == item]
            elif key in _FIELD_CLASS and isinstance(item, list):
                kwargs[key] = [build(_FIELD_CLASS[key], x) for x in item]
            elif key in _FIELD_CLASS and isinstance(item, dict):
                kwargs[key] = build(_FIELD_CLASS[key], item)
            else:
                kwargs[key] = item
        return cls(**kwargs)

    return build(schema_name.removeprefix("foxglove."), value)


@functools.lru_cache(maxsize=64)
def _validator(schema_text: str | bytes):
    """A jsonschema validator of a schema (the schema itself checked first), built once."""
    jsonschema = pytest.importorskip("jsonschema", reason="jsonschema (test extra) is missing")
    schema = json.loads(schema_text)
    cls = jsonschema.validators.validator_for(schema)
    cls.check_schema(schema)
    return cls(schema)


def check_json(schema_name: str, schema_text: str | bytes, data: bytes) -> dict:
    """One JSON message validated (jsonschema against its channel's schema, then, under a
    Foxglove schema, foxglove-sdk's class); the decoded message."""
    pytest.importorskip("foxglove", reason="foxglove-sdk (test extra) is not installed")
    value = json.loads(data)
    _validator(schema_text).validate(value)
    if schema_name.startswith("foxglove."):    # a Foxglove schema (not one of inhand's own)
        sdk_message(schema_name, value)
    return value


def check_log(path: str | Path) -> dict[str, list]:
    """Every message of an MCAP log checked: JSON ones by :func:`check_json`, CDR ones decoded
    by mcap-ros2-support. {topic: [decoded message, ...]} in log order."""
    mcap_ros2 = pytest.importorskip("mcap_ros2.decoder",
                                    reason="mcap-ros2-support (test extra) is not installed")
    from mcap.reader import make_reader

    factory = mcap_ros2.DecoderFactory()
    out: dict[str, list] = defaultdict(list)
    with open(path, "rb") as f:
        for schema, channel, message in make_reader(f).iter_messages(log_time_order=True):
            if channel.message_encoding == "json":
                assert schema.encoding == "jsonschema", channel.topic
                out[channel.topic].append(check_json(schema.name, schema.data, message.data))
            else:
                assert (schema.encoding, channel.message_encoding) == ("ros2msg", "cdr")
                out[channel.topic].append(factory.decoder_for("cdr", schema)(message.data))
    return out
