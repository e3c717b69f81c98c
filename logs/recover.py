"""Salvage of a damaged or truncated log into a valid, indexed MCAP file.

A crashed run leaves a file without summary, index or footer: most tools refuse it or read it
slowly. Every record that is complete and readable (schemas, channels, messages, metadata,
attachments) is written again through a new Writer, which adds the index and footer.
The original message bytes, log/publish times and sequence numbers are kept as they were.
"""

from __future__ import annotations

import contextlib
import itertools
import logging
import os
import secrets
from collections.abc import Iterable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO

from mcap.records import Attachment, Channel, McapRecord, Message, Metadata, Schema
from mcap.writer import CompressionType, Writer

from logs.reader import open_log_bytes
from logs.recorder import CHUNK_SIZE_BYTES, LIBRARY
from logs.scan import MAGIC, ScanReport, scan

_log = logging.getLogger(__name__)


@dataclass(frozen=True)
class RecoverReport:
    """What `recover` salvaged: messages and input chunks kept, and where the input stopped being readable."""

    messages: int
    chunks: int
    truncated_at: int | None  # byte offset of the first incomplete or bad record; None if the input was whole
    metadata: int = 0
    attachments: int = 0
    problems: list[str] = field(default_factory=list)


def recover(in_path: str | os.PathLike[str], out_path: str | os.PathLike[str]) -> RecoverReport:
    """Write every complete message, metadata and attachment of `in_path` into a new valid `out_path`.

    The copy is written beside `out_path` under a temporary name and renamed into place once finished, so
    that a failure part-way (a full disk) leaves whatever was at `out_path` as it was. Raises LogError if
    `in_path` is not an MCAP log at all (missing, empty, foreign), ValueError if `out_path` is the same file
    as `in_path` (by any path), and OSError if `out_path` cannot be written.
    """
    if same_file(in_path, out_path):
        raise ValueError(
            f"Expected an output file other than the input, got {os.fspath(out_path)!r} for both"
        )
    report = ScanReport()
    counts = {"messages": 0, "metadata": 0, "attachments": 0}
    with open_log_bytes(in_path) as buf, _replacing(out_path) as out:
        writer = Writer(out, chunk_size=CHUNK_SIZE_BYTES, compression=CompressionType.ZSTD)
        if len(buf) < len(MAGIC):
            report.truncated_at = len(buf)
            writer.start(profile="", library=LIBRARY)
        else:
            records = scan(buf, report)
            # scan() reads the header's profile before it yields, so start() can use it
            first = next(records, None)
            writer.start(profile=report.profile, library=f"{LIBRARY} (recovered)")
            if first is not None:
                _rewrite(writer, itertools.chain([first], records), counts)
        writer.finish()
    result = RecoverReport(
        messages=counts["messages"],
        chunks=report.chunks,
        truncated_at=report.truncated_at,
        metadata=counts["metadata"],
        attachments=counts["attachments"],
        problems=list(report.problems),
    )
    _log.info("recovered %s -> %s: %s", os.fspath(in_path), os.fspath(out_path), result)
    return result


def same_file(a: str | os.PathLike[str], b: str | os.PathLike[str]) -> bool:
    """Whether `a` and `b` name one file: the same path, a symlink to it or a hard link of it."""
    try:
        return os.path.samefile(a, b)
    except (OSError, ValueError):  # one of them does not exist (or a NUL in a path)
        try:
            return Path(a).resolve() == Path(b).resolve()
        except (OSError, ValueError, RuntimeError):
            return False


@contextlib.contextmanager
def _replacing(out_path: str | os.PathLike[str]) -> Iterator[IO[bytes]]:
    """A binary file to write that becomes `out_path` when the body ends without an exception.

    A regular file (or none) at `out_path`, through any symlink, is replaced by a rename from a temporary
    file beside it, which is removed if the body fails; anything else (a device such as /dev/null) is
    written to directly.
    """
    target = Path(out_path).resolve()
    if target.exists() and not target.is_file():
        with open(target, "wb") as direct:
            yield direct
        return
    target.parent.mkdir(parents=True, exist_ok=True)
    # os.open with 0o666 leaves the mode to the umask, as open() would; an existing file keeps its mode
    temp = target.with_name(f".{target.name}.{os.getpid()}-{secrets.token_hex(4)}.recovering")
    handle = os.open(temp, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o666)
    try:
        with os.fdopen(handle, "wb") as out:
            if target.exists():
                os.fchmod(out.fileno(), target.stat().st_mode & 0o7777)
            yield out
        os.replace(temp, target)
    except BaseException:
        with contextlib.suppress(OSError):
            temp.unlink()
        raise


def _rewrite(writer: Writer, records: Iterable[McapRecord], counts: dict[str, int]) -> None:
    """Re-register schemas and channels (new ids) and copy the other records through `writer`."""
    schema_ids: dict[int, int] = {}
    channel_ids: dict[int, int] = {}
    for record in records:
        if isinstance(record, Schema):
            if record.id not in schema_ids:
                schema_ids[record.id] = writer.register_schema(record.name, record.encoding, record.data)
        elif isinstance(record, Channel):
            if record.id not in channel_ids:
                channel_ids[record.id] = writer.register_channel(
                    record.topic,
                    record.message_encoding,
                    schema_ids.get(record.schema_id, 0),
                    record.metadata,
                )
        elif isinstance(record, Message):
            channel_id = channel_ids.get(record.channel_id)
            if channel_id is None:
                continue  # its channel was in the lost part: the message cannot be decoded anyway
            writer.add_message(channel_id, record.log_time, record.data, record.publish_time, record.sequence)
            counts["messages"] += 1
        elif isinstance(record, Metadata):
            writer.add_metadata(record.name, record.metadata)
            counts["metadata"] += 1
        elif isinstance(record, Attachment):
            writer.add_attachment(
                record.create_time, record.log_time, record.name, record.media_type, record.data
            )
            counts["attachments"] += 1
