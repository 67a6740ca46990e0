"""Find node classes: by ``module:Class`` path or by driver name (entry points ``inhand.drivers``).

A third party adds a driver by installing a package that declares, in its own pyproject.toml::

    [project.entry-points."inhand.drivers"]
    mydriver = "mypackage.module:MyDriverNode"
"""

from __future__ import annotations

import importlib
from importlib.metadata import entry_points
from typing import Any

from inhand.core.errors import UserError

DRIVER_GROUP = "inhand.drivers"


def driver_names() -> list[str]:
    """The names of the installed drivers, sorted."""
    return sorted({ep.name for ep in entry_points(group=DRIVER_GROUP)})


def load_class(path: str) -> type:
    """Import ``"package.module:Class"`` and return the class (any error becomes a UserError)."""
    module_name, sep, attr = path.partition(":")
    if not sep or not module_name or not attr:
        raise UserError(f"expected 'module:Class', got {path!r}")
    try:
        module = importlib.import_module(module_name)
    except ImportError as exc:
        raise UserError(f"cannot import module {module_name!r}: {exc}") from None
    obj = module
    for part in attr.split("."):
        try:
            obj = getattr(obj, part)
        except AttributeError:
            raise UserError(f"module {module_name!r} has no attribute {attr!r}") from None
    if not isinstance(obj, type):
        raise UserError(f"{path!r} is not a class")
    return obj


def load_driver(name: str) -> type:
    """The node class registered under ``name`` in the entry-point group ``inhand.drivers``."""
    found = [ep for ep in entry_points(group=DRIVER_GROUP) if ep.name == name]
    if not found:
        valid = ", ".join(driver_names()) or "none installed"
        raise UserError(f"unknown driver {name!r}; valid: {valid}")
    try:
        return load_class(found[0].value)
    except UserError as exc:
        raise UserError(f"driver {name!r} ({found[0].value}) failed to load: {exc}") from None


VIEWS_GROUP = "inhand.views"


def load_views(launch: str) -> list[Any]:
    """The view providers of a run (entry points ``inhand.views``): each entry point is a
    callable taking the launch file's ``nodes`` mapping (``launch``: its YAML or JSON text,
    e.g. the resolved text the supervisor hands its nodes) and returning a provider or None
    (the run has nothing it draws). A provider has ``channels(topic, mtype)`` (the view
    channels of a bus topic: ChannelSpec-like objects with ``topic``, ``schema_name``,
    ``schema_encoding``, ``schema_text``, ``message_encoding``, ``metadata`` and ``encode``),
    ``geometry_view()`` (the channel of its once-written message) and ``geometry(stamp)``
    (that message). The built-in one: the scene in Foxglove's 3D panel
    (:mod:`inhand.models.foxglove_scene`). No launch text, no providers; a provider that
    fails to load raises a UserError naming it."""
    import yaml

    try:
        doc = yaml.safe_load(launch) if launch else None
    except yaml.YAMLError:
        doc = None
    nodes = doc.get("nodes") if isinstance(doc, dict) else None
    if not isinstance(nodes, dict):
        return []
    providers = []
    for ep in sorted(entry_points(group=VIEWS_GROUP), key=lambda e: e.name):
        try:
            provider = ep.load()(nodes)
        except UserError as exc:
            raise UserError(f"views {ep.name!r} ({ep.value}): {exc}") from None
        except ImportError as exc:
            raise UserError(f"views {ep.name!r} ({ep.value}) failed to load: {exc}") from None
        if provider is not None:
            providers.append(provider)
    return providers
