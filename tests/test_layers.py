"""The layers of docs/architecture.md, held by parsing every import of the source tree.

Every ``import inhand.X...`` / ``from inhand.X... import`` (at module level and inside
functions) is checked against ``ALLOWED``: the packages a module of each room may import.
Node modules (``*_node.py``, ``*_driver.py`` and ``drivers/api.py``) are the only modules of
``planners``, ``controllers`` and ``drivers`` that may import the middleware (``runtime``), and
no algorithm or device module imports a node module.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]

# room -> the packages its modules may import (besides the room itself)
ALLOWED: dict[str, set[str]] = {
    "core": set(),
    "runtime": {"core"},
    "models": {"core"},
    "planners": {"core", "models"},
    "controllers": {"core", "models"},
    "drivers": {"core", "models"},
    "planners:node": {"core", "models", "runtime"},
    "controllers:node": {"core", "models", "runtime"},
    "drivers:node": {"core", "models", "runtime"},
    "tasks": {"core", "models", "runtime"},
    "evals": {"core", "models", "runtime", "planners", "controllers", "drivers", "tasks"},
    "bench": {"core", "models", "runtime", "planners", "controllers", "drivers", "tasks",
              "evals"},
    "commands": {"core", "models", "runtime", "planners", "controllers", "drivers", "tasks",
                 "evals", "bench"},
}
ROOMS = sorted({room.split(":")[0] for room in ALLOWED})
NODE_ROOMS = ("planners", "controllers", "drivers")


def is_node_module(path: Path) -> bool:
    """A node (or driver) module: the only kind in an algorithm room that may use the bus."""
    return path.stem.endswith(("_node", "_driver")) or (path.parent.name, path.stem) == (
        "drivers", "api")


def room_of(path: Path) -> str:
    """The ALLOWED key of a source file (path relative to the repository)."""
    room = path.parts[0]
    return f"{room}:node" if room in NODE_ROOMS and is_node_module(path) else room


def inhand_imports(source: str) -> list[tuple[int, str]]:
    """(line, dotted module) of every import of an ``inhand.`` module, anywhere in the file."""
    out = []
    for node in ast.walk(ast.parse(source)):
        if isinstance(node, ast.Import):
            out += [(node.lineno, a.name) for a in node.names if a.name.startswith("inhand.")]
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            if node.module == "inhand":
                out += [(node.lineno, f"inhand.{a.name}") for a in node.names]
            elif node.module.startswith("inhand."):
                # `from inhand.pkg import mod` may name a module: count it as one
                out += [(node.lineno, f"{node.module}.{a.name}") for a in node.names]
    return out


def violations(path: Path, source: str) -> list[str]:
    """One line per import of ``path`` (relative to the repository) that its room forbids."""
    room = room_of(path)
    allowed = ALLOWED[room] | {path.parts[0]}
    bad = []
    for line, module in inhand_imports(source):
        parts = module.split(".")
        target = parts[1]
        if target not in allowed:
            bad.append(f"{path}:{line}: {room} imports {module} (allowed: "
                       f"{', '.join(sorted(allowed))})")
            continue
        if target == path.parts[0] and target in NODE_ROOMS and not room.endswith(":node"):
            if len(parts) > 2 and is_node_module(Path(target, parts[2] + ".py")):
                bad.append(f"{path}:{line}: {room} (not a node module) imports the node "
                           f"module {module}")
    return bad


def source_files() -> list[Path]:
    return sorted(p.relative_to(REPO) for room in ROOMS for p in (REPO / room).rglob("*.py"))


def test_every_room_has_sources_and_every_source_a_room() -> None:
    files = source_files()
    assert {p.parts[0] for p in files} == set(ROOMS)
    top = {p.name for p in REPO.iterdir() if p.is_dir() and any(p.rglob("*.py"))}
    assert top - set(ROOMS) <= {"tests", "launch", ".venv", "build"}, top - set(ROOMS)


def test_no_import_points_up_the_stack_or_across_a_boundary() -> None:
    bad = [v for p in source_files() for v in violations(p, (REPO / p).read_text())]
    assert not bad, "\n".join(bad)


@pytest.mark.parametrize(("path", "source"), [
    ("runtime/bus.py", "from inhand.planners.cimpc import Cimpc\n"),
    ("core/so3.py", "def f():\n    import inhand.runtime.bus\n"),
    ("planners/cimpc.py", "from inhand.runtime.node import Node\n"),
    ("planners/cimpc.py", "from inhand.planners import planner_node\n"),
    ("controllers/tracker.py", "from inhand.planners.warmstart import BETA2\n"),
    ("drivers/mujoco_sim.py", "from inhand.drivers.api import Driver\n"),
    ("tasks/task_node.py", "from inhand.evals import rotate_sphere\n"),
    ("evals/grasp.py", "from inhand import commands\n"),
])
def test_the_checker_flags_forbidden_imports(path: str, source: str) -> None:
    assert len(violations(Path(path), source)) == 1


@pytest.mark.parametrize(("path", "source"), [
    ("planners/planner_node.py", "from inhand.runtime.node import Node\n"),
    ("drivers/mujoco_driver.py", "from inhand.drivers.mujoco_sim import MujocoSim\n"),
    ("commands/cli.py", "from inhand.evals import grasp\nfrom inhand.bench import bus\n"),
    ("runtime/bus.py", "from inhand.core.messages import MessageType\n"),
])
def test_the_checker_passes_allowed_imports(path: str, source: str) -> None:
    assert violations(Path(path), source) == []
