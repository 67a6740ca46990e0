"""``inhand drivers``: list the installed driver plugins with their sensors (the topics a driver
publishes, its ``outputs``) and actuators (the topics it subscribes, its ``inputs``)."""

from __future__ import annotations

import argparse
import json
from importlib.metadata import entry_points

from inhand.core.errors import UserError
from inhand.drivers.api import describe
from inhand.runtime.plugins import DRIVER_GROUP, load_class


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--json", action="store_true", help="print one JSON object")


def installed() -> dict[str, dict]:
    """name -> description of every driver in the entry-point group (load errors included)."""
    out: dict[str, dict] = {}
    for ep in sorted(entry_points(group=DRIVER_GROUP), key=lambda e: e.name):
        if ep.name in out:
            continue
        try:
            out[ep.name] = describe(load_class(ep.value))
        except UserError as exc:
            out[ep.name] = {"class": ep.value, "error": str(exc)}
        dist = getattr(ep, "dist", None)
        out[ep.name]["package"] = dist.name if dist is not None else ""
    return out


def run(args: argparse.Namespace) -> int:
    drivers = installed()
    if args.json:
        print(json.dumps(drivers))
        return 0
    if not drivers:
        print("no drivers installed (entry-point group inhand.drivers)")
        return 0
    for name, info in drivers.items():
        print(f"{name}  ({info['class']}, package {info['package'] or '?'})")
        if "error" in info:
            print(f"  not loadable: {info['error']}")
            continue
        if info["summary"]:
            print(f"  {info['summary']}")
        for kind in ("sensors", "actuators"):
            topics = ", ".join(f"{t}: {m}" for t, m in info[kind].items()) or "-"
            print(f"  {kind + ':':<10} {topics}")
        if info["params"]:
            print(f"  {'params:':<10} {', '.join(info['params'])}")
    return 0
