"""`inhand bench bus` runs end to end and reports flat figures with units in the keys."""

import json
import subprocess

import pytest


@pytest.mark.slow
def test_bench_bus_quick_json(inhand_cmd: list[str]) -> None:
    result = subprocess.run(
        [*inhand_cmd, "bench", "bus", "--json", "--quick", "--transports", "inhand,zenoh_tcp",
         "--sizes", "1kb,1mb"], capture_output=True, text=True, timeout=120)
    assert result.returncode == 0, result.stderr
    figures = json.loads(result.stdout)
    for transport in ("inhand", "zenoh_tcp"):
        for size in ("1kb", "1mb"):
            key = f"{transport}_{size}"
            assert 0 < figures[f"{key}_p50_us"] <= figures[f"{key}_p99_us"]
            assert figures[f"{key}_msgs_per_s"] > 0
            assert 0 < figures[f"{key}_received_pct"] <= 100
    assert "iceoryx2" in result.stderr


def test_bench_bus_bad_option_is_a_user_error(inhand_cmd: list[str]) -> None:
    result = subprocess.run([*inhand_cmd, "bench", "bus", "--transports", "carrier_pigeon"],
                            capture_output=True, text=True, timeout=60)
    assert result.returncode == 2
    assert "unknown transport carrier_pigeon" in result.stderr
