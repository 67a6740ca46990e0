"""``inhand urdf SCENE``: the URDF of a scene's hand, generated from its MJCF
(:mod:`inhand.models.urdf`), on stdout or into ``--out FILE``.

``inhand urdf rotate_sphere --out allegro_right.urdf`` (the Allegro hand), ``inhand urdf
leap_rotate_card --out leap_right.urdf`` (the LEAP Hand).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from inhand.core.errors import UserError
from inhand.models import load_scene
from inhand.models.urdf import hand_urdf


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("scene", help="a scene name (models/scenes) or YAML path")
    parser.add_argument("--out", default=None, help="the URDF file to write (default: stdout)")


def run(args: argparse.Namespace) -> int:
    text = hand_urdf(load_scene(args.scene))
    if args.out is None:
        sys.stdout.write(text)
        return 0
    try:
        Path(args.out).write_text(text)
    except OSError as exc:
        raise UserError(f"--out {args.out}: {exc.strerror}") from None
    print(f"wrote {args.out}")
    return 0
