"""The trial machinery every evaluation shares (inhand.evals.trials)."""

import os
import signal
import subprocess
import sys
import time

import pytest

from inhand.core.errors import UserError
from inhand.evals import trials


def test_latency_settings() -> None:
    assert trials.parse_latency("zero") == 0.0 and trials.parse_latency("budget") == "budget"
    assert trials.parse_latency("0.05") == 0.05
    for bad in ("-0.1", "soon", "inf", "nan"):
        with pytest.raises(UserError, match="--latency"):
            trials.parse_latency(bad)


def test_latency_labels_name_the_clock() -> None:
    from types import SimpleNamespace as Args

    assert trials.latency_label(Args(method="ours", clock="lockstep", latency="budget")) \
        == "lockstep, latency budget"
    assert "wall clock" in trials.latency_label(Args(method="ours", clock="wall", latency="budget"))
    assert "no latency" in trials.latency_label(Args(method="planning", latency=0.0))


def test_seed_roles() -> None:
    first = trials.EVALUATION_SEEDS_FROM
    assert trials.seed_role(0) == "tuning" and trials.seed_role(first - 1) == "tuning"
    assert trials.seed_role(first) == "evaluation"


def test_flow_yaml_loads_back_exactly() -> None:
    import yaml

    value = {"t": 0.1 + 0.2, "torque": [0.0, -1e-17, 3.0], "name": "a b"}
    text = trials.flow_yaml(value)
    assert "\n" not in text and yaml.safe_load(text) == value


def test_run_pool_keeps_the_order_of_the_specs() -> None:
    done = []
    out = trials.run_pool(abs, [-3, 1, -2, 5], jobs=2, lost=_lost, on_done=done.append)
    assert out == [3, 1, 2, 5]
    assert done == [1, 2, 3]        # the last completion is the caller's 100 %


def _lost(spec, reason: str) -> str:
    return f"lost {spec}: {reason}"


def _die_on_two(i: int) -> int:
    if i == 2:
        os._exit(9)          # as a worker killed by the OOM killer
    time.sleep(0.2)
    return i


def test_a_dead_worker_fails_its_trials_and_keeps_the_finished_ones() -> None:
    out = trials.run_pool(_die_on_two, [0, 1, 2, 3], jobs=1, lost=_lost)
    assert out[:2] == [0, 1]
    assert out[2].startswith("lost 2: worker process died") and out[3].startswith("lost 3")


SCRIPT = """
import sys, time
from inhand.evals.trials import run_pool

def work(i):
    import os
    print("worker", os.getpid(), flush=True)
    time.sleep(60)

if __name__ == "__main__":
    run_pool(work, list(range(6)), jobs=2, lost=lambda spec, why: why)
"""


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    with open(f"/proc/{pid}/stat") as f:     # a zombie is gone for our purposes
        return f.read().split()[2] != "Z"


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="reads /proc (Linux only)")
def test_sigterm_on_the_parent_stops_the_workers(tmp_path) -> None:
    script = tmp_path / "pool.py"
    script.write_text(SCRIPT)
    proc = subprocess.Popen([sys.executable, str(script)], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)
    pids = []
    for line in proc.stdout:           # both workers started
        if line.startswith("worker "):
            pids.append(int(line.split()[1]))
        if len(pids) == 2:
            break
    assert len(pids) == 2, f"the pool did not start: {proc.stderr.read()[-500:]}"
    proc.send_signal(signal.SIGTERM)
    assert proc.wait(timeout=30) != 0
    deadline = time.monotonic() + 10
    while any(_alive(p) for p in pids) and time.monotonic() < deadline:
        time.sleep(0.1)
    assert not any(_alive(p) for p in pids), "workers left running after SIGTERM"
