"""The command line: unknown verbs and benchmarks are one-line errors with exit code 2."""

import os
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


def test_closed_stdout_is_not_a_traceback(inhand_cmd: list[str]) -> None:
    """`inhand drivers | head -0`: the reader went away; no traceback, exit 0."""
    read, write = os.pipe()
    os.close(read)
    try:
        result = subprocess.run([*inhand_cmd, "drivers"], stdout=write, stderr=subprocess.PIPE,
                                text=True)
    finally:
        os.close(write)
    assert "Traceback" not in result.stderr
    assert result.returncode == 0, result.stderr
