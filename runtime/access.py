"""Who may join a run: its private directory, the bus secret, and TLS for other hosts.

The user who starts a run is trusted; every other local user is not (docs/security.md). A
supervised run (:meth:`BusAccess.create`) owns a directory made with ``mkdtemp`` semantics
(an exclusive ``mkdir`` of a random name, mode 0700, under ``$XDG_RUNTIME_DIR`` or ``/tmp``)
that holds

* ``router.sock``: the hub's zenoh endpoint (``unixsock-stream/<dir>/router.sock``), which no
  other user can connect to (the directory's mode), and
* ``users`` (mode 0600): zenoh's user/password dictionary; every session of the run presents
  user ``inhand`` with a per-run random secret (zenoh's ``transport/auth/usrpwd``), so a
  process that reaches the socket without being of the run is still refused. zenoh reads it
  once, when the hub opens (:meth:`BusAccess.dictionary_read` then deletes it),
* ``pid``: the supervisor's pid, which marks the directory as a run's (a node removes only a
  directory that names its own supervisor, :meth:`BusAccess.remove_orphaned`) and lets the
  next run sweep the directory of a supervisor that died with no node left to remove it,
* the subscribers' doorbells (:mod:`inhand.runtime.doorbell`: small mode 0600 files that
  their same-host publishers map to wake them; no other user can even reach them).

The supervisor hands the directory and the secret to its node processes in the environment
(``INHAND_RUN_DIR``, ``INHAND_BUS_SECRET``), never on their command line, which every user can
read in ``/proc``; :meth:`BusAccess.from_environ` takes them back and checks the directory.
The directory is removed at the end of the run (by the supervisor; by a node that outlives
it; else by the next :meth:`BusAccess.create` of the user).

Other hosts: a launch file's ``bus:`` section (:class:`RemoteAccess`) adds TLS (or QUIC)
endpoints with the hub's certificate and key, and a secret file; a node on another host joins
one of those endpoints (never an unencrypted one) with the run's CA and that secret as user
``remote`` (:meth:`BusAccess.remote_client`).

A Bus opened without a BusAccess (tests, ``inhand play``, the benchmarks' other transports)
uses :meth:`BusAccess.user`: no zenoh authentication on the endpoints its caller chose, and
its doorbells in the user's own private directory (``$XDG_RUNTIME_DIR/inhand`` or
``/tmp/inhand-<uid>``), named after the run id.
"""

from __future__ import annotations

import contextlib
import errno
import json
import os
import re
import secrets
import shutil
import stat
import tempfile
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from inhand.core.errors import UserError

ENV_DIR = "INHAND_RUN_DIR"
ENV_SECRET = "INHAND_BUS_SECRET"
USER = "inhand"                 # the user name the run's own processes present
REMOTE_USER = "remote"          # the user name of processes on other hosts
ROUTER_SOCKET = "router.sock"
USERS_FILE = "users"
PID_FILE = "pid"                # the supervisor's pid: marks a run directory
RUN_DIR_RE = re.compile(r"^inhand-[a-z0-9_]{8}$")   # mkdtemp's names with prefix "inhand-"
BELL_NAME_RE = re.compile(r"^[0-9]{1,10}x[0-9]{1,13}$")   # a doorbell: <pid>x<counter>
SECRET_MIN = 32                 # characters of a secret file's secret
SECRET_HINT = "openssl rand -base64 32"   # makes one (44 characters)
ENDPOINT_RE = re.compile(r"^(tls|quic)/(\[[0-9A-Fa-f:.]+\]|[A-Za-z0-9_.-]+):\d{1,5}$")
SECRET_RE = re.compile(r"^[!-~]+$")   # printable, no blank
_SMALL_FILE = 4096              # bytes: the most a secret or pid file may hold
_SUN_PATH = 107                 # bytes of a unix socket path (sun_path less its NUL)
_STALE_RE = re.compile(r"(?:^|\.)(\d+)x\d+$")   # a doorbell's pid: [<run_id>.]<pid>x<n>


def private_dir(path: Path, what: str) -> Path:
    """``path`` if it is a directory (not a symlink) of this user with no group or other
    permissions; else UserError naming what is wrong."""
    try:
        st = os.lstat(path)
    except OSError as exc:
        raise UserError(f"{what} {str(path)!r}: {exc.strerror}") from None
    if not stat.S_ISDIR(st.st_mode):
        raise UserError(f"{what} {str(path)!r} is not a directory")
    if st.st_uid != os.geteuid() or st.st_mode & 0o077:
        raise UserError(f"{what} {str(path)!r} is not private to you (owner uid {st.st_uid}, "
                        f"mode {stat.S_IMODE(st.st_mode):o}): remove it or fix it")
    return path


def _open_private(path: Path, what: str) -> int:
    """A read descriptor of ``path``, opened without following a symlink or waiting on a FIFO,
    once ``fstat`` shows a regular file of this user that group and others cannot read; else
    UserError naming what is wrong."""
    try:
        fd = os.open(path, os.O_RDONLY | os.O_NOFOLLOW | os.O_NONBLOCK | os.O_CLOEXEC)
    except OSError as exc:
        reason = "is a symlink" if exc.errno == errno.ELOOP else exc.strerror
        raise UserError(f"{what} {str(path)!r}: {reason}") from None
    st = os.fstat(fd)
    problem = None
    if not stat.S_ISREG(st.st_mode):
        problem = "is not a file"
    elif st.st_uid != os.geteuid() or st.st_mode & 0o077:
        problem = (f"must be yours and private (chmod 600), is owner uid {st.st_uid}, "
                   f"mode {stat.S_IMODE(st.st_mode):o}")
    if problem is not None:
        os.close(fd)
        raise UserError(f"{what} {str(path)!r} {problem}")
    return fd


def _read_private(path: Path, what: str) -> bytes:
    """The content of a small private file (:func:`_open_private`), at most _SMALL_FILE bytes."""
    with os.fdopen(_open_private(path, what), "rb") as f:
        data = f.read(_SMALL_FILE + 1)
    if len(data) > _SMALL_FILE:
        raise UserError(f"{what} {str(path)!r} is larger than {_SMALL_FILE} bytes")
    return data


def private_file(path: Path, what: str) -> Path:
    """``path`` if it is a regular file (not a symlink) of this user that group and others
    cannot read."""
    os.close(_open_private(path, what))
    return path


def read_secret(path: Path) -> str:
    """The secret in a private file (one line, at least SECRET_MIN printable characters, no
    blank or ':'), or UserError."""
    rule = (f"one line of at least {SECRET_MIN} printable characters without blanks or ':' "
            f"(make one with: {SECRET_HINT})")
    try:
        text = _read_private(path, "secret file").decode("utf-8").strip()
    except UnicodeDecodeError:
        raise UserError(f"secret file {str(path)!r} is not UTF-8 text: {rule}") from None
    if len(text) < SECRET_MIN or not SECRET_RE.match(text) or ":" in text:
        raise UserError(f"secret file {str(path)!r}: {rule}")
    return text


def _fits(directory: Path, name_len: int) -> bool:
    return len(os.fsencode(directory)) + 1 + name_len <= _SUN_PATH


def _runtime_base(name: str, socket_name: int) -> Path:
    """Where a private directory ``name`` goes: $XDG_RUNTIME_DIR (the user's own, mode 0700)
    when it is set, private, and leaves room for socket names of ``socket_name`` bytes in the
    directory; else /tmp."""
    xdg = os.environ.get("XDG_RUNTIME_DIR")
    if xdg and os.path.isabs(xdg) and _fits(Path(xdg, name), socket_name):
        try:
            return private_dir(Path(xdg), "XDG_RUNTIME_DIR")
        except UserError:
            pass
    return Path("/tmp")


def user_dir() -> Path:
    """This user's private directory for the doorbells of buses outside a supervised run
    (created mode 0700 if missing; UserError if someone else owns it or it is not private)."""
    base = _runtime_base("inhand", 0)
    path = base / "inhand" if base != Path("/tmp") else Path(f"/tmp/inhand-{os.geteuid()}")
    try:
        os.mkdir(path, 0o700)
    except FileExistsError:
        pass
    except OSError as exc:
        raise UserError(f"cannot create {str(path)!r}: {exc.strerror}") from None
    _sweep(private_dir(path, "the bus directory"))
    return path


def _alive(pid: int) -> bool:
    """Whether process ``pid`` exists (another user's counts: not ours to judge)."""
    try:
        os.kill(pid, 0)
    except (ProcessLookupError, OverflowError):    # (no pid is that large)
        return False
    except OSError:
        pass
    return True


def _sweep(directory: Path) -> None:
    """Remove the doorbells of processes that died without closing their bus (named
    ``<run_id>.<pid>x<n>``; a supervised run's go with its directory)."""
    _remove_bells(directory, lambda pid: not _alive(pid))


def _remove_bells(directory: Path, gone: Callable[[int], bool]) -> None:
    """Remove the doorbells in ``directory`` (``[<run_id>.]<pid>x<n>``) of the processes that
    ``gone(pid)`` says have gone."""
    for entry in os.scandir(directory):
        m = _STALE_RE.search(entry.name)
        if m is not None and gone(int(m.group(1))):
            with contextlib.suppress(OSError):
                os.unlink(entry.path)


def _run_pid(path: Path) -> int | None:
    """The supervisor pid recorded in ``path`` if it is a run directory of this user (a name
    :meth:`BusAccess.create` gives, private, holding a private pid file); else None."""
    if not RUN_DIR_RE.fullmatch(path.name):
        return None
    try:
        text = _read_private(private_dir(path, "run directory") / PID_FILE, "pid file")
    except UserError:
        return None
    return int(text) if text.strip().isdigit() else None


def _sweep_runs(base: Path) -> None:
    """Remove the run directories in ``base`` whose supervisor died without removing them
    and left no node to do it (SIGKILL at start-up, the OOM killer)."""
    try:
        entries = [Path(e.path) for e in os.scandir(base)]
    except OSError:
        return
    for path in entries:
        pid = _run_pid(path)
        if pid is not None and not _alive(pid):
            shutil.rmtree(path, ignore_errors=True)


def _write_private(path: Path, text: str) -> None:
    """Create ``path`` (which must not exist) mode 0600 holding ``text``."""
    fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_EXCL | os.O_NOFOLLOW | os.O_CLOEXEC,
                 0o600)
    with os.fdopen(fd, "w") as out:
        out.write(text)


LINK_LEASE = 1000        # ms: a link between hosts silent this long is closed (zenoh's lease)
LINK_RETRY = 300         # ms between two attempts to reconnect a closed link


def link_timing(conf: Any) -> None:
    """zenoh's lease and reconnection settings for links between hosts (a cut link is closed
    after LINK_LEASE ms and retried every LINK_RETRY ms, so it comes back soon after the
    network does)."""
    conf.insert_json5("transport/link/tx/lease", str(LINK_LEASE))
    conf.insert_json5("transport/link/tx/keep_alive", "4")
    conf.insert_json5("connect/retry", json.dumps({"period_init_ms": LINK_RETRY,
                                                   "period_max_ms": LINK_RETRY,
                                                   "period_increase_factor": 1.0}))


@dataclass(frozen=True)
class TlsFiles:
    """The hub's TLS material for endpoints other hosts connect to: its certificate chain and
    private key (PEM), and optionally a CA whose certificates clients must present (mTLS)."""

    certificate: Path
    private_key: Path
    root_ca: Path | None = None

    def listen_config(self) -> dict[str, Any]:
        """zenoh's ``transport/link/tls`` for the listening side."""
        conf: dict[str, Any] = {"listen_certificate": str(self.certificate),
                                "listen_private_key": str(self.private_key)}
        if self.root_ca is not None:
            conf |= {"root_ca_certificate": str(self.root_ca), "enable_mtls": True}
        return conf


@dataclass(frozen=True)
class RemoteAccess:
    """A launch file's ``bus:`` section: endpoints for nodes on other hosts (``tls/`` or
    ``quic/`` only), the hub's TLS files, and the file holding the secret they present."""

    listen: tuple[str, ...]
    tls: TlsFiles
    secret_file: Path


class BusAccess:
    """How one process's Bus is protected: where its doorbells live (``dir``, names
    prefixed by ``prefix``), the secret its zenoh session presents (None: no authentication),
    the TLS settings of its links, and the hub's extra endpoints. Build it with
    :meth:`create` (a supervised run), :meth:`from_environ` (its node processes),
    :meth:`remote_client` (a node on another host) or :meth:`user` (no run of its own)."""

    def __init__(self, directory: Path, prefix: str = "", secret: str | None = None,
                 user: str = USER, tls: dict[str, Any] | None = None,
                 listen: tuple[str, ...] = (), owned: bool = False) -> None:
        self.dir, self.prefix, self.secret, self.user = directory, prefix, secret, user
        self.tls, self.listen, self.owned = tls, listen, owned
        self.presents: str | None = None    # the secret a hub presents to the agents it joins
        self.between_hosts = False          # a hub linked to other hosts (link_timing)

    def join_hosts(self, secret: str, root_ca: Path | None) -> None:
        """This hub also connects to the agents of other hosts (the launch file's ``hosts:``):
        it presents user ``remote`` with their secret (its own processes keep the run's), checks
        their certificates against ``root_ca`` (tls/quic endpoints), and notices a lost link
        within LINK_LEASE ms (reconnecting every LINK_RETRY ms)."""
        self.presents, self.between_hosts = secret, True
        if root_ca is not None:
            self.tls = (self.tls or {}) | {"root_ca_certificate": str(root_ca),
                                           "verify_name_on_connect": True}

    @classmethod
    def create(cls, remote: RemoteAccess | None = None, admits: str | None = None) -> BusAccess:
        """A new run's access: a fresh private directory (removed by :meth:`remove`) holding
        this process's pid, a random secret, and the zenoh dictionary of the users that may
        join (``remote`` adds its endpoints, TLS files and the ``remote`` user with its secret
        file's secret; ``admits``, the ``remote`` user with that secret: an agent's hub, which
        supervisors on other hosts join). Run directories of dead supervisors are swept first."""
        base = _runtime_base("inhand-XXXXXXXX", len(ROUTER_SOCKET))
        _sweep_runs(base)
        try:
            directory = Path(tempfile.mkdtemp(prefix="inhand-", dir=base))
        except OSError as exc:
            raise UserError(f"cannot create a run directory in {str(base)!r}: "
                            f"{exc.strerror}") from None
        access = cls(directory, secret=secrets.token_urlsafe(32), owned=True)
        try:
            users = f"{USER}:{access.secret}\n"
            if remote is not None:
                users += f"{REMOTE_USER}:{read_secret(remote.secret_file)}\n"
                access.tls, access.listen = remote.tls.listen_config(), remote.listen
            elif admits is not None:
                users += f"{REMOTE_USER}:{admits}\n"
                access.between_hosts = True
            for name, text in ((PID_FILE, f"{os.getpid()}\n"), (USERS_FILE, users)):
                try:
                    _write_private(directory / name, text)
                except OSError as exc:
                    raise UserError(f"cannot write {str(directory / name)!r}: "
                                    f"{exc.strerror}") from None
        except BaseException:
            access.remove()
            raise
        return access

    @classmethod
    def from_environ(cls, environ: Mapping[str, str]) -> BusAccess | None:
        """The access the supervisor handed to this process (None when it handed none);
        UserError if the directory is not private or the secret is missing."""
        if ENV_DIR not in environ:
            return None
        directory = private_dir(Path(environ[ENV_DIR]), "the run directory")
        secret = environ.get(ENV_SECRET, "")
        if not secret:
            raise UserError(f"{ENV_DIR} is set but {ENV_SECRET} is not: start nodes with the "
                            "supervisor")
        return cls(directory, secret=secret)

    @classmethod
    def remote_client(cls, run_id: str, endpoint: str | None, secret_file: Path, root_ca: Path,
                      certificate: Path | None = None,
                      private_key: Path | None = None) -> BusAccess:
        """A process on another host joining a run at ``endpoint``, which must be encrypted
        (``tls/`` or ``quic/``: the secret never goes over a plain link): it checks the hub's
        certificate (its chain against ``root_ca``, its name against the endpoint's host) and
        presents user ``remote`` with the secret file's secret (and, for mTLS, its own
        certificate and key)."""
        if not isinstance(endpoint, str) or not ENDPOINT_RE.fullmatch(endpoint):
            raise UserError("a node on another host joins a tls/HOST:PORT or quic/HOST:PORT "
                            f"endpoint only (its secret never goes unencrypted), got {endpoint!r}")
        tls: dict[str, Any] = {"root_ca_certificate": str(root_ca),
                               "verify_name_on_connect": True}
        if (certificate is None) != (private_key is None):
            raise UserError("give both a TLS certificate and its private key, or neither")
        if certificate is not None:
            tls |= {"connect_certificate": str(certificate),
                    "connect_private_key": str(private_file(private_key, "TLS private key"))}
        return cls(user_dir(), prefix=f"{run_id}.", secret=read_secret(secret_file),
                   user=REMOTE_USER, tls=tls)

    @classmethod
    def user(cls, run_id: str) -> BusAccess:
        """No run of its own: doorbells in :func:`user_dir`, named ``<run_id>.<name>``."""
        return cls(user_dir(), prefix=f"{run_id}.")

    @property
    def remote(self) -> bool:
        """A node on another host (:meth:`remote_client`)."""
        return self.user == REMOTE_USER

    @property
    def endpoint(self) -> str:
        """The hub's zenoh endpoint in the run directory."""
        return f"unixsock-stream/{self.dir / ROUTER_SOCKET}"

    def bell_path(self, name: str) -> str:
        """The path of the doorbell of endpoint ``name``."""
        return str(self.dir / f"{self.prefix}{name}")

    def remove_bells(self, pid: int) -> None:
        """Remove the doorbells process ``pid`` left (killed before it closed its bus), in a
        directory that outlives the process's run (an agent's)."""
        _remove_bells(self.dir, lambda p: p == pid)

    def environ(self) -> dict[str, str]:
        """What a node process needs in its environment to join (nothing without a secret)."""
        return {ENV_DIR: str(self.dir), ENV_SECRET: self.secret} if self.secret else {}

    def configure(self, conf: Any, router: bool) -> None:
        """Put the authentication and TLS settings into a zenoh.Config (``router``: the hub,
        which checks the dictionary)."""
        if self.secret is not None:
            auth = {"user": self.user, "password": self.secret}
            if router:
                auth["dictionary_file"] = str(self.dir / USERS_FILE)
                if self.presents is not None:
                    auth |= {"user": REMOTE_USER, "password": self.presents}
            conf.insert_json5("transport/auth/usrpwd", json.dumps(auth))
        if self.tls:
            conf.insert_json5("transport/link/tls", json.dumps(self.tls))
        if router and self.between_hosts:
            link_timing(conf)

    def dictionary_read(self) -> None:
        """The hub's zenoh session is open: zenoh has read ``users`` (it checks every later
        session against its copy in memory), so the secrets leave the disk."""
        if self.owned:
            (self.dir / USERS_FILE).unlink(missing_ok=True)

    def remove(self) -> None:
        """Remove the run directory (the access that created it does, at the end of the run)."""
        if self.owned:
            shutil.rmtree(self.dir, ignore_errors=True)

    def remove_orphaned(self, supervisor: int) -> None:
        """A node whose supervisor (pid ``supervisor``) died: remove the run directory, if it is
        that supervisor's (a run directory's name, private, its pid file naming it), never
        any other directory the environment might name."""
        if self.secret is not None and not self.prefix and _run_pid(self.dir) == supervisor:
            shutil.rmtree(self.dir, ignore_errors=True)
