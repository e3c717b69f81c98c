"""Salvage of a damaged or truncated log into a valid, indexed MCAP file.

A crashed run leaves a file without summary, index or footer: most tools refuse it or read it
slowly. Every record that is complete and readable (schemas, channels, messages, metadata,
attachments) is written again through a new Writer, which adds the index and footer.
The original message bytes, log/publish times and sequence numbers are kept as they were.
"""

from __future__ import annotations

import itertools
import logging
import os
from collections.abc import Iterable
from dataclasses import dataclass, field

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

    Raises LogError if `in_path` is not an MCAP log at all (missing, empty, foreign) and
    ValueError if `out_path` is the same file as `in_path`.
    """
    if os.path.exists(out_path) and os.path.samefile(in_path, out_path):
        raise ValueError(
            f"Expected an output file other than the input, got {os.fspath(out_path)!r} for both"
        )
    report = ScanReport()
    counts = {"messages": 0, "metadata": 0, "attachments": 0}
    with open_log_bytes(in_path) as buf, open(out_path, "wb") as out:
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
