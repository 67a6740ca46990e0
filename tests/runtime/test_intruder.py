"""Nobody else drives the hand: another local user against a real run (docs/security.md).

A real ``inhand launch`` of the demo graph with a recorder; while it runs, intruder.py (started
as root, then user nobody) tries every way in it can find: the run's zenoh session on every
endpoint, the subscribers' doorbells, the segments, a planted segment of its own, signals.
Root only: becoming another user needs it.
"""

from __future__ import annotations

import json
import os
import re
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest

from inhand.runtime import shm
from inhand.runtime.access import ENV_DIR, ENV_SECRET
from inhand.runtime.logread import LogReader

NOBODY = 65534
INTRUDER = Path(__file__).with_name("intruder.py")
NODES = ("sensor", "controller", "sink", "recorder")
TIMEOUT = 60.0        # s: upper bound for the run to come up, the intruder and the stop
LAUNCH = """\
extends: demo
name: intruded
duration: null
nodes:
  recorder:
    class: inhand.runtime.recorder:RecorderNode
    role: recorder
    params: {{path: {log}}}
"""


def _children(pid: int) -> list[int]:
    out = []
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            fields = stat.read_text().rsplit(")", 1)[1].split()
        except OSError:
            continue
        if int(fields[1]) == pid:
            out.append(int(stat.parent.name))
    return out


def _socket_inodes(pid: int) -> set[int]:
    out = set()
    for fd in Path(f"/proc/{pid}/fd").iterdir():
        try:
            m = re.fullmatch(r"socket:\[(\d+)\]", os.readlink(fd))
        except OSError:
            continue
        if m:
            out.add(int(m.group(1)))
    return out


def _unix_names() -> dict[int, str]:
    """inode -> name ("" unnamed, "@..." abstract) of every unix socket of the host."""
    out = {}
    for line in Path("/proc/net/unix").read_text().splitlines()[1:]:
        parts = line.split()
        out[int(parts[6])] = parts[7] if len(parts) > 7 else ""
    return out


def _inet_sockets() -> dict[int, tuple[str, int, str]]:
    """inode -> (protocol, local port, state) of every TCP and UDP socket of the host."""
    out = {}
    for proto in ("tcp", "tcp6", "udp", "udp6"):
        for line in Path(f"/proc/net/{proto}").read_text().splitlines()[1:]:
            parts = line.split()
            out[int(parts[9])] = (proto, int(parts[1].rsplit(":", 1)[1], 16), parts[3])
    return out


class _Output:
    """The run's output, read by a thread."""

    def __init__(self, proc: subprocess.Popen) -> None:
        self.lines: list[str] = []
        threading.Thread(target=self._read, args=(proc,), daemon=True).start()

    def _read(self, proc: subprocess.Popen) -> None:
        for line in proc.stdout:
            self.lines.append(line)

    def all_running(self) -> bool:
        """A status line shows every node stepping (a rate, not 'starting')."""
        return any(all(re.search(rf"\b{n} [1-9][0-9.]*Hz", line) for n in NODES)
                   for line in self.lines[-20:])


@pytest.mark.slow
@pytest.mark.skipif(os.geteuid() != 0, reason="becoming another user (nobody) needs root")
def test_another_user_cannot_join_listen_inject_or_stop_a_run(tmp_path: Path,
                                                              inhand_cmd: list[str]) -> None:
    log = tmp_path / "run.mcap"
    launch = tmp_path / "intruded.yaml"
    launch.write_text(LAUNCH.format(log=log))
    proc = subprocess.Popen([*inhand_cmd, "launch", str(launch)], stdout=subprocess.PIPE,
                            stderr=subprocess.STDOUT, text=True)
    output = _Output(proc)
    run_id = planted = None
    try:
        deadline = time.monotonic() + TIMEOUT
        while not output.all_running():
            assert proc.poll() is None and time.monotonic() < deadline, "".join(output.lines)
            time.sleep(0.1)
        nodes = _children(proc.pid)
        argv = {pid: Path(f"/proc/{pid}/cmdline").read_bytes().split(b"\0") for pid in nodes}
        env = dict(e.split(b"=", 1) for e in Path(f"/proc/{nodes[0]}/environ").read_bytes()
                   .split(b"\0") if b"=" in e)
        run_dir, secret = env[ENV_DIR.encode()].decode(), env[ENV_SECRET.encode()]
        run_id = argv[nodes[0]][argv[nodes[0]].index(b"--run-id") + 1].decode()
        # what root sees: every socket of the run is a file in its directory or unnamed, and
        # none is an internet socket; the secret is on no command line
        inodes = set().union(*(_socket_inodes(pid) for pid in [proc.pid, *nodes]))
        unix, inet = _unix_names(), _inet_sockets()
        named = {unix[i] for i in inodes if unix.get(i)}
        assert named and all(n.startswith(run_dir + "/") for n in named), named
        assert [inet[i] for i in inodes if i in inet] == []
        assert all(secret not in b" ".join(a) for a in argv.values())
        tcp = sorted({inet[i][1] for i in inodes if i in inet and inet[i][0].startswith("tcp")})

        attack = subprocess.run([sys.executable, str(INTRUDER), str(NOBODY),
                                 json.dumps({"run": run_id, "tcp": tcp})], capture_output=True,
                                text=True,
                                timeout=TIMEOUT)
        assert attack.returncode == 0, attack.stderr
        got = json.loads(attack.stdout)
        planted = got.get("planted")
        assert proc.poll() is None, "".join(output.lines)        # the run is still up
        proc.send_signal(signal.SIGINT)
        assert proc.wait(TIMEOUT) == 0, "".join(output.lines)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
        if planted:
            (shm.SHM_DIR / planted).unlink(missing_ok=True)
    text = "".join(output.lines)

    # the intruder found the run, and got nowhere
    assert got["uid"] == NOBODY and got["nodes"] == len(NODES)
    assert got["environ"] == ["PermissionError"] * len(NODES)
    assert got["abstract"] == [] and got["endpoints"]
    for attempt, result in got["zenoh"].items():
        assert not result["opened"] or result["received"] == 0, (attempt, result)
    assert not any(r["opened"] for a, r in got["zenoh"].items() if a.startswith("client"))
    refused = {"PermissionError"}
    assert got["stream"] and set(got["stream"].values()) == refused
    assert got["doorbells"] and set(got["doorbells"].values()) == refused
    assert got["segments"] and {v for pair in got["segments"].values() for v in pair} == refused
    assert set(got["signals"]) == refused and planted
    assert got["secret_on_argv"] is False       # what it could read of the nodes' argv

    # nothing was injected: every joint command is the controller's, every node ran to the
    # end, no reader was offered the planted segment (no forgery counted, no rejection)
    reader = LogReader(log)
    _, commands, _ = reader.decode("joint_command")
    assert len(commands) > 10 and np.all(np.abs(commands["q_d"]) < 1.0)
    for node in NODES[:3]:
        _, beats, _ = reader.decode(f"status/{node}")
        assert len(beats) and int(beats["rejected"].max()) == 0
        assert int(beats["bus_rejected"].max()) == 0       # nothing hostile even reached a reader
    _, events, _ = reader.decode("events")
    kinds = {bytes(k).rstrip(b"\0").decode() for k in events["kind"]}
    assert not kinds & {"crash", "fail", "restart", "kill"}, text
    assert secret not in log.read_bytes()
    # and the run left nothing behind but the intruder's own file
    assert not Path(run_dir).exists()
    assert not list(shm.SHM_DIR.glob(f"{shm.PREFIX}{run_id}.*"))
