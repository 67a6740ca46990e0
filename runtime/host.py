"""Entry point of a node process: ``python -P -m inhand.runtime.host --run-id R --connect E ...``.

The supervisor starts one per node. The host opens the run's Bus (connecting to the
supervisor's endpoint, scouting off, with the run directory and secret the supervisor put in its
environment, :meth:`inhand.runtime.access.BusAccess.from_environ`), builds the node from its
launch-file spec, runs its loop under the run clock and stops cleanly on SIGTERM/SIGINT or when
the supervisor disappears (then it also removes the supervisor's shared-memory segments and run
directory). A node on another host joins a run's TLS (or QUIC) endpoint, never a plain one,
with ``--secret-file`` and ``--tls-root-ca`` (and ``--tls-certificate``/``--tls-key`` when the
hub asks for client certificates); it has no supervisor on its host, so it runs on when the
shell that started it exits and stops on SIGTERM/SIGINT only; docs/security.md.

Exit codes: 0 clean stop (also on a SIGTERM/SIGINT while the node is still being built: a
driver waiting for its device gives up at once), 1 the node raised (a DeviceLostError in one
line, anything else with its traceback), 2 bad input (a UserError while building the node: the
supervisor does not restart it).
"""

from __future__ import annotations

import argparse
import atexit
import logging
import os
import signal
import sys
import threading
import traceback
from pathlib import Path
from typing import TYPE_CHECKING

from inhand.core.errors import DeviceLostError, UserError

if TYPE_CHECKING:
    from inhand.runtime.access import BusAccess


def _logger(name: str) -> logging.Logger:
    log = logging.getLogger(f"inhand.node.{name}")
    if not log.handlers:
        handler = logging.StreamHandler(sys.stderr)
        handler.setFormatter(logging.Formatter(f"[{name}] %(levelname)s: %(message)s"))
        log.addHandler(handler)
        log.setLevel(logging.INFO)
        log.propagate = False
    return log


def apply_realtime(priority: int) -> str | None:
    """Make the calling thread SCHED_FIFO at ``priority``; a warning text if not permitted."""
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))
    except (OSError, AttributeError) as exc:
        return f"real-time priority {priority} not permitted ({exc}); running normally"
    return None


class StartInterrupted(BaseException):
    """A SIGTERM/SIGINT that came while the node was being built (the constructor of a driver
    that waits for its device: a serial port, a camera, the first Tac3D frames)."""


def serve(run_id: str, connect: str | None, clock_kind: str, spec_json: str,
          stop: threading.Event, shm: bool = True, wait_start: bool = False,
          access: BusAccess | None = None, building: threading.Event | None = None) -> None:
    """Build the node of ``spec_json`` (a NodeSpec) and run it until ``stop`` is set.
    ``wait_start``: under the wall clock, step only after the supervisor's START; ``access``:
    the run's (default: the Bus's, unauthenticated); ``building``: cleared once the node is
    built (:func:`main`'s signal handler cancels a start while it is set). The node stops when
    its parent (the supervisor) exits, unless it is a node on another host
    (``access.remote``)."""
    from inhand.runtime.bus import Bus
    from inhand.runtime.clock import make_clock
    from inhand.runtime.launchfile import SPIN, NodeSpec
    from inhand.runtime.node import LoopConfig, NodeBus, NodeContext, NodeRunner
    from inhand.runtime.shm import remove_segments

    spec = NodeSpec.from_json(spec_json)
    cls = spec.node_class()
    parent = None if access is not None and access.remote else os.getppid()
    clock = make_clock(clock_kind)
    bus = Bus(run_id, connect=connect, shm=shm, access=access, spin=spec.realtime == SPIN)
    node = None
    try:
        node_bus = NodeBus(bus, clock, spec.name, cls.topics_for(spec.params), spec.remap,
                           spec.delayed)
        ctx = NodeContext(name=spec.name, run_id=run_id, params=dict(spec.params),
                          bus=node_bus, clock=clock, log=_logger(spec.name),
                          period=spec.period, budget=spec.budget)
        node = cls(ctx)
        if building is not None:
            building.clear()
        if spec.realtime and spec.realtime != SPIN:
            warning = apply_realtime(spec.realtime)
            if warning:
                ctx.log.warning(warning)
        config = LoopConfig(period=spec.period, budget=spec.budget,
                            skip=spec.on_overrun == "skip", warmup=spec.warmup,
                            wait_start=wait_start, trigger=spec.trigger_topic(),
                            trigger_timeout=spec.trigger_timeout or 0.0)
        NodeRunner(node, ctx, config, stop,
                   alive=lambda: parent is None or os.getppid() == parent).run()
    finally:
        if building is not None:    # cleaning up (a build that failed too): a signal now only
            building.clear()        # sets stop, never cuts the clean-up short or its exit code
        try:
            if node is not None:
                node.close()
        finally:
            bus.close()
            if parent is not None and os.getppid() != parent:   # the supervisor died:
                remove_segments(run_id, parent)                   # clean up after it too
                if access is not None:
                    access.remove_orphaned(parent)


def _access(args: argparse.Namespace) -> BusAccess | None:
    """The run's access: from the command line (a remote node), else from the environment the
    supervisor set (whose secret is then dropped from os.environ: the node's own children do
    not inherit it)."""
    from inhand.runtime.access import ENV_SECRET, BusAccess

    if args.secret_file is not None or args.tls_root_ca is not None:
        if args.secret_file is None or args.tls_root_ca is None:
            raise UserError("a remote node needs both --secret-file and --tls-root-ca")
        return BusAccess.remote_client(args.run_id, args.connect, args.secret_file,
                                       args.tls_root_ca, args.tls_certificate, args.tls_key)
    access = BusAccess.from_environ(os.environ)
    os.environ.pop(ENV_SECRET, None)
    return access


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="inhand.runtime.host")
    parser.add_argument("--run-id", required=True)
    parser.add_argument("--connect", default=None, help="zenoh endpoint of the supervisor")
    parser.add_argument("--clock", choices=("wall", "lockstep"), default="wall")
    parser.add_argument("--spec", required=True, help="the node's NodeSpec as JSON")
    parser.add_argument("--no-shm", action="store_true")
    parser.add_argument("--wait-start", action="store_true",
                        help="wall clock: step only after the supervisor's START")
    remote = parser.add_argument_group("a node on another host (--connect a run's tls/ or "
                                       "quic/ endpoint)")
    remote.add_argument("--secret-file", type=Path,
                        help="the run's secret (the launch file's bus.secret_file)")
    remote.add_argument("--tls-root-ca", type=Path, help="the CA of the hub's certificate")
    remote.add_argument("--tls-certificate", type=Path, help="this node's certificate (mTLS)")
    remote.add_argument("--tls-key", type=Path, help="this node's private key (mTLS)")
    args = parser.parse_args(argv)
    stop = threading.Event()
    building = threading.Event()
    building.set()

    def _on_signal(signum: int, _frame: object) -> None:
        stop.set()
        if building.is_set():        # a driver still waiting for its device: give up now
            building.clear()
            raise StartInterrupted(signal.Signals(signum).name)

    signal.signal(signal.SIGTERM, _on_signal)
    signal.signal(signal.SIGINT, _on_signal)
    name = "node"
    try:
        from inhand.runtime.launchfile import NodeSpec
        name = NodeSpec.from_json(args.spec).name
        # a remote node's doorbells are not in the run's directory: the network path only
        remote = args.secret_file is not None
        serve(args.run_id, args.connect, args.clock, args.spec, stop,
              shm=not (args.no_shm or remote), wait_start=args.wait_start, access=_access(args),
              building=building)
    except StartInterrupted as exc:
        print(f"[{name}] stopped by {exc} while starting", file=sys.stderr)
        return 0
    except UserError as exc:
        print(f"[{name}] error: {exc}", file=sys.stderr)
        return 2
    except DeviceLostError as exc:
        print(f"[{name}] failed: {exc}", file=sys.stderr)
        return 1
    except Exception as exc:
        interrupted = _start_interrupted(exc)
        if interrupted is not None:     # the signal landed inside an import or a C extension,
            print(f"[{name}] stopped by {interrupted} while starting",    # which wrapped it
                  file=sys.stderr)
            return 0
        print(f"[{name}] crashed:\n{traceback.format_exc()}", file=sys.stderr, end="")
        return 1
    return 0


def _start_interrupted(exc: BaseException) -> StartInterrupted | None:
    """The StartInterrupted that ``exc`` was raised from (its cause or context chain), if any:
    a signal that arrives while a module is being imported surfaces as that import's
    ImportError ("initialization failed" from a C extension), caused by StartInterrupted."""
    seen: set[int] = set()
    link: BaseException | None = exc
    while link is not None and id(link) not in seen:
        if isinstance(link, StartInterrupted):
            return link
        seen.add(id(link))
        link = link.__cause__ or link.__context__
    return None


def _leave(code: list[int]) -> None:
    """The host's last atexit handler (registered before any module of the node's): flush the
    logs and the standard streams, then end the process with ``code[0]``, skipping the
    interpreter's own teardown. A process that has just compiled its numba kernels (a fresh
    checkout's first run) spends seconds in that teardown, with no Python frame left, past the
    supervisor's grace period after SIGTERM; it would be killed instead of exiting."""
    logging.shutdown()
    for stream in (sys.stdout, sys.stderr):
        stream.flush()
    os._exit(code[0])


if __name__ == "__main__":
    exit_code = [1]
    atexit.register(_leave, exit_code)   # first registered, so it runs after all the others
    exit_code[0] = main()
    sys.exit(exit_code[0])
