"""The session helper: one real run of launch/demo.yaml under lockstep, and its clean-up on
every way out (a failing supervisor, bad input in a node, a bus that cannot open)."""

from __future__ import annotations

import io
import os
import signal
from importlib import resources
from pathlib import Path

import pytest

from inhand.core.errors import UserError
from inhand.runtime import launchfile
from inhand.runtime.session import make_run_id, run_session
from inhand.runtime.status import StatusPrinter
from inhand.runtime.supervisor import EXIT_BAD_INPUT, EXIT_OK, Supervisor

DEMO = Path(str(resources.files("inhand.launch").joinpath("demo.yaml")))


def _demo(*overrides: str) -> launchfile.LaunchSpec:
    return launchfile.load(DEMO, ["clock=lockstep", "duration=0.5", *overrides])


def _segments(run_id: str) -> list[str]:
    return [p.name for p in Path("/dev/shm").glob(f"inhand.{run_id}.*")]


def _handlers() -> list[object]:
    return [signal.getsignal(s) for s in (signal.SIGINT, signal.SIGTERM)]


def _stdout() -> tuple[int, int]:
    st = os.fstat(1)
    return st.st_dev, st.st_ino


def test_a_lockstep_run_of_the_demo_completes_and_leaves_nothing(tmp_path: Path) -> None:
    run_id, handlers, stdout = make_run_id("demo"), _handlers(), _stdout()
    out = tmp_path / "run.txt"
    seen: list[list[str]] = []
    original = Supervisor.run

    def run(sup: Supervisor) -> int:       # look at the run while it is open
        seen.append(_segments(run_id))
        assert _handlers() != handlers and _stdout() != stdout
        return original(sup)

    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(Supervisor, "run", run)
        assert run_session(_demo(), run_id=run_id, output=out, stop_on_signals=True) == EXIT_OK
    assert seen and seen[0]                      # the supervisor's bus had segments
    assert _segments(run_id) == [] and _handlers() == handlers and _stdout() == stdout
    text = out.read_text()                       # status and events went to the file
    assert f"start: run {run_id}: 3 nodes, lockstep clock" in text and "stop: completed" in text


def test_a_failing_supervisor_still_cleans_up(monkeypatch: pytest.MonkeyPatch,
                                              tmp_path: Path) -> None:
    def broken(sup: Supervisor) -> None:
        raise RuntimeError("broken lockstep loop")

    monkeypatch.setattr(Supervisor, "_run_lockstep", broken)
    run_id, handlers, stdout = make_run_id("demo"), _handlers(), _stdout()
    with pytest.raises(RuntimeError, match="broken lockstep loop"):
        run_session(_demo(), run_id=run_id, output=tmp_path / "run.txt", stop_on_signals=True)
    assert _segments(run_id) == [] and _handlers() == handlers and _stdout() == stdout
    assert "stop: completed" in (tmp_path / "run.txt").read_text()   # the nodes were stopped


def test_bad_input_in_a_node_is_exit_2_and_leaves_nothing() -> None:
    run_id, out = make_run_id("demo"), io.StringIO()
    code = run_session(_demo("sensor.n_joints=0"), run_id=run_id,
                       printer=StatusPrinter(out, tty=False))
    assert code == EXIT_BAD_INPUT and "sensor: bad input" in out.getvalue()
    assert _segments(run_id) == []


def test_a_bus_that_cannot_open_restores_the_output(tmp_path: Path) -> None:
    stdout = _stdout()
    with pytest.raises(UserError, match="run id"):
        run_session(_demo(), run_id="bad/run", output=tmp_path / "run.txt")
    assert _stdout() == stdout
