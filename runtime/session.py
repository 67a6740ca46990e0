"""One run of a launch spec in this process: run ids, the run's access, bus and supervisor.

:func:`open_session` is the one place that makes a run's private directory and secret
(:meth:`inhand.runtime.access.BusAccess.create`), opens its hub Bus on the unix socket in that
directory (plus the launch file's ``bus.listen`` endpoints for other hosts, and connected to
the agents of its ``hosts:``, which it checks before anything starts), builds its
:class:`inhand.runtime.supervisor.Supervisor` with a ``ProcessSpawner``, and cleans up on every
way out (the bus closed, the run's shared-memory segments and directory removed, signal
handlers and redirected output restored); :func:`run_session` runs the spec to its end in it.
"""

from __future__ import annotations

import contextlib
import os
import re
import secrets
import signal
import socket
import sys
import time
from collections.abc import Iterator
from pathlib import Path
from typing import TYPE_CHECKING, TextIO

if TYPE_CHECKING:
    from inhand.runtime.launchfile import LaunchSpec
    from inhand.runtime.status import StatusPrinter
    from inhand.runtime.supervisor import Supervisor

STOP_SIGNALS = (signal.SIGINT, signal.SIGTERM)
DOUBLE_SIGNAL = 1.0   # s: a second signal within this of the first is the same Ctrl-C


def make_run_id(name: str) -> str:
    """A run id unique on this host: ``<name>-<yyyymmdd-hhmmss>-<6 hex>`` (A-Z a-z 0-9 _ -)."""
    slug = re.sub(r"[^A-Za-z0-9_-]+", "_", name)[:32] or "run"
    return f"{slug}-{time.strftime('%Y%m%d-%H%M%S')}-{secrets.token_hex(3)}"


def free_port() -> int:
    """A loopback TCP port that is free right now (bind to port 0)."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@contextlib.contextmanager
def open_session(spec: LaunchSpec, *, run_id: str | None = None, shm: bool = True,
                 printer: StatusPrinter | None = None, output: str | Path | None = None,
                 launch_text: str | None = None) -> Iterator[Supervisor]:
    """The Supervisor of ``spec`` on a new hub Bus (the run directory's socket), not started.

    ``run_id``: default ``make_run_id(spec.name)``; ``shm=False``: every record over zenoh's
    network transport; ``printer``: the status printer (default: a StatusPrinter on stderr, or
    a plain one on ``output``); ``output``: a file that this process's stdout and stderr (file
    descriptors 1 and 2, so also the node processes') go to meanwhile; ``launch_text``: the
    launch file handed to the nodes for the log (default ``spec.text``). On exit, however it
    happens: the bus is closed, the run's /dev/shm segments and directory removed, the
    output restored.
    """
    from inhand.runtime.access import BusAccess, read_secret
    from inhand.runtime.bus import Bus
    from inhand.runtime.hosts import Hosts
    from inhand.runtime.shm import remove_segments
    from inhand.runtime.status import StatusPrinter
    from inhand.runtime.supervisor import ProcessSpawner, Supervisor

    run_id = run_id or make_run_id(spec.name)
    with _redirected(output) as stream:
        if printer is None and stream is not None:
            printer = StatusPrinter(stream=stream, tty=False)
        access = BusAccess.create(spec.bus)
        text = spec.text if launch_text is None else launch_text
        try:
            secret = read_secret(spec.hosts[0].secret_file) if spec.hosts else ""
            if spec.hosts:
                access.join_hosts(secret, next((h.root_ca for h in spec.hosts if h.root_ca), None))
            bus = Bus(run_id, listen=[access.endpoint, *access.listen], shm=shm, access=access,
                      connect=[h.endpoint for h in spec.hosts] or None)
            hosts = None
            try:
                spawner = ProcessSpawner(run_id, access.endpoint, spec.clock, shm=shm,
                                         launch_text=text, access=access)
                if spec.hosts:
                    hosts = Hosts(spec, bus, run_id, text, secret, shm=shm)
                    hosts.check()
                    spawner = hosts.spawner(spawner)
                yield Supervisor(spec, bus, run_id, spawner, printer=printer, hosts=hosts)
            finally:
                if hosts is not None:
                    hosts.close()
                bus.close()
                remove_segments(run_id)
        finally:
            access.remove()


def run_session(spec: LaunchSpec, *, stop_on_signals: bool = False, **options: object) -> int:
    """Run ``spec`` to its end in :func:`open_session` (``options`` are its keywords); returns
    the supervisor's exit code. ``stop_on_signals``: SIGINT/SIGTERM ask for an orderly stop,
    a second one (a second later or more) kills the nodes at once; the previous handlers are
    restored afterwards (main thread only)."""
    with open_session(spec, **options) as supervisor:
        with _stopped_by_signals(supervisor) if stop_on_signals else contextlib.nullcontext():
            return supervisor.run()


@contextlib.contextmanager
def _stopped_by_signals(supervisor: Supervisor) -> Iterator[None]:
    first: list[float] = []

    def on_signal(signum: int, _frame: object) -> None:
        # a second Ctrl-C kills the nodes at once; one within a second of the first is the
        # same Ctrl-C delivered twice (the terminal's and a wrapper's, e.g. timeout, uv run)
        if first and time.monotonic() - first[0] > DOUBLE_SIGNAL:
            supervisor.kill_all()
        first.append(time.monotonic())
        supervisor.request_stop()

    previous = {s: signal.signal(s, on_signal) for s in STOP_SIGNALS}
    try:
        yield
    finally:
        for s, handler in previous.items():
            signal.signal(s, handler)


@contextlib.contextmanager
def _redirected(path: str | Path | None) -> Iterator[TextIO | None]:
    """File descriptors 1 and 2 sent to ``path`` meanwhile (the open file is yielded); with
    None nothing changes (None is yielded)."""
    if path is None:
        yield None
        return
    sys.stdout.flush()
    sys.stderr.flush()
    saved = os.dup(1), os.dup(2)
    try:
        with open(path, "w") as out:
            os.dup2(out.fileno(), 1)
            os.dup2(out.fileno(), 2)
            try:
                yield out
            finally:
                sys.stdout.flush()
                sys.stderr.flush()
                os.dup2(saved[0], 1)
                os.dup2(saved[1], 2)
    finally:
        os.close(saved[0])
        os.close(saved[1])
