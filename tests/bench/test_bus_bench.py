"""`inhand bench bus` runs end to end and reports flat figures with units in the keys."""

import json
import subprocess

import pytest


@pytest.mark.slow
def test_bench_bus_quick_json(inhand_cmd: list[str]) -> None:
    """Every same-host path side by side: the event wake-up, the busy-poll, plain zenoh and
    iceoryx2 (the bench extra; without it, its absence is said and counted)."""
    result = subprocess.run(
        [*inhand_cmd, "bench", "bus", "--json", "--quick", "--transports",
         "inhand,inhand_spin,zenoh_tcp,iceoryx2", "--sizes", "1kb,1mb"],
        capture_output=True, text=True, timeout=180)
    assert result.returncode == 0, result.stderr
    figures = json.loads(result.stdout)
    transports = ["inhand", "inhand_spin", "zenoh_tcp"]
    if figures["iceoryx2_installed"]:
        transports.append("iceoryx2")
        assert figures["speedup_inhand_vs_iceoryx2_1kb_p50_x"] > 0
    else:
        assert "iceoryx2's Python binding is not installed" in result.stderr
        assert not any(k.startswith("iceoryx2_1kb") for k in figures)
    for transport in transports:
        for size in ("1kb", "1mb"):
            key = f"{transport}_{size}"
            assert 0 < figures[f"{key}_p50_us"] <= figures[f"{key}_p99_us"]
            assert figures[f"{key}_msgs_per_s"] > 0
            assert 0 < figures[f"{key}_received_pct"] <= 100


def test_bench_bus_bad_option_is_a_user_error(inhand_cmd: list[str]) -> None:
    result = subprocess.run([*inhand_cmd, "bench", "bus", "--transports", "carrier_pigeon"],
                            capture_output=True, text=True, timeout=60)
    assert result.returncode == 2
    assert "unknown transport carrier_pigeon" in result.stderr


def test_bench_bus_hosts_with_load_is_a_user_error(inhand_cmd: list[str]) -> None:
    """--hosts measures the link alone: asked with --load too, it says so instead of
    silently leaving the load out."""
    result = subprocess.run([*inhand_cmd, "bench", "bus", "--hosts", "--load"],
                            capture_output=True, text=True, timeout=60)
    assert result.returncode == 2, result.stderr
    assert "--hosts and --load" in result.stderr and len(result.stderr.strip().splitlines()) == 1
