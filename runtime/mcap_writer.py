"""A thin MCAP writer for inhand logs: channels from ChannelSpecs, small chunks, explicit flush.

Used by the recorder (live) and by ``inhand info --repair`` (rewrite). Single-threaded: the
caller owns it from one thread. ``flush()`` closes the current chunk and pushes it to the OS,
so a process killed afterwards loses nothing written before the flush.
"""

from __future__ import annotations

import errno
import json
import os
from pathlib import Path
from typing import BinaryIO

from mcap.writer import CompressionType, IndexType, Writer

from inhand.core.errors import UserError
from inhand.runtime.mcap_codec import ChannelSpec

PROFILE = "inhand"
CHANNEL_BACKUP = "inhand.channel/"  # metadata name prefix of the channel copies
CHUNK_SIZE = 256 * 1024  # bytes; the recorder also closes a chunk on its flush timer


class PathTakenError(UserError):
    """An exclusive `create` found a file (not a link) at its path: nothing was written."""


def create(path: Path, exclusive: bool = True) -> BinaryIO:
    """Open ``path`` for writing, never through a symbolic link (O_NOFOLLOW) and, when
    ``exclusive``, only as a new file (O_EXCL: nothing already there is overwritten, a link
    planted there included); a refusal is a one-line UserError (`PathTakenError` for an existing
    file). Only the last component is checked: a symbolic link among the parent directories
    is followed (a ``runs -> elsewhere`` of one's own is legitimate)."""
    flags = os.O_WRONLY | os.O_CREAT | os.O_NOFOLLOW | (os.O_EXCL if exclusive else os.O_TRUNC)
    try:
        fd = os.open(path, flags, 0o644)
    except OSError as exc:
        if exc.errno in (errno.ELOOP, errno.EEXIST) and path.is_symlink():
            try:
                to = f" (to {os.readlink(path)})"
            except OSError:          # removed (or replaced) since the open
                to = ""
            raise UserError(f"{path} is a symbolic link{to}: refusing to write through it; "
                            "nothing was written") from None
        if exc.errno == errno.EEXIST:
            raise PathTakenError(f"{path} already exists: refusing to overwrite it") from None
        raise UserError(f"cannot create {path}: {exc.strerror}") from None
    return os.fdopen(fd, "wb")


def same_file(a: Path, b: Path) -> bool:
    """Whether `a` and `b` are one file (the same path, a hard link, a symbolic link to it);
    False when either does not exist."""
    try:
        return os.path.samefile(a, b)
    except OSError:
        return False


class LogWriter:
    """Writes one MCAP file. ``channel(spec)`` returns a channel id for ``write``.

    ``exclusive`` (the recorder): the file must be new; otherwise an existing file is
    replaced (``inhand info --repair OUT``). Never through a symbolic link (`create`)."""

    def __init__(self, path: str | Path, chunk_size: int = CHUNK_SIZE,
                 compression: str = "zstd", exclusive: bool = True) -> None:
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._file = create(self.path, exclusive)
        kind = {"zstd": CompressionType.ZSTD, "lz4": CompressionType.LZ4,
                "none": CompressionType.NONE}[compression]
        self._writer = Writer(self._file, chunk_size=chunk_size, compression=kind,
                              index_types=IndexType.ALL)
        self._writer.start(profile=PROFILE, library="inhand")
        self._schemas: dict[tuple[str, str, str], int] = {}
        self._channels: dict[tuple[str, str], int] = {}
        self.bytes_written = 0
        self.messages = 0
        self.closed = False

    def schema(self, name: str, encoding: str, text: str | bytes) -> int:
        data = text.encode() if isinstance(text, str) else text
        key = (name, encoding, data.decode("utf-8", "replace"))
        sid = self._schemas.get(key)
        if sid is None:
            sid = self._schemas[key] = self._writer.register_schema(name, encoding, data)
        return sid

    def raw_channel(self, topic: str, message_encoding: str, schema_id: int,
                    metadata: dict) -> int:
        return self._writer.register_channel(topic, message_encoding, schema_id, dict(metadata))

    def channel(self, spec: ChannelSpec) -> int:
        """The channel id of a spec (registered on first use).

        Besides the Schema and Channel records (which the MCAP writer puts inside the next
        chunk), a copy goes out at once as a Metadata record ``inhand.channel/<id>`` outside
        any chunk, so a reader still knows the channel when that chunk is lost.
        """
        key = (spec.topic, json.dumps(spec.metadata, sort_keys=True) + spec.schema_text)
        cid = self._channels.get(key)
        if cid is None:
            sid = self.schema(spec.schema_name, spec.schema_encoding, spec.schema_text)
            cid = self._channels[key] = self.raw_channel(spec.topic, spec.message_encoding, sid,
                                                         spec.metadata)
            self.metadata(f"{CHANNEL_BACKUP}{cid}", {
                "topic": spec.topic, "message_encoding": spec.message_encoding,
                "schema_name": spec.schema_name, "schema_encoding": spec.schema_encoding,
                "schema": spec.schema_text, "metadata": json.dumps(spec.metadata)})
        return cid

    def write(self, channel_id: int, log_time: int, data: bytes, publish_time: int | None = None,
              sequence: int = 0) -> None:
        self._writer.add_message(channel_id, log_time, data,
                                 log_time if publish_time is None else publish_time,
                                 sequence & 0xFFFFFFFF)
        self.bytes_written += len(data)
        self.messages += 1

    def metadata(self, name: str, data: dict) -> None:
        self._writer.add_metadata(name, {str(k): str(v) for k, v in data.items()})

    def attachment(self, name: str, media_type: str, data: bytes, log_time: int = 0) -> None:
        self._writer.add_attachment(log_time, log_time, name, media_type, data)

    def flush(self) -> None:
        """Close the current chunk and hand everything written so far to the OS."""
        self._writer.flush()

    def close(self) -> None:
        """Write the summary and footer (a complete, indexed file) and close."""
        if not self.closed:
            self.closed = True
            try:
                self._writer.finish()
            finally:
                self._file.close()
