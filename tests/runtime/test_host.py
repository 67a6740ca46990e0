"""The node host process (``python -m inhand.runtime.host``): a SIGTERM that comes while a
driver is still waiting for its device at start-up stops the node at once, with exit code 0,
instead of after the driver's own start-up timeout."""

from __future__ import annotations

import signal
import socket
import subprocess
import sys
import time
import uuid

import pytest
import yaml
from ports import free_udp_port

from inhand.runtime.launchfile import load_text

pytest.importorskip("PyTac3D")


def _bound(port: int) -> bool:
    """Whether a socket holds UDP ``port`` on the loopback (the Tac3D receiver's)."""
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        try:
            s.bind(("127.0.0.1", port))
        except OSError:
            return True
    return False


@pytest.mark.parametrize("signum", [signal.SIGTERM, signal.SIGINT])
def test_a_signal_while_a_driver_waits_for_its_device_stops_it_at_once(signum) -> None:
    """The tac3d driver waits up to ``startup_timeout`` (here 120 s) for its sensors' first
    frames; none come. The signal ends the wait: exit 0 well before the timeout, the receiver's
    port freed."""
    port = free_udp_port()
    spec, = load_text(yaml.safe_dump({"nodes": {"tactile": {"driver": "tac3d", "params": {
        "scene": "rotate_sphere", "port": port, "startup_timeout": 120.0}}}})).nodes
    proc = subprocess.Popen([sys.executable, "-P", "-m", "inhand.runtime.host", "--run-id",
                             f"host{uuid.uuid4().hex[:8]}", "--spec", spec.to_json()],
                            stderr=subprocess.PIPE, text=True)
    try:
        deadline = time.monotonic() + 60
        while not _bound(port):                      # the driver is in its start-up wait
            assert proc.poll() is None, proc.stderr.read()
            assert time.monotonic() < deadline, "the tac3d driver never opened its port"
            time.sleep(0.05)
        proc.send_signal(signum)
        rc = proc.wait(timeout=30)                   # far below the driver's 120 s
        err = proc.stderr.read()
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
        proc.stderr.close()
    assert rc == 0, err
    assert f"stopped by {signal.Signals(signum).name} while starting" in err
    assert not _bound(port)


def test_a_signal_inside_an_import_counts_as_a_start_interrupted() -> None:
    """A signal that lands while a C extension initialises surfaces as that import's
    ImportError, raised from StartInterrupted: the host finds it in the chain (and exits 0);
    an ImportError of its own is not one."""
    from inhand.runtime.host import StartInterrupted, _start_interrupted

    def _import_cut_by_a_signal() -> None:
        try:
            raise StartInterrupted("SIGTERM")
        except StartInterrupted as exc:
            raise ImportError("initialization failed") from exc

    with pytest.raises(RuntimeError) as wrapped:
        try:
            _import_cut_by_a_signal()
        except ImportError as exc:
            raise RuntimeError("building the node failed") from exc
    found = _start_interrupted(wrapped.value)
    assert isinstance(found, StartInterrupted) and str(found) == "SIGTERM"
    assert _start_interrupted(ImportError("no module named x")) is None
