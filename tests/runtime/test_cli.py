"""The command line: unknown verbs and benchmarks are one-line errors with exit code 2."""

import subprocess


def test_unknown_command_is_one_line_error(inhand_cmd: list[str]) -> None:
    result = subprocess.run([*inhand_cmd, "frobnicate"], capture_output=True, text=True)
    assert result.returncode == 2
    assert result.stderr.count("\n") == 1
    assert "unknown command 'frobnicate'" in result.stderr and "launch" in result.stderr


def test_unknown_bench_lists_valid_parts(inhand_cmd: list[str]) -> None:
    result = subprocess.run([*inhand_cmd, "bench", "nope"], capture_output=True, text=True)
    assert result.returncode == 2
    assert "unknown benchmark 'nope'" in result.stderr and "bus" in result.stderr
