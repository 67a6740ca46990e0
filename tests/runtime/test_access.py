"""Who may join a run (docs/security.md): the private run directory and its secret (and who
removes the directory), segments that are not the reader's own, the launch file's ``bus:``
section, and a real TLS session with a node process joining from "another host" (here: over
tls/localhost).

Another user against a whole run: test_intruder.py.
"""

from __future__ import annotations

import contextlib
import json
import os
import shutil
import signal
import stat
import subprocess
import sys
import tempfile
import threading
import time
import uuid
from pathlib import Path

import numpy as np
import pytest
from nodectx import node_context
from waiting import until

from inhand.core import messages as m
from inhand.core.errors import UserError
from inhand.runtime import launchfile, shm
from inhand.runtime.access import (
    ENV_DIR,
    ENV_SECRET,
    BusAccess,
    RemoteAccess,
    TlsFiles,
)
from inhand.runtime.bus import Bus, free_endpoint
from inhand.runtime.launchfile import NodeSpec
from inhand.runtime.node import LoopConfig, Node, NodeRunner

JS = m.joint_state(4)
WAIT = 10.0            # s: generous upper bound, never a timing assertion
SECRET = "a-secret-of-the-remote-nodes-0123456789"
NOBODY = 65534
HERE = Path(__file__).parent


def _run_id() -> str:
    return "a" + uuid.uuid4().hex[:10]


def _private(path: Path, text: str) -> Path:
    path.write_text(text)
    path.chmod(0o600)
    return path


def _mode(path: Path | str) -> int:
    return stat.S_IMODE(os.lstat(path).st_mode)


def _until(cond, what: str, timeout: float = WAIT) -> None:
    deadline = time.monotonic() + timeout
    while not cond():
        assert time.monotonic() < deadline, f"timed out waiting for {what}"
        time.sleep(0.05)


def _gone(pid: int) -> bool:
    """The process has exited (a zombie whose parent has not reaped it counts)."""
    try:
        return Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0] == "Z"
    except OSError:
        return True


def _python(code: str, env: dict[str, str] | None = None, uid: int | None = None) -> str:
    """Run ``code`` in a new interpreter (as ``uid`` when this is root: it becomes that user
    after its imports, which are the lines before the first blank line); its stdout."""
    imports, _, rest = code.partition("\n\n")
    drop = (f"os.setgroups([]); os.setgid({uid}); os.setuid({uid})\n"
            if uid is not None and os.geteuid() == 0 else "")
    result = subprocess.run([sys.executable, "-c", f"import os\n{imports}\n{drop}{rest}"],
                            capture_output=True, text=True, timeout=60, env=env)
    assert result.returncode == 0, result.stderr
    return result.stdout


def _receive(pub, sub, value: float) -> np.ndarray:
    """Publish ``value`` until the subscriber has a record (discovery takes a moment)."""
    deadline = time.monotonic() + WAIT
    while time.monotonic() < deadline:
        pub.loan()["q"] = value
        pub.publish()
        if sub.wait(0.05):
            rec = sub.latest()
            if rec is not None:
                return rec
    raise AssertionError("no record arrived")


def test_a_run_directory_is_private_holds_the_secret_and_goes_away() -> None:
    access, other = BusAccess.create(), BusAccess.create()
    try:
        for a in (access, other):
            st = os.lstat(a.dir)
            assert stat.S_ISDIR(st.st_mode) and st.st_uid == os.geteuid()
            assert _mode(a.dir) == 0o700 and _mode(a.dir / "users") == 0o600
        assert access.secret != other.secret and access.dir != other.dir
        assert len(access.secret) >= 32
        assert (access.dir / "users").read_text() == f"inhand:{access.secret}\n"
        assert (access.dir / "pid").read_text() == f"{os.getpid()}\n"
        assert _mode(access.dir / "pid") == 0o600
        env = access.environ()
        assert env == {ENV_DIR: str(access.dir), ENV_SECRET: access.secret}
        joined = BusAccess.from_environ(env)
        assert (joined.dir, joined.secret) == (access.dir, access.secret)
        assert joined.bell_path("12x3") == str(access.dir / "12x3")
        assert access.endpoint == f"unixsock-stream/{access.dir}/router.sock"
        joined.remove()                      # only the run's own access removes it
        assert access.dir.is_dir()
    finally:
        access.remove()
        other.remove()
    assert not access.dir.exists() and not other.dir.exists()
    assert BusAccess.from_environ({}) is None


def test_a_node_refuses_a_run_directory_that_is_not_private(tmp_path: Path) -> None:
    loose = tmp_path / "loose"
    loose.mkdir()
    loose.chmod(0o755)
    with pytest.raises(UserError, match=r"not private to you .* mode 755"):
        BusAccess.from_environ({ENV_DIR: str(loose), ENV_SECRET: "x" * 32})
    loose.chmod(0o700)
    (tmp_path / "link").symlink_to(loose)
    with pytest.raises(UserError, match="is not a directory"):
        BusAccess.from_environ({ENV_DIR: str(tmp_path / "link"), ENV_SECRET: "x" * 32})
    with pytest.raises(UserError, match=ENV_SECRET):
        BusAccess.from_environ({ENV_DIR: str(loose)})
    with pytest.raises(UserError, match="No such file"):
        BusAccess.from_environ({ENV_DIR: str(tmp_path / "gone"), ENV_SECRET: "x" * 32})


def test_a_new_run_sweeps_the_directories_of_dead_supervisors_only() -> None:
    # a supervisor killed before any node could remove its directory (SIGKILL, OOM)
    dead = subprocess.Popen([sys.executable, "-c", "import os\n"
                             "from inhand.runtime.access import BusAccess\n"
                             "print(BusAccess.create().dir, flush=True)\n"
                             "os.kill(os.getpid(), 9)"], stdout=subprocess.PIPE, text=True)
    left = Path(dead.stdout.readline().strip())
    assert dead.wait(60) == -signal.SIGKILL and (left / "users").exists()
    dead.stdout.close()
    base = left.parent
    # what the sweep must leave: a directory being created (no pid yet), another name
    unmarked = Path(tempfile.mkdtemp(prefix="inhand-", dir=base))
    other = base / f"inhand-kept-{uuid.uuid4().hex[:6]}"
    other.mkdir(0o700)
    for d in (other, left):
        (d / "pid").write_text(f"{dead.pid}\n")
    alive = BusAccess.create()
    try:
        swept = BusAccess.create()
        swept.remove()
        assert not left.exists()
        assert unmarked.is_dir() and other.is_dir() and alive.dir.is_dir()
    finally:
        alive.remove()
        for d in (unmarked, other, left):
            shutil.rmtree(d, ignore_errors=True)


def test_an_orphaned_node_removes_its_own_supervisors_run_directory_only(
        tmp_path: Path) -> None:
    access = BusAccess.create()
    try:
        joined = BusAccess.from_environ(access.environ())
        joined.remove_orphaned(os.getpid() + 1)          # another supervisor's
        assert access.dir.is_dir()
        joined.remove_orphaned(os.getpid())
        assert not access.dir.exists()
    finally:
        access.remove()
    # INHAND_RUN_DIR naming a private directory that is not a run's (~/.ssh, say), even one
    # that holds our pid; or one named like a run's without the pid file
    for name, files in (("ssh", {"pid": f"{os.getpid()}\n", "id_ed25519": "key"}),
                        ("inhand-abcdefgh", {"id_ed25519": "key"})):
        private = tmp_path / name
        private.mkdir(0o700)
        for file, text in files.items():
            _private(private / file, text)
        BusAccess.from_environ({ENV_DIR: str(private), ENV_SECRET: "x" * 32}).remove_orphaned(
            os.getpid())
        assert sorted(p.name for p in private.iterdir()) == sorted(files)


def test_a_run_directory_that_cannot_be_made_is_a_one_line_error() -> None:
    xdg = Path(tempfile.mkdtemp(dir="/tmp"))            # reachable by the user we become
    try:
        xdg.chmod(0o500)                                 # private, but no one may write in it
        if os.geteuid() == 0:                            # root writes anywhere: be its owner
            os.chown(xdg, NOBODY, NOBODY)
        out = _python("from inhand.core.errors import UserError\n"
                      "from inhand.runtime.access import BusAccess\n\n"
                      "try:\n    BusAccess.create()\nexcept UserError as exc:\n"
                      "    print(exc)\n", env=os.environ | {"XDG_RUNTIME_DIR": str(xdg)},
                      uid=NOBODY)
    finally:
        shutil.rmtree(xdg)
    assert out == f"cannot create a run directory in {str(xdg)!r}: Permission denied\n"


def test_only_sessions_with_the_run_secret_join_the_hub() -> None:
    run, access = _run_id(), BusAccess.create()
    hub = Bus(run, listen=access.endpoint, access=access)
    try:
        # zenoh read the dictionary when the hub opened: the secrets are off the disk, and
        # the hub still tells right from wrong
        assert not (access.dir / "users").exists() and (access.dir / "router.sock").exists()
        for wrong in (BusAccess(access.dir), BusAccess(access.dir, secret="not-the-secret"),
                      BusAccess(access.dir, secret=access.secret, user="remote")):
            with pytest.raises(UserError, match="cannot open the bus"):
                Bus(run, connect=access.endpoint, access=wrong)
        node = Bus(run, connect=access.endpoint, access=BusAccess.from_environ(
            access.environ()))
        try:
            sub = hub.subscriber("joint_state", JS)
            pub = node.publisher("joint_state", JS)
            assert _receive(pub, sub, 1.5)["q"][0] == 1.5
            # the doorbells are 0600 files of ours in the run directory
            bell = Path(sub.bell.path)
            assert bell.parent == access.dir and stat.S_ISREG(os.lstat(bell).st_mode)
            assert _mode(bell) == 0o600 and bell.stat().st_uid == os.geteuid()
        finally:
            node.close()
    finally:
        hub.close()
        access.remove()
    assert not bell.exists()


@pytest.mark.slow
def test_the_programs_a_node_starts_do_not_inherit_the_bus_secret(tmp_path: Path) -> None:
    run, access = _run_id(), BusAccess.create()
    hub = Bus(run, listen=access.endpoint, access=access)
    out = tmp_path / "env.json"
    spec = NodeSpec(name="child", target="childenv:ChildEnv", kind="class", period=0.1,
                    budget=0.1, params={"out": str(out)})
    path = os.pathsep.join(p for p in (str(HERE), os.environ.get("PYTHONPATH")) if p)
    node = subprocess.Popen([sys.executable, "-m", "inhand.runtime.host", "--run-id", run,
                             "--connect", access.endpoint, "--spec", spec.to_json()],
                            env=os.environ | access.environ() | {"PYTHONPATH": path},
                            stderr=subprocess.PIPE, text=True)
    try:
        _until(lambda: out.exists() or node.poll() is not None, "the node's program")
        assert out.exists(), node.communicate(timeout=WAIT)[1]
        names = json.loads(out.read_text())
        assert ENV_DIR in names and "PYTHONPATH" in names and ENV_SECRET not in names
        # the node's own initial environment still holds it (docs/security.md: readable by
        # the same user and root only)
        assert access.secret.encode() in Path(f"/proc/{node.pid}/environ").read_bytes()
    finally:
        node.terminate()
        try:
            node.communicate(timeout=WAIT)
        except subprocess.TimeoutExpired:
            node.kill()
            node.communicate()
        hub.close()
        access.remove()


def test_a_publisher_ignores_subscriber_names_that_are_no_doorbell_names() -> None:
    run = _run_id()
    hub = Bus(run, listen=free_endpoint())
    node = Bus(run, connect=hub.listen)
    try:
        pub = hub.publisher("joint_state", JS)
        # announced before the real subscriber by the same session, so they arrive first
        bad = [node.session.liveliness().declare_token(
            f"inhand/{run}/@sub/{hub.host}/{name}/joint_state")
            for name in ("..", "evil", "1x2x3", "12x")]
        sub = node.subscriber("joint_state", JS)
        _until(lambda: (hub.host, sub.name) in pub._subs, "the publisher to know the subscriber")
        assert set(pub._subs) == {(hub.host, sub.name)} and pub.subscribers == 1
        assert [b.path for b in pub._peers] == [sub.bell.path]   # the doorbell it rings
        assert pub.rejected == 4                         # each counted as bad bus input
        for token in bad:
            token.undeclare()
    finally:
        node.close()
        hub.close()


def test_a_writer_leaves_another_users_file_of_its_segment_name_alone() -> None:
    if os.geteuid() != 0:
        pytest.skip("giving a file to another user needs root")
    run = _run_id()
    theirs = shm.SHM_DIR / shm.segment_name(run, os.getpid(), 1)
    theirs.write_bytes(b"theirs")
    os.chown(theirs, NOBODY, NOBODY)
    try:
        with pytest.raises(FileExistsError):        # (its publisher: the network path)
            shm.WriterSegment(theirs.name, JS.itemsize, 4)
        assert theirs.read_bytes() == b"theirs" and theirs.stat().st_uid == NOBODY
        os.chown(theirs, os.geteuid(), os.getegid())   # ours, left by a dead process: replaced
        seg = shm.WriterSegment(theirs.name, JS.itemsize, 4)
        assert _mode(seg.path) == 0o600 and seg.path.stat().st_size > len(b"theirs")
        seg.close()
    finally:
        theirs.unlink(missing_ok=True)


def _forge(run: str, victim: str, how: str) -> Path | None:
    """Replace the victim segment's file by a forgery holding q = 99 at a high seq; returns an
    extra file to remove (the symlink's target)."""
    path = shm.SHM_DIR / victim
    path.unlink()                                  # the writer keeps its own mapping
    if how == "fifo":
        os.mkfifo(path, 0o600)
        return None
    fake = shm.WriterSegment(shm.segment_name(run, 1, 1), JS.itemsize, 4)
    slot = fake.acquire()
    fake.view(slot, JS.dtype)["q"] = 99.0
    fake.commit(slot, 1 << 40, 0)
    target = fake.path
    if how == "symlink":
        path.symlink_to(target)
        return target
    os.rename(target, path)
    if how == "mode 0644":
        path.chmod(0o644)
    else:                                          # another owner, mode 0600
        os.chown(path, 65534, 65534)
    return None


@pytest.mark.parametrize("how", ["mode 0644", "another owner", "symlink", "fifo"])
def test_a_forged_segment_is_refused_counted_and_the_records_still_arrive(how: str) -> None:
    if how == "another owner" and os.geteuid() != 0:
        pytest.skip("giving a file to another user needs root")
    run = _run_id()
    hub = Bus(run, listen=free_endpoint())
    extra = None
    try:
        pub = hub.publisher("joint_state", JS)
        (victim,) = sorted(p.name for p in shm.SHM_DIR.glob(f"inhand.{run}.*"))
        extra = _forge(run, victim, how)
        node = Bus(run, connect=hub.listen)
        try:
            sub = node.subscriber("joint_state", JS)
            second = node.subscriber("joint_state", JS, queue=10)   # the same process
            assert pub.wait_for_subscribers(2, WAIT)
            rec = _receive(pub, sub, 2.5)
            for _ in range(20):                    # and keeps arriving, never the forgery
                rec = _receive(pub, sub, float(pub.seq))
                assert rec["q"][0] == rec["header"]["seq"] - 1
            assert sub.segments == {} and victim in sub.unservable   # over the network
            until(lambda: (second.take(), second.forged)[1] == 1)
            # each subscriber refused it once, the process counts it once
            assert (sub.forged, node.forged, node.rejected) == (1, 1, 1)
            # a node on that bus reports it in its heartbeat's count of bad bus input
            ctx = node_context(node, Node, "watcher")
            runner = NodeRunner(Node(ctx), ctx, LoopConfig(period=0.1, budget=0.1),
                                threading.Event())
            beats = hub.subscriber("status/watcher", m.status())
            assert runner.status_pub.wait_for_subscribers(1, WAIT)
            runner.heartbeat()
            assert beats.wait(WAIT) and int(beats.latest()["bus_rejected"]) == 1
            assert int(beats.latest()["rejected"]) == 0        # the node's own inputs: none
        finally:
            node.close()
    finally:
        hub.close()
        for p in (shm.SHM_DIR / victim, extra):
            if p is not None:
                p.unlink(missing_ok=True)
        shm.remove_segments(run)


def test_a_writer_makes_its_segment_0600_whatever_the_umask() -> None:
    run, old = _run_id(), os.umask(0o277)
    try:
        seg = shm.WriterSegment(shm.segment_name(run, os.getpid(), 1), JS.itemsize, 4)
    finally:
        os.umask(old)
    try:
        assert _mode(seg.path) == 0o600
        shm.ReaderSegment(seg.name).close()        # and a reader accepts it
    finally:
        seg.close()


def test_remove_segments_leaves_files_of_other_users_alone() -> None:
    if os.geteuid() != 0:
        pytest.skip("giving a file to another user needs root")
    run = _run_id()
    theirs = shm.SHM_DIR / shm.segment_name(run, 7, 1)
    ours = shm.WriterSegment(shm.segment_name(run, 8, 1), JS.itemsize, 4)
    theirs.write_bytes(b"x")
    os.chown(theirs, 65534, 65534)
    try:
        assert shm.remove_segments(run) == [ours.name]
        assert theirs.exists()
    finally:
        theirs.unlink()
        ours.close()


BUS = """\
name: t
bus:
  listen: [tls/0.0.0.0:7447, "quic/[::1]:7448"]
  tls: {certificate: hub.pem, private_key: hub.key}
  secret_file: bus.secret
nodes:
  sensor: {class: inhand.runtime.demo:Sensor}
"""


@pytest.fixture
def bus_files(tmp_path: Path) -> Path:
    (tmp_path / "hub.pem").write_text("certificate")
    _private(tmp_path / "hub.key", "key")
    _private(tmp_path / "bus.secret", SECRET + "\n")
    return tmp_path.resolve()          # as the paths of the section come back: absolute


def test_a_launch_files_bus_section_gives_the_hub_its_tls_endpoints(bus_files: Path) -> None:
    path = bus_files / "t.yaml"
    path.write_text(BUS)
    spec = launchfile.load(path)
    assert spec.bus == RemoteAccess(
        listen=("tls/0.0.0.0:7447", "quic/[::1]:7448"), secret_file=bus_files / "bus.secret",
        tls=TlsFiles(bus_files / "hub.pem", bus_files / "hub.key"))
    assert launchfile.load_text(BUS.split("bus:")[0] + BUS.split("bus.secret\n")[1]).bus is None
    access = BusAccess.create(spec.bus)
    try:
        assert access.listen == spec.bus.listen
        assert access.tls == {"listen_certificate": str(bus_files / "hub.pem"),
                              "listen_private_key": str(bus_files / "hub.key")}
        assert (access.dir / "users").read_text() == \
            f"inhand:{access.secret}\nremote:{SECRET}\n"
    finally:
        access.remove()
    with_ca = TlsFiles(Path("c"), Path("k"), Path("ca")).listen_config()
    assert with_ca["root_ca_certificate"] == "ca" and with_ca["enable_mtls"] is True


def test_bus_paths_are_relative_to_the_file_that_names_them(bus_files: Path,
                                                            monkeypatch: pytest.MonkeyPatch
                                                            ) -> None:
    base = bus_files / "base"
    base.mkdir()
    for name in ("hub.pem", "hub.key", "bus.secret"):
        os.rename(bus_files / name, base / name)
    (base / "b.yaml").write_text(BUS)
    _private(bus_files / "own.secret", SECRET)
    top = "extends: base/b.yaml\nname: top\n"
    (bus_files / "t.yaml").write_text(top)
    monkeypatch.chdir(bus_files)                      # a relative launch file path
    assert launchfile.load("t.yaml").bus == RemoteAccess(
        listen=("tls/0.0.0.0:7447", "quic/[::1]:7448"), secret_file=base / "bus.secret",
        tls=TlsFiles(base / "hub.pem", base / "hub.key"))
    (bus_files / "t.yaml").write_text(top + "bus: {secret_file: own.secret}\n")
    spec = launchfile.load("t.yaml")                  # the file's own value: next to it
    assert spec.bus.secret_file == bus_files / "own.secret"
    assert spec.bus.tls.certificate == base / "hub.pem"


@pytest.mark.parametrize(("change", "expected"), [
    (("tls/0.0.0.0:7447", "tcp/0.0.0.0:7447"),
     "t.yaml:3: bus.listen.0: must be tls/HOST:PORT or quic/HOST:PORT (other hosts reach the "
     "run only encrypted), got 'tcp/0.0.0.0:7447'"),
    (("tls/0.0.0.0:7447", "tls/0.0.0.0:99999"), "bus.listen.0: must be tls/HOST:PORT"),
    (('[tls/0.0.0.0:7447, "quic/[::1]:7448"]', "[]"), "t.yaml:3: bus.listen: must be a "
     "non-empty list"),
    (("private_key: hub.key", "key: hub.key"), "bus.tls.key: unknown field; valid: "
     "certificate, private_key, root_ca"),
    (("{certificate: hub.pem, private_key: hub.key}", "{certificate: hub.pem}"),
     "t.yaml:4: bus.tls: needs private_key"),
    (("hub.pem", "nowhere.pem"), "bus.tls.certificate: no file"),
    (("secret_file: bus.secret", "secret: bus.secret"), "bus.secret: unknown field"),
    (("hub.pem", "~nosuchuser-of-inhand/hub.pem"), "t.yaml:4: bus.tls.certificate: cannot "
     "expand '~nosuchuser-of-inhand/hub.pem': no such user or home directory"),
])
def test_a_bad_bus_section_names_the_file_line_and_field(bus_files: Path, change: tuple,
                                                         expected: str) -> None:
    path = bus_files / "t.yaml"
    path.write_text(BUS.replace(*change))
    with pytest.raises(UserError) as info:
        launchfile.load(path)
    assert expected in str(info.value) and "\n" not in str(info.value)


@pytest.mark.parametrize(("file", "mode", "text", "expected"), [
    ("hub.key", 0o644, "key", "bus.tls.private_key: TLS private key .* must be yours and "
     "private \\(chmod 600\\), is owner uid \\d+, mode 644"),
    ("bus.secret", 0o640, SECRET, "bus.secret_file: .* mode 640"),
    ("bus.secret", 0o600, "x" * 31, "bus.secret_file: .* at least 32 printable characters "
     "without blanks or ':' \\(make one with: openssl rand -base64 32\\)"),
    ("bus.secret", 0o600, "with:colon-" + "0" * 32, "without blanks or ':'"),
    ("bus.secret", 0o600, b"\xff" * 40, "bus.secret_file: .* is not UTF-8 text"),
    ("bus.secret", 0o600, "symlink", "bus.secret_file: .* is a symlink"),
])
def test_private_files_of_the_bus_section_must_be_private(bus_files: Path, file: str,
                                                          mode: int, text: str | bytes,
                                                          expected: str) -> None:
    if text == "symlink":                         # to a private file: still refused
        os.rename(bus_files / file, bus_files / "target")
        (bus_files / file).symlink_to(bus_files / "target")
    else:
        (bus_files / file).write_bytes(text if isinstance(text, bytes) else text.encode())
        (bus_files / file).chmod(mode)
    path = bus_files / "t.yaml"
    path.write_text(BUS)
    with pytest.raises(UserError, match=expected):
        launchfile.load(path)


def _openssl(*args: str, cwd: Path) -> None:
    subprocess.run(["openssl", *args], cwd=cwd, check=True, capture_output=True)


def _certificates(where: Path) -> tuple[Path, Path, Path]:
    """A CA and the hub's certificate for the name localhost (only) signed by it: (ca,
    certificate, key)."""
    ec = ("-newkey", "ec", "-pkeyopt", "ec_paramgen_curve:prime256v1", "-nodes")
    _openssl("req", "-x509", *ec, "-keyout", "ca.key", "-out", "ca.pem", "-days", "2",
             "-subj", "/CN=inhand test CA", cwd=where)
    _openssl("req", *ec, "-keyout", "hub.key", "-out", "hub.csr", "-subj", "/CN=localhost",
             cwd=where)
    (where / "ext.cnf").write_text("subjectAltName=DNS:localhost\n"
                                   "basicConstraints=CA:FALSE\nkeyUsage=digitalSignature\n"
                                   "extendedKeyUsage=serverAuth,clientAuth\n")
    _openssl("x509", "-req", "-in", "hub.csr", "-CA", "ca.pem", "-CAkey", "ca.key",
             "-CAcreateserial", "-out", "hub.pem", "-days", "2", "-extfile", "ext.cnf",
             cwd=where)
    (where / "hub.key").chmod(0o600)
    return where / "ca.pem", where / "hub.pem", where / "hub.key"


def test_a_remote_node_sends_its_secret_over_an_encrypted_link_only(tmp_path: Path) -> None:
    secret, ca = _private(tmp_path / "bus.secret", SECRET), tmp_path / "ca.pem"
    ca.write_text("a CA")
    for plain in ("tcp/hub.example:7447", "udp/hub.example:7447", "unixsock-stream/x", None):
        with pytest.raises(UserError, match=r"joins a tls/HOST:PORT or quic/HOST:PORT endpoint "
                           r"only \(its secret never goes unencrypted\), got "):
            BusAccess.remote_client("r", plain, secret, ca)
    access = BusAccess.remote_client("r", "tls/hub.example:7447", secret, ca)
    assert access.remote and access.secret == SECRET
    assert access.tls == {"root_ca_certificate": str(ca), "verify_name_on_connect": True}
    # the node host says so in one line, before it opens anything
    spec = NodeSpec(name="sensor", target="inhand.runtime.demo:Sensor", kind="class",
                    period=0.02, budget=0.02)
    result = subprocess.run([sys.executable, "-m", "inhand.runtime.host", "--run-id", "r",
                             "--connect", "tcp/127.0.0.1:7447", "--spec", spec.to_json(),
                             "--secret-file", str(secret), "--tls-root-ca", str(ca)],
                            capture_output=True, text=True, timeout=60)
    assert result.returncode == 2 and result.stderr.count("\n") == 1
    assert result.stderr.startswith("[sensor] error: a node on another host joins a "
                                    "tls/HOST:PORT or quic/HOST:PORT endpoint only")


def _tls_hub(run: str, cert: Path, key: Path, secret: Path) -> tuple[BusAccess, Bus, int]:
    """A run's hub that also listens on tls/localhost:PORT, and the port: one that was free a
    moment ago may be taken before the hub binds it, then another (a few tries)."""
    tries = 5
    for attempt in range(tries):
        port = int(free_endpoint().rsplit(":", 1)[1])
        access = BusAccess.create(RemoteAccess((f"tls/localhost:{port}",),
                                               TlsFiles(cert, key), secret))
        try:
            hub = Bus(run, listen=[access.endpoint, *access.listen], access=access, shm=False)
        except UserError:
            access.remove()
            if attempt == tries - 1:
                raise
            continue
        return access, hub, port
    raise AssertionError("no tries")


def _records(sub, n: int, pid: int, log: Path) -> list:
    """At least ``n`` records from ``sub`` while process ``pid`` lives (its stderr: ``log``)."""
    deadline, got = time.monotonic() + 60.0, []
    while len(got) < n and time.monotonic() < deadline and not _gone(pid):
        sub.wait(0.2)
        got += sub.take()
    assert len(got) >= n, f"{len(got)} records; the node " + (
        f"exited: {log.read_text()!r}" if _gone(pid) else "runs")
    return got


def _stop(pid: int) -> None:
    """SIGTERM, then SIGKILL if it is still there after WAIT seconds; raises nothing."""
    for sig in (signal.SIGTERM, signal.SIGKILL):
        with contextlib.suppress(ProcessLookupError):
            os.kill(pid, sig)
        deadline = time.monotonic() + WAIT
        while not _gone(pid) and time.monotonic() < deadline:
            time.sleep(0.05)
        if _gone(pid):
            return


@pytest.mark.slow
def test_a_node_on_another_host_joins_over_tls_with_the_secret(tmp_path: Path) -> None:
    if shutil.which("openssl") is None:
        pytest.skip("openssl is not installed: no certificates for a TLS session")
    ca, cert, key = _certificates(tmp_path)
    secret = _private(tmp_path / "bus.secret", SECRET)
    run = _run_id()
    access, hub, port = _tls_hub(run, cert, key, secret)
    remote = f"tls/localhost:{port}"
    shell = pid = None
    try:
        wrong = _private(tmp_path / "wrong.secret", SECRET[::-1])
        for refused, endpoint in (
                (BusAccess.remote_client(run, remote, wrong, ca), remote),   # another secret
                (BusAccess.remote_client(run, remote, secret, cert), remote),   # unknown CA
                (BusAccess.remote_client(run, f"tls/127.0.0.1:{port}", secret, ca),   # not the
                 f"tls/127.0.0.1:{port}"),                   # name the certificate gives
                (BusAccess(access.dir, prefix="x.", secret=SECRET, user="remote"),
                 f"tcp/127.0.0.1:{port}")):                  # no TLS
            with pytest.raises(UserError, match="cannot open the bus"):
                Bus(run, connect=endpoint, access=refused, shm=False)
        states = hub.subscriber("joint_state", m.joint_state(16), queue=10)
        spec = NodeSpec(name="sensor", target="inhand.runtime.demo:Sensor", kind="class",
                        period=0.02, budget=0.02, params={"n_joints": 16, "amplitude": 0.5,
                                                          "frequency": 0.5})
        # started from a shell that then exits, as on the other host: the node runs on
        log = tmp_path / "node.err"
        env = {k: v for k, v in os.environ.items() if k not in (ENV_DIR, ENV_SECRET)}
        shell = subprocess.Popen(
            ["sh", "-c", '"$@" </dev/null >/dev/null 2>"$NODE_LOG" & echo $!; read -r _', "sh",
             sys.executable, "-P", "-m", "inhand.runtime.host", "--run-id", run,
             "--connect", remote, "--no-shm", "--spec", spec.to_json(),
             "--secret-file", str(secret), "--tls-root-ca", str(ca)],
            env=env | {"NODE_LOG": str(log)},
            stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True)
        pid = int(shell.stdout.readline())
        got = _records(states, 5, pid, log)
        shell.stdin.close()
        shell.wait(WAIT)
        states.take()
        got += _records(states, 5, pid, log)
        assert all(np.all(np.abs(r["q"]) <= 0.5) for r in got)
    finally:
        if pid is not None:
            _stop(pid)
        if shell is not None:
            shell.kill()
            shell.wait()
            shell.stdout.close()
        hub.close()
        access.remove()


def test_the_doorbells_a_killed_process_left_are_removed() -> None:
    """A process killed before it closed its bus leaves its doorbells: the user directory's
    next user sweeps those of dead processes (<run_id>.<pid>x<n>), an agent's directory, which
    outlives its runs, removes those of each node it stopped (<pid>x<n>); others stay."""
    from inhand.runtime import doorbell

    dead = subprocess.run([sys.executable, "-c", "import os; print(os.getpid())"],
                          capture_output=True, text=True, check=True)
    gone, alive = int(dead.stdout), os.getpid()
    run = "t" + uuid.uuid4().hex[:10]
    user = BusAccess.user(run)
    agent = BusAccess.create()
    try:
        bells = {(where, pid): doorbell.Doorbell.create(where.bell_path(f"{pid}x{n}"))
                 for where in (user, agent) for pid in (gone, alive) for n in (1, 2)}
        BusAccess.user(run)                         # sweeps the user directory
        agent.remove_bells(gone)
        for (_, pid), bell in bells.items():
            assert os.path.exists(bell.path) == (pid == alive), bell.path
        for bell in bells.values():
            bell.close()
    finally:
        agent.remove()
