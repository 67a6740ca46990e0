"""Shared test fixtures."""

from __future__ import annotations

import os
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]


@pytest.fixture
def inhand_cmd() -> list[str]:
    """The `inhand` console script of the interpreter running the tests, as argv prefix."""
    return [sys.executable, "-m", "inhand.runtime.cli"]


@pytest.fixture(autouse=True)
def _no_display(monkeypatch: pytest.MonkeyPatch) -> None:
    """Tests never open windows; plotting uses the Agg backend."""
    monkeypatch.setenv("MPLBACKEND", "Agg")
    os.environ.setdefault("MPLBACKEND", "Agg")
