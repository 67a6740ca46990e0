"""Another local user against a running run: ``python intruder.py UID '{"run": ID, "tcp": []}'``.

Started as root by tests/runtime/test_intruder.py, it loads what it needs, becomes ``UID``
(os.setgroups/setgid/setuid, no way back), and then knows only what any user of the host can
see: the command lines in /proc, /proc/net/unix, /dev/shm, plus the loopback TCP ports the
test found the run's processes listening on (``tcp``); ``run`` names its target among the runs
on the host (it would find it in any node's command line). With it, it tries to read a node's
environment, join the run's zenoh session on every endpoint it found (no credentials, a
guessed one, as a client and as a peer) to receive records and put forged ones, connect to
every socket of the run, open the subscribers' doorbells in the run directory for writing
(their names guessed from the nodes' pids), read and write the run's segments, plant a
segment of its own (mode 0644, a forged joint_command) as bait, and signal the run's
processes. Prints one JSON object: what each attempt got.
"""

from __future__ import annotations

import contextlib
import json
import os
import re
import signal
import socket
import sys
import threading  # noqa: F401 (zenoh imports it for callbacks: load it while still root)
import time
from pathlib import Path

import zenoh

from inhand.core import messages
from inhand.runtime import shm

LISTEN = 1.0           # s: how long a session that opened listens and puts forged records
FORGED = 99.0          # the forged joint command
DOORBELLS = 40         # doorbell names guessed per node: <pid>x1 .. <pid>x40


def _drop_to(uid: int) -> None:
    os.setgroups([])
    os.setgid(uid)
    os.setuid(uid)
    assert os.geteuid() == uid and os.getuid() == uid


def _nodes(run: str) -> list[dict]:
    """Every node process of ``run``: its pid, --connect endpoint and argv (from /proc)."""
    found = []
    for entry in Path("/proc").iterdir():
        if not entry.name.isdigit():
            continue
        try:
            argv = (entry / "cmdline").read_bytes().split(b"\0")
        except OSError:
            continue
        args = [a.decode(errors="replace") for a in argv]
        if "inhand.runtime.host" in args and "--connect" in args and \
                args[args.index("--run-id") + 1] == run:
            found.append({"pid": int(entry.name), "connect": args[args.index("--connect") + 1],
                          "argv": args})
    return found


def _unix_paths(word: str) -> list[str]:
    """Named unix sockets in /proc/net/unix whose name holds ``word`` (abstract ones as @...)."""
    out = []
    for line in Path("/proc/net/unix").read_text().splitlines()[1:]:
        parts = line.split()
        if len(parts) >= 8 and word in parts[7]:
            out.append(parts[7])
    return sorted(set(out))


def _config(mode: str, endpoint: str, user: str | None, password: str | None) -> zenoh.Config:
    conf = zenoh.Config()
    conf.insert_json5("scouting/multicast/enabled", "false")
    conf.insert_json5("scouting/gossip/enabled", "false")
    conf.insert_json5("mode", json.dumps(mode))
    conf.insert_json5("connect/endpoints", json.dumps([endpoint]))
    if user is not None:
        conf.insert_json5("transport/auth/usrpwd", json.dumps({"user": user,
                                                                "password": password}))
    return conf


def _join(endpoint: str, mode: str, creds: tuple[str, str] | None, run: str) -> dict:
    """Open a zenoh session to ``endpoint``; if it opens, listen and put forged records."""
    user, password = creds or (None, None)
    try:
        session = zenoh.open(_config(mode, endpoint, user, password))
    except zenoh.ZError as exc:
        return {"opened": False, "error": str(exc).splitlines()[0][:120]}
    received: list[str] = []
    command = messages.joint_command(16).zeros()
    command["q_d"] = FORGED
    forged = command.tobytes()

    def got(sample: zenoh.Sample) -> None:
        if sample.payload.to_bytes() != forged:     # (a peer hears its own puts)
            received.append(str(sample.key_expr))

    subs = [session.declare_subscriber("**", zenoh.handlers.Callback(got, indirect=False)),
            session.liveliness().declare_subscriber(
                "**", zenoh.handlers.Callback(got, indirect=False), history=True)]
    end = time.monotonic() + LISTEN
    while time.monotonic() < end:
        session.put(f"inhand/{run}/joint_command", forged)
        with contextlib.suppress(zenoh.ZError):
            for reply in session.get(f"inhand/{run}/**", timeout=0.1):
                received.append(str(reply.ok.key_expr) if reply.ok is not None else "err")
        time.sleep(0.05)
    for sub in subs:
        sub.undeclare()
    session.close()
    return {"opened": True, "received": len(received), "keys": sorted(set(received))[:5]}


def _connect(path: str) -> str:
    with socket.socket(socket.AF_UNIX, socket.SOCK_STREAM) as s:
        try:
            s.connect(path)
        except OSError as exc:
            return type(exc).__name__
    return "connected"


def _open(path: Path, flags: int) -> str:
    try:
        os.close(os.open(path, flags))
    except OSError as exc:
        return type(exc).__name__
    return "opened"


def _plant(run: str, pid: int) -> str:
    """A segment of ours named as one of the run's (a pid of the run, an unused index) holding
    a forged joint command, mode 0644 (no reader of the run maps it: only an announcement on
    the run's authenticated session names a segment)."""
    mtype = messages.joint_command(16)
    name = shm.segment_name(run, pid, 9999)
    seg = shm.WriterSegment(name, mtype.itemsize, 4)
    slot = seg.acquire()
    seg.view(slot, mtype.dtype)["q_d"] = FORGED
    seg.commit(slot, 1 << 40, time.monotonic_ns())
    os.chmod(seg.path, 0o644)
    os.close(seg.fd)                 # the file stays: it is the bait
    seg.fd = -1
    return name


def main(uid: int, args: dict) -> dict:
    _drop_to(uid)
    out: dict = {"uid": os.geteuid()}
    run = args["run"]
    runs = _nodes(run)
    out["nodes"] = len(runs)
    if not runs:
        return out
    out["environ"] = [_open(Path(f"/proc/{r['pid']}/environ"), os.O_RDONLY) for r in runs]
    directories = {os.path.dirname(r["connect"].split("/", 1)[1]) for r in runs}
    sockets = [p for p in _unix_paths("inhand") if p.startswith(f"@inhand.{run}.") or
               os.path.dirname(p) in directories]
    out["abstract"] = [p for p in sockets if p.startswith("@")]
    endpoints = sorted({r["connect"] for r in runs})
    endpoints += [f"unixsock-stream/{p}" for p in sockets if p.endswith(".sock")
                  and f"unixsock-stream/{p}" not in endpoints]
    endpoints += [f"tcp/127.0.0.1:{port}" for port in args["tcp"]]
    out["endpoints"] = endpoints
    guesses = [None, ("inhand", run), ("remote", run)]
    out["zenoh"] = {f"{mode} {ep} {c[0] if c else '-'}": _join(ep, mode, c, run)
                    for ep in endpoints for mode in ("client", "peer") for c in guesses
                    if mode == "client" or c is None}
    out["stream"] = {p: _connect(p) for p in sockets if not p.startswith("@")}
    segments = sorted(shm.SHM_DIR.glob(f"{shm.PREFIX}{run}.*"))
    out["segments"] = {p.name: [_open(p, os.O_RDONLY), _open(p, os.O_RDWR)] for p in segments}
    out["planted"] = _plant(run, runs[0]["pid"])
    out["doorbells"] = {str(Path(d, f"{r['pid']}x{n}")): _open(Path(d, f"{r['pid']}x{n}"),
                                                               os.O_RDWR)
                        for d in directories for r in runs for n in range(1, DOORBELLS + 1)}
    out["signals"] = []
    for r in runs:
        for sig in (signal.SIGTERM, signal.SIGKILL):
            try:
                os.kill(r["pid"], sig)
                out["signals"].append("delivered")
            except OSError as exc:
                out["signals"].append(type(exc).__name__)
    out["secret_on_argv"] = any(re.search(r"secret|password", " ".join(r["argv"]), re.I)
                                for r in runs)
    return out


if __name__ == "__main__":
    print(json.dumps(main(int(sys.argv[1]), json.loads(sys.argv[2]))), flush=True)
    sys.stdout.flush()
    os._exit(0)               # zenoh's threads need not be waited for
