"""Two hosts, one launch file (runtime/hosts.py, runtime/agent.py): the ``hosts:`` section,
and real runs between two network namespaces joined by a veth pair (root only): the default
rotate-sphere run with its planner on the other host, a link cut mid-run, and the bad input
that starts nothing anywhere (an unreachable agent, refused credentials, a node whose driver
plugin the agent lacks, another code version).
"""

from __future__ import annotations

import contextlib
import json
import os
import re
import subprocess
import sys
import threading
import time
from collections.abc import Iterator
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import numpy as np
import pytest
from waiting import until

from inhand.core.errors import UserError
from inhand.runtime import launchfile, loginfo, netns
from inhand.runtime.agent import code_version, rpc_key
from inhand.runtime.logread import LogReader

SECRET = "a-secret-of-the-hosts-0123456789abcdefghij"
PORT = 7448
CLI = [sys.executable, "-P", "-m", "inhand.commands.cli"]
DEMO_NODES = """
  sensor: {class: "inhand.runtime.demo:Sensor", rate: 60, params: {n_joints: 16}}
  controller: {class: "inhand.runtime.demo:Controller", rate: 30, budget: 0.02,
               params: {n_joints: 16, gain: 0.2}}
  sink: {class: "inhand.runtime.demo:Sink", rate: 30, role: actuator,
         params: {n_joints: 16}, on_crash: stop, host: arm}
"""


def _secret(path: Path, text: str = SECRET) -> Path:
    path.write_text(text + "\n")
    path.chmod(0o600)
    return path


def _split(tmp: Path, endpoint: str, secret: Path, nodes: str = DEMO_NODES, extra: str = "",
           name: str = "split.yaml") -> Path:
    file = tmp / name
    file.write_text(f"name: split\nclock: wall\n{extra}hosts:\n  arm: {{endpoint: \"{endpoint}\", "
                    f"secret_file: {secret}}}\nnodes:{nodes}")
    return file


# --- the launch file -----------------------------------------------------------------------
def test_hosts_place_nodes_and_default_to_the_supervisor(tmp_path: Path) -> None:
    spec = launchfile.load(_split(tmp_path, "tcp/10.0.0.2:7448", _secret(tmp_path / "s")))
    assert [h.name for h in spec.hosts] == ["arm"]
    assert spec.hosts[0].endpoint == "tcp/10.0.0.2:7448" and spec.hosts[0].root_ca is None
    assert {n.name: n.host for n in spec.nodes} == {"sensor": "", "controller": "", "sink": "arm"}
    sink = spec.node("sink")
    assert launchfile.NodeSpec.from_json(sink.to_json()) == sink    # what travels to the agent


@pytest.mark.parametrize(("hosts", "node_host", "expected"), [
    ("{arm: {endpoint: 'tcp/h:1', secret_file: S}}", "leg",
     "nodes.sink.host: unknown host 'leg' for node 'sink' (hosts: arm)"),
    ("{arm: {endpoint: 'udp/h:1', secret_file: S}}", "arm",
     "hosts.arm.endpoint: must be tcp/HOST:PORT, tls/HOST:PORT or quic/HOST:PORT"),
    ("{arm: {endpoint: 'tls/h:1', secret_file: S}}", "arm", "hosts.arm.root_ca: tls needs root_ca"),
    ("{arm: {endpoint: 'tcp/h:1', secret_file: SHORT}}", "arm",
     "hosts.arm.secret_file: secret file"),
    ("{arm: {endpoint: 'tcp/h:1', secret_file: S}, leg: {endpoint: 'tcp/h:2', secret_file: "
     "OTHER}}", "arm", "hosts.leg.secret_file: every host of a run presents one secret"),
    ("{arm: {endpoint: 'tcp/h:1', secret_file: S, user: x}}", "arm", "hosts.arm"),
])
def test_bad_hosts_are_one_line_errors_naming_host_and_node(tmp_path: Path, hosts: str,
                                                             node_host: str, expected: str) -> None:
    files = {"S": _secret(tmp_path / "s"), "SHORT": _secret(tmp_path / "short", "short"),
             "OTHER": _secret(tmp_path / "other", SECRET + "x")}
    for key, path in files.items():
        hosts = hosts.replace(f": {key}}}", f": {path}}}").replace(f": {key},", f": {path},")
    text = (f"hosts: {hosts}\nnodes:\n  sink: {{class: 'inhand.runtime.demo:Sink', "
            f"host: {node_host}}}\n")
    with pytest.raises(UserError) as info:
        launchfile.load_text(text, str(tmp_path / "x.yaml"))
    assert expected in str(info.value) and "\n" not in str(info.value)


def test_a_lockstep_run_with_a_node_on_another_host_is_a_one_line_error(tmp_path: Path) -> None:
    file = _split(tmp_path, "tcp/10.0.0.2:7448", _secret(tmp_path / "s"))
    file.write_text(file.read_text().replace("clock: wall", "clock: lockstep"))
    with pytest.raises(UserError, match=r"split\.yaml:\d+: nodes\.sink\.host: node 'sink' on "
                       r"host 'arm': the lockstep clock runs every node on the supervisor's "
                       r"host; use clock: wall$"):
        launchfile.load(file)


def test_the_hub_has_one_ca_for_agents_and_bus_clients(tmp_path: Path) -> None:
    files = {n: tmp_path / n for n in ("hub.pem", "hub.key", "bus_ca.pem", "hosts_ca.pem")}
    for path in files.values():
        path.write_text("-----BEGIN CERTIFICATE-----\n")
        path.chmod(0o600)
    bus = (f"bus: {{listen: [tls/0.0.0.0:7447], secret_file: {_secret(tmp_path / 'b')}, tls: "
           f"{{certificate: {files['hub.pem']}, private_key: {files['hub.key']}, root_ca: "
           f"{files['bus_ca.pem']}}}}}\n")

    def hosts(ca: Path) -> str:
        return (f"hosts: {{arm: {{endpoint: 'tls/h:1', secret_file: {_secret(tmp_path / 's')}, "
                f"root_ca: {ca}}}}}\nnodes:\n  sink: {{class: 'inhand.runtime.demo:Sink', "
                "host: arm}\n")
    spec = launchfile.load_text(bus + hosts(files["bus_ca.pem"]), str(tmp_path / "x.yaml"))
    assert spec.hosts[0].root_ca == spec.bus.tls.root_ca
    with pytest.raises(UserError, match=r"hosts\.arm\.root_ca: the run's hub has one CA"):
        launchfile.load_text(bus + hosts(files["hosts_ca.pem"]), str(tmp_path / "x.yaml"))


def test_the_code_version_names_the_package_and_its_source() -> None:
    version = code_version()
    assert version == code_version()
    assert version.startswith("0.") and len(version.split("(")[1]) == 13


# --- two network namespaces ----------------------------------------------------------------
UNAVAILABLE = netns.unavailable()
needs_netns = pytest.mark.skipif(UNAVAILABLE is not None, reason=str(UNAVAILABLE))


class _Agent:
    """``inhand agent arm`` in namespace ``a``, its output collected."""

    def __init__(self, pair: netns.VethPair, secret: Path, port: int = PORT) -> None:
        self.endpoint = f"tcp/{pair.addr_a}:{port}"
        self.proc = subprocess.Popen(
            pair.run(pair.a, [*CLI, "agent", "arm", "--listen", self.endpoint, "--secret-file",
                              str(secret)]),
            stderr=subprocess.PIPE, text=True)
        self.lines: list[str] = []
        self._reader = threading.Thread(target=self._read, daemon=True)
        self._reader.start()
        deadline = time.monotonic() + 30
        try:
            while not any("ready" in line for line in self.lines):
                assert self.proc.poll() is None, "".join(self.lines)
                assert time.monotonic() < deadline, "the agent did not start"
                time.sleep(0.05)
        except BaseException:
            self.stop()
            raise

    def _read(self) -> None:
        for line in self.proc.stderr:
            self.lines.append(line)

    def text(self) -> str:
        return "".join(self.lines)

    def stop(self) -> None:
        self.proc.terminate()
        try:
            self.proc.wait(15)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            self.proc.wait()


@pytest.fixture(scope="module")
def two_hosts(tmp_path_factory: pytest.TempPathFactory) -> Iterator[tuple]:
    """Namespaces a (an agent ``arm``) and b (for supervisors), removed however it ends."""
    if UNAVAILABLE is not None:
        pytest.skip(UNAVAILABLE)
    tmp = tmp_path_factory.mktemp("hosts")
    secret = _secret(tmp / "hosts.secret")
    with netns.veth_pair() as pair:
        agent = _Agent(pair, secret)
        try:
            yield pair, agent, secret
        finally:
            agent.stop()


def _launch(pair: netns.VethPair, file: Path, cwd: Path, env: dict | None = None,
            timeout: float = 120) -> subprocess.CompletedProcess:
    return subprocess.run(pair.run(pair.b, [*CLI, "launch", str(file)]), capture_output=True,
                          text=True, timeout=timeout, cwd=cwd, env=env)


def _events(log: Path) -> list[tuple[str, str]]:
    _, recs, _ = LogReader(log).decode("events")
    return [(bytes(r["kind"]).rstrip(b"\0").decode(), bytes(r["text"]).rstrip(b"\0").decode())
            for r in recs]


@needs_netns
@pytest.mark.slow
def test_the_default_run_with_its_planner_on_another_host(two_hosts, tmp_path: Path) -> None:
    pair, agent, secret = two_hosts
    file = tmp_path / "split.yaml"
    file.write_text(f"extends: sim_rotate_sphere\nname: sim_rotate_sphere_split\nduration: 12\n"
                    f"hosts:\n  arm: {{endpoint: \"{agent.endpoint}\", secret_file: {secret}}}\n"
                    "nodes:\n  planner: {host: arm}\n")
    done = _launch(pair, file, tmp_path, timeout=300)
    assert done.returncode == 0, done.stderr[-3000:]
    summary = json.loads((tmp_path / "runs" / "sim_rotate_sphere-summary.json").read_text())
    assert summary["success"], summary
    assert "run sim_rotate_sphere_split" in agent.text() and "planner placed here" in agent.text()
    log = next((tmp_path / "runs").glob("sim_rotate_sphere_split-*.mcap"))
    events = _events(log)
    assert any(k == "clock" and "host arm: clock offset" in t for k, t in events)
    # the plan age at the tracker: each tick's time less the start (t0) of the newest plan
    # received by then (the recorder's receipt: the tracker's host); rates, overruns and ages
    # are printed, not asserted (timings belong to benchmarks)
    reader = LogReader(log)
    _, plans, _ = reader.decode("plan")
    channels = {c.topic: c for c in reader.channels.values() if c.view_of is None}
    ticks = channels["tracker/reference"].log_times.astype(np.int64)
    received = channels["plan"].publish_times.astype(np.int64)
    order = np.argsort(received)
    received, t0 = received[order], plans["t0"].astype(np.int64)[order]
    newest = np.searchsorted(received, ticks, side="right") - 1
    ages = (ticks[newest >= 0] - t0[newest[newest >= 0]]) * 1e-9
    assert len(ages) > 100 and np.all(ages > 0)
    nodes = summary["nodes"]
    print(f"split default run: time to success {summary['time_to_success']:.2f} s; plan age at "
          f"the tracker p50 {np.percentile(ages, 50) * 1e3:.1f} ms, p99 "
          f"{np.percentile(ages, 99) * 1e3:.1f} ms; "
          + "; ".join(f"{n} {nodes[n]['rate']:.2f} Hz, {nodes[n]['overruns']} overruns"
                      for n in ("sim", "planner", "tracker"))
          + f"; load {os.getloadavg()[0]:.1f}")


@needs_netns
@pytest.mark.slow
def test_a_cut_link_is_a_lost_host_and_both_sides_are_in_the_log(two_hosts,
                                                                  tmp_path: Path) -> None:
    pair, agent, secret = two_hosts
    nodes = DEMO_NODES + (f"  recorder: {{class: 'inhand.runtime.recorder:RecorderNode', "
                          f"rate: 2, params: {{dir: {tmp_path / 'runs'}}}}}\n")
    file = _split(tmp_path, agent.endpoint, secret, nodes, extra="duration: 30\n")
    sup = subprocess.Popen(pair.run(pair.b, [*CLI, "launch", str(file)]), cwd=tmp_path,
                           stderr=subprocess.PIPE, text=True)
    lines: list[str] = []
    reader = threading.Thread(target=lambda: lines.extend(sup.stderr), daemon=True)
    reader.start()
    try:
        deadline = time.monotonic() + 60
        while not any("sink 2" in line or "sink 3" in line for line in lines):  # "sink 29.9Hz"
            assert sup.poll() is None and time.monotonic() < deadline, "".join(lines)
            time.sleep(0.05)
        pair.link(False)
        time.sleep(1.5)
        pair.link(True)
        assert sup.wait(60) == 1
    finally:
        pair.link(True)                  # (again, if the test failed with the link down)
        if sup.poll() is None:           # a failed test leaves no supervisor behind
            sup.kill()
            sup.wait()
    reader.join(5)
    out = "".join(lines)
    assert "link_lost: host arm" in out and "crash: sink: link to host 'arm' lost" in out, out
    log = next((tmp_path / "runs").glob("split-*.mcap"))
    events = _events(log)
    kinds = [k for k, _ in events]
    assert kinds.index("link_lost") < kinds.index("stop") < kinds.index("link_back")
    agent_side = [t for k, t in events if k == "agent"]
    assert any("link to the supervisor lost" in t and "1 nodes run on" in t for t in agent_side)
    assert any("link to the supervisor back" in t for t in agent_side)
    latency = loginfo.summarize(LogReader(log))["cross_host_latency"]     # inhand info's
    assert latency["status/sink"]["host"] == "arm" and latency["status/sink"]["cross_host"]
    assert latency["joint_command"]["host"] == "" and not latency["joint_command"]["cross_host"]
    assert latency["status/sink"]["latency_p99_ms"] >= latency["status/sink"]["latency_p50_ms"]
    # the supervisor stops what it gave up once the link is back
    until(lambda: re.search(r"sink \(pid \d+\) exited with code", agent.text()) is not None)


def _one_line_exit_2(done: subprocess.CompletedProcess, *words: str) -> None:
    assert done.returncode == 2, done.stderr[-2000:]
    errors = [line for line in done.stderr.splitlines() if line.startswith("inhand: error:")]
    assert len(errors) == 1 and all(w in errors[0] for w in words), done.stderr
    assert "Traceback" not in done.stderr and "inhand: start:" not in done.stderr


@needs_netns
@pytest.mark.slow
def test_bad_hosts_at_start_are_one_line_errors_and_start_nothing(two_hosts,
                                                                   tmp_path: Path) -> None:
    pair, agent, secret = two_hosts
    before = agent.text().count("placed here")
    unreachable = _split(tmp_path, f"tcp/{pair.addr_a}:{PORT + 1}", secret, name="u.yaml")
    refused = _split(tmp_path, agent.endpoint, _secret(tmp_path / "other", SECRET + "x"),
                     name="r.yaml")
    # a driver plugin only the supervisor's host has (an entry point on its PYTHONPATH)
    plugin = tmp_path / "plugin"
    (plugin / "hostonly-0.dist-info").mkdir(parents=True)
    (plugin / "hostonly-0.dist-info" / "METADATA").write_text("Name: hostonly\nVersion: 0\n")
    (plugin / "hostonly-0.dist-info" / "entry_points.txt").write_text(
        "[inhand.drivers]\nhostonly = inhand.runtime.demo:Sink\n")
    nodes = DEMO_NODES.replace('class: "inhand.runtime.demo:Sink"', "driver: hostonly")
    env = os.environ | {"PYTHONPATH": str(plugin)}
    missing = _split(tmp_path, agent.endpoint, secret, nodes, name="p.yaml")
    with ThreadPoolExecutor(3) as pool:          # at once: each mostly waits for the agent
        runs = [pool.submit(_launch, pair, f, tmp_path, e)
                for f, e in ((unreachable, None), (refused, None), (missing, env))]
    _one_line_exit_2(runs[0].result(), "host 'arm'", "sink", "agent unreachable")
    _one_line_exit_2(runs[1].result(), "host 'arm'", "sink", "refused this run's credentials")
    _one_line_exit_2(runs[2].result(), "host 'arm'", "node 'sink'", "unknown driver 'hostonly'")
    assert agent.text().count("placed here") == before      # the agent started nothing
    assert agent.proc.poll() is None


ASK = """
import json, sys, zenoh
from inhand.runtime.agent import seal, unseal
endpoint, secret, key, steps = sys.argv[1:5]
conf = zenoh.Config()
conf.insert_json5("mode", '"client"')
conf.insert_json5("scouting/multicast/enabled", "false")
conf.insert_json5("connect/endpoints", json.dumps([endpoint]))
conf.insert_json5("transport/auth/usrpwd", json.dumps({"user": "remote", "password": secret}))
def ask(payload):
    for reply in session.get(key, payload=payload, timeout=5):
        if reply.ok is not None:
            data = reply.ok.payload.to_bytes()
            return unseal(secret, data) or dict(json.loads(data), sealed=False)
with zenoh.open(conf) as session:
    hello = ask(seal(secret, {"op": "hello", "nonce": "n0"}))
    replies, payload = [hello], None
    for seq, (how, request) in enumerate(json.loads(steps), 1):
        request = request | {"session": hello["session"], "seq": seq, "nonce": f"n{seq}"}
        if how != "again":
            payload = {"sealed": seal(secret, request), "other_secret": seal(secret + "x", request),
                       "unsealed": json.dumps(request)}[how]
        replies.append(ask(payload))
    print(json.dumps(replies))
"""


def _ask(pair: netns.VethPair, agent: _Agent, steps: list[tuple[str, dict]]) -> list[dict]:
    """As a supervisor would (in namespace b, with the hosts' secret): ``hello``, then each
    request of ``steps`` (``how``: sealed, other_secret, unsealed, or again: the previous
    payload once more); the agent's replies."""
    done = subprocess.run(pair.run(pair.b, [sys.executable, "-c", ASK, agent.endpoint, SECRET,
                                            rpc_key("arm"), json.dumps(steps)]),
                          capture_output=True, text=True, timeout=60)
    assert done.returncode == 0, done.stderr
    return json.loads(done.stdout)


def _prepare(version: str, run_id: str, nodes: list[str]) -> dict:
    return {"op": "prepare", "run_id": run_id, "version": version, "clock": "wall", "shm": True,
            "launch_text": "", "nodes": nodes}


@needs_netns
@pytest.mark.slow
def test_the_agent_refuses_another_code_version_and_requests_not_sealed_or_replayed(
        two_hosts) -> None:
    pair, agent, _ = two_hosts
    spawn = {"op": "spawn", "run_id": "r1", "name": "sink"}
    hello, prepare, again, other_secret, unsealed = _ask(pair, agent, [
        ("sealed", _prepare("0.0.0 (000000000000)", "r1", [])), ("again", {}),
        ("other_secret", spawn), ("unsealed", spawn)])
    assert hello["version"] == code_version() and hello["nonce"] == "n0"
    assert "version mismatch" in prepare["error"] and code_version() in prepare["error"]
    assert prepare["nonce"] == "n1"                              # the answer to this request
    assert "played again" in again["error"]                      # a request seen on the way
    for refused in (other_secret, unsealed):                     # e.g. a node of bus: joined
        assert refused["sealed"] is False and "not sealed with the hosts' secret" in \
            refused["error"]
    assert "run r1" not in agent.text()                          # nothing prepared


def _children(pid: int) -> list[int]:
    out = []
    for stat in Path("/proc").glob("[0-9]*/stat"):
        with contextlib.suppress(OSError, IndexError, ValueError):
            if int(stat.read_text().rsplit(")", 1)[1].split()[1]) == pid:
                out.append(int(stat.parent.name))
    return out


@needs_netns
@pytest.mark.slow
def test_an_agent_that_dies_takes_its_nodes_down(two_hosts, tmp_path: Path) -> None:
    pair, _, secret = two_hosts
    agent = _Agent(pair, secret, port=PORT + 2)      # an agent of its own, to be killed
    try:
        sink = launchfile.load(_split(tmp_path, agent.endpoint, secret)).node("sink")
        _, prepared, spawned = _ask(pair, agent, [
            ("sealed", _prepare(code_version(), "r2", [sink.to_json()])),
            ("sealed", {"op": "spawn", "run_id": "r2", "name": "sink"})])
        assert prepared["ok"] and _children(agent.proc.pid) == [spawned["pid"]]
        agent.proc.kill()
        until(lambda: not Path(f"/proc/{spawned['pid']}").exists(), 30)  # parent-death rule
    finally:
        agent.stop()


@needs_netns
@pytest.mark.slow
def test_the_agent_removes_what_a_node_that_died_on_its_own_left(two_hosts,
                                                                  tmp_path: Path) -> None:
    """A node killed mid-run (not stopped by the agent) leaves its segments and doorbells; the
    agent, whose directory outlives the run, removes them when it sees the exit (the
    supervisor, on another host, cannot)."""
    pair, agent, secret = two_hosts
    sink = launchfile.load(_split(tmp_path, agent.endpoint, secret)).node("sink")
    _, prepared, spawned = _ask(pair, agent, [
        ("sealed", _prepare(code_version(), "r3", [sink.to_json()])),
        ("sealed", {"op": "spawn", "run_id": "r3", "name": "sink"})])
    pid = spawned["pid"]
    try:
        assert prepared["ok"]
        environ = dict(item.split("=", 1) for item in
                       Path(f"/proc/{pid}/environ").read_text().split("\0") if "=" in item)
        run_dir = Path(environ["INHAND_RUN_DIR"])

        def left() -> tuple[list[Path], list[Path]]:
            return (list(run_dir.glob(f"{pid}x*")),
                    list(Path("/dev/shm").glob(f"inhand.r3.{pid}.*")))

        until(lambda: all(left()), 30)       # its doorbells (2 inputs) and its segments
        _ask(pair, agent, [("sealed", {"op": "signal", "run_id": "r3", "pid": pid,
                                       "signal": 9})])
        until(lambda: f"sink (pid {pid}) exited with code -9" in agent.text(), 30)
        assert left() == ([], [])
    finally:
        _ask(pair, agent, [("sealed", {"op": "end", "run_id": "r3"})])


@needs_netns
@pytest.mark.slow
def test_a_recorder_on_another_host_logs_the_clock_offsets(two_hosts, tmp_path: Path) -> None:
    """The clock events go out before any node runs; a recorder on the agent's host (network
    path, no ring to catch up from) gets them again once it ticks, so ``inhand info`` takes
    the offset out of the latency of what crosses to it."""
    pair, agent, secret = two_hosts
    log = tmp_path / "remote_recorder.mcap"
    nodes = DEMO_NODES.replace(", host: arm", "") + (
        '  recorder: {class: "inhand.runtime.recorder:RecorderNode", role: recorder, '
        f"host: arm, params: {{path: {log}}}}}\n")
    done = _launch(pair, _split(tmp_path, agent.endpoint, secret, nodes, "duration: 3\n"),
                   tmp_path)
    assert done.returncode == 0, done.stderr[-3000:]
    assert any(k == "clock" and t.startswith("host arm: clock offset") for k, t in _events(log))
    latency = loginfo.summarize(LogReader(log))["cross_host_latency"]
    assert latency["joint_state"]["host"] == "" and latency["joint_state"]["cross_host"]


def _agent_certificates(where: Path, address: str) -> tuple[Path, Path, Path]:
    """A CA and an agent certificate for the IP ``address`` (only) signed by it: (ca,
    certificate, key)."""
    def openssl(*args: str) -> None:
        subprocess.run(["openssl", *args], cwd=where, check=True, capture_output=True)

    ec = ("-newkey", "ec", "-pkeyopt", "ec_paramgen_curve:prime256v1", "-nodes")
    openssl("req", "-x509", *ec, "-keyout", "ca.key", "-out", "ca.pem", "-days", "2",
            "-subj", "/CN=inhand test CA")
    openssl("req", *ec, "-keyout", "agent.key", "-out", "agent.csr", "-subj", "/CN=arm")
    (where / "ext.cnf").write_text(f"subjectAltName=IP:{address}\nbasicConstraints=CA:FALSE\n"
                                   "keyUsage=digitalSignature\n"
                                   "extendedKeyUsage=serverAuth,clientAuth\n")
    openssl("x509", "-req", "-in", "agent.csr", "-CA", "ca.pem", "-CAkey", "ca.key",
            "-CAcreateserial", "-out", "agent.pem", "-days", "2", "-extfile", "ext.cnf")
    (where / "agent.key").chmod(0o600)
    return where / "ca.pem", where / "agent.pem", where / "agent.key"


@needs_netns
@pytest.mark.slow
@pytest.mark.parametrize("protocol", ["tls", "quic"])
def test_a_run_across_an_encrypted_link(two_hosts, tmp_path: Path, protocol: str) -> None:
    """An agent that listens on tls/ or quic/ with its certificate: the supervisor checks it
    against the launch file's root_ca, and the run crosses the link as over TCP (the remote
    actuator's heartbeats in the local log, with their latency by host)."""
    pair, _, secret = two_hosts
    ca, cert, key = _agent_certificates(tmp_path, pair.addr_a)
    endpoint = f"{protocol}/{pair.addr_a}:{PORT + 1}"
    agent = subprocess.Popen(
        pair.run(pair.a, [*CLI, "agent", "arm", "--listen", endpoint, "--secret-file",
                          str(secret), "--tls-certificate", str(cert), "--tls-key", str(key)]),
        stderr=subprocess.PIPE, text=True)
    lines: list[str] = []
    reader = threading.Thread(target=lambda: lines.extend(agent.stderr), daemon=True)
    reader.start()
    try:
        until(lambda: any("ready" in line for line in lines) or agent.poll() is not None)
        assert agent.poll() is None, "".join(lines)
        nodes = DEMO_NODES + (f"  recorder: {{class: 'inhand.runtime.recorder:RecorderNode', "
                              f"rate: 2, params: {{dir: {tmp_path / 'runs'}}}}}\n")
        file = tmp_path / "split.yaml"
        file.write_text(f"name: split\nclock: wall\nduration: 3\nhosts:\n  arm: {{endpoint: "
                        f"\"{endpoint}\", secret_file: {secret}, root_ca: {ca}}}\nnodes:{nodes}")
        done = _launch(pair, file, tmp_path)
        assert done.returncode == 0, done.stderr[-3000:] + "".join(lines)[-2000:]
        # a CA that did not sign the agent's certificate: refused, nothing started
        other = tmp_path / "other"
        other.mkdir()
        wrong_ca, _, _ = _agent_certificates(other, pair.addr_a)
        file.write_text(file.read_text().replace(str(ca), str(wrong_ca)))
        refused = _launch(pair, file, tmp_path)
    finally:
        agent.terminate()
        agent.wait(15)
    reader.join(5)
    assert ": sink placed here" in "".join(lines)
    log = next((tmp_path / "runs").glob("split-*.mcap"))
    latency = loginfo.summarize(LogReader(log))["cross_host_latency"]
    assert latency["status/sink"]["host"] == "arm" and latency["status/sink"]["cross_host"]
    _one_line_exit_2(refused, "arm")

