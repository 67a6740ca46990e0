"""``inhand agent NAME --listen ENDPOINT --secret-file FILE [--tls-certificate C --tls-key K]``.

Runs the nodes that launch files place on this host (``hosts: {NAME: {endpoint: ...}}``, a
node's ``host: NAME``) for the supervisors that connect to ENDPOINT with the secret of FILE;
:mod:`inhand.runtime.agent`. It serves one run at a time, run after run, until SIGTERM or
Ctrl-C. Exit code 0 when stopped, 2 on bad input (a bad secret file, an endpoint that cannot
be opened).
"""

from __future__ import annotations

import argparse
import signal
from pathlib import Path

from inhand.core.errors import UserError


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("name", help="this host's name in the launch files' hosts: section")
    parser.add_argument("--listen", required=True, metavar="ENDPOINT",
                        help="where supervisors connect: tcp/, tls/ or quic/HOST:PORT")
    parser.add_argument("--secret-file", required=True, type=Path,
                        help="the hosts' secret (yours, mode 600, >= 32 characters)")
    parser.add_argument("--tls-certificate", type=Path, help="this agent's certificate (tls/quic)")
    parser.add_argument("--tls-key", type=Path, help="its private key (yours, mode 600)")


def run(args: argparse.Namespace) -> int:
    from inhand.runtime.access import TlsFiles, private_file, read_secret
    from inhand.runtime.agent import Agent
    from inhand.runtime.launchfile import HOST_ENDPOINT_RE, NAME_RE

    if not NAME_RE.match(args.name):
        raise UserError(f"host name {args.name!r}: a letter followed by letters, digits or _")
    if not HOST_ENDPOINT_RE.match(args.listen):
        raise UserError(f"--listen must be tcp/, tls/ or quic/HOST:PORT, got {args.listen!r}")
    encrypted = not args.listen.startswith("tcp/")
    if encrypted != (args.tls_certificate is not None) or \
            (args.tls_certificate is None) != (args.tls_key is None):
        raise UserError("a tls/ or quic/ endpoint needs --tls-certificate and --tls-key (and "
                        "a tcp/ endpoint neither)")
    tls = None
    if encrypted:
        tls = TlsFiles(args.tls_certificate, private_file(args.tls_key, "TLS private key"))
    agent = Agent(args.name, args.listen, read_secret(args.secret_file), tls)

    def on_signal(_signum: int, _frame: object) -> None:
        agent.stop()

    signal.signal(signal.SIGTERM, on_signal)
    signal.signal(signal.SIGINT, on_signal)
    agent.serve()
    return 0
