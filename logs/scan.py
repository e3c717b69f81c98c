"""Record-level reading of MCAP bytes that survives truncation and corruption.

mcap's own readers assume a well-formed file: a cut or damaged one ends in a deep traceback (or
silently short data). This module reads records itself, checking every length against the bytes
that are really there, and turns the first bad record into a sentence naming it and its offset.

Two ways through a file:
- indexed: a valid footer and summary give the schemas, channels and the offset of every chunk,
  metadata and attachment; only chunks that hold a wanted channel are decompressed, and a damaged
  chunk is skipped (and reported) while the others are still read;
- streaming: records in file order from the start, stopping at the first incomplete or bad one.
  Used when there is no usable summary, which is the case of every crashed run.
"""

from __future__ import annotations

import io
import zlib
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field

import zstandard
from mcap.data_stream import ReadDataStream
from mcap.opcode import Opcode
from mcap.records import (
    Attachment,
    AttachmentIndex,
    Channel,
    Chunk,
    ChunkIndex,
    DataEnd,
    Footer,
    Header,
    McapRecord,
    Message,
    MessageIndex,
    Metadata,
    MetadataIndex,
    Schema,
    Statistics,
    SummaryOffset,
)

MAGIC = b"\x89MCAP0\r\n"
RECORD_PREFIX_BYTES = 9  # opcode (1) + length (8)
FOOTER_BODY_BYTES = 20  # summary_start (8) + summary_offset_start (8) + summary_crc (4)
FOOTER_RECORD_BYTES = RECORD_PREFIX_BYTES + FOOTER_BODY_BYTES
MAX_CHUNK_BYTES = 1 << 30  # the recorder's chunks are about 1 MiB; anything near this is damage

_PARSERS: dict[int, Callable[[ReadDataStream, int], McapRecord]] = {
    Opcode.HEADER: lambda s, n: Header.read(s),
    Opcode.FOOTER: lambda s, n: Footer.read(s),
    Opcode.SCHEMA: lambda s, n: Schema.read(s),
    Opcode.CHANNEL: lambda s, n: Channel.read(s),
    Opcode.MESSAGE: Message.read,
    Opcode.CHUNK: lambda s, n: Chunk.read(s),
    Opcode.MESSAGE_INDEX: lambda s, n: MessageIndex.read(s),
    Opcode.CHUNK_INDEX: lambda s, n: ChunkIndex.read(s),
    Opcode.ATTACHMENT: lambda s, n: Attachment.read(s),
    Opcode.ATTACHMENT_INDEX: lambda s, n: AttachmentIndex.read(s),
    Opcode.STATISTICS: lambda s, n: Statistics.read(s),
    Opcode.METADATA: lambda s, n: Metadata.read(s),
    Opcode.METADATA_INDEX: lambda s, n: MetadataIndex.read(s),
    Opcode.SUMMARY_OFFSET: lambda s, n: SummaryOffset.read(s),
    Opcode.DATA_END: lambda s, n: DataEnd.read(s),
}


class BadRecordError(Exception):
    """A record that is incomplete (`truncated`) or cannot be parsed; `offset` is where it starts."""

    def __init__(self, offset: int, message: str, *, truncated: bool = False) -> None:
        super().__init__(message)
        self.offset = offset
        self.truncated = truncated


def _opcode_name(opcode: int) -> str:
    try:
        return Opcode(opcode).name.lower()
    except ValueError:
        return f"unknown (opcode 0x{opcode:02x})"


def parse_record(buf: bytes, offset: int, end: int, *, base: int = 0) -> tuple[McapRecord, int]:
    """Parse the record at `offset` of `buf`, which must lie before `end`; return it and the next offset.

    `base` is added to offsets in error messages (for records inside a decompressed chunk).
    Raises BadRecordError if the record runs past `end` or does not parse.
    """
    where = base + offset
    if end - offset < RECORD_PREFIX_BYTES:
        raise BadRecordError(where, f"the data ends inside a record header at byte {where}", truncated=True)
    opcode = buf[offset]
    length = int.from_bytes(buf[offset + 1 : offset + RECORD_PREFIX_BYTES], "little")
    body_start = offset + RECORD_PREFIX_BYTES
    name = _opcode_name(opcode)
    parser = _PARSERS.get(opcode)
    if parser is None:
        # Our writer writes no such record: this is damage, not a newer MCAP feature.
        raise BadRecordError(where, f"{name} record at byte {where}")
    if length > end - body_start:
        raise BadRecordError(
            where,
            f"the data ends inside a {name} record at byte {where} "
            f"({length} bytes long, {end - body_start} left)",
            truncated=True,
        )
    body = buf[body_start : body_start + length]
    try:
        stream = ReadDataStream(io.BytesIO(body))
        record = parser(stream, length)
        if stream.count > length:
            raise ValueError(f"fields run {stream.count - length} bytes past its length")
    except Exception as exc:  # any parse error of damaged bytes: struct, unicode, EOF...
        raise BadRecordError(
            where, f"corrupt {name} record at byte {where}: {type(exc).__name__} {exc}"
        ) from exc
    return record, body_start + length


def chunk_records(chunk: Chunk, offset: int) -> list[McapRecord]:
    """Decompress `chunk` (found at file `offset`) and parse the schemas, channels and messages in it."""
    if chunk.uncompressed_size > MAX_CHUNK_BYTES:
        # a damaged size field must not make us allocate gigabytes
        raise BadRecordError(
            offset, f"chunk at byte {offset} claims {chunk.uncompressed_size} bytes uncompressed"
        )
    try:
        if chunk.compression == "zstd":
            data = zstandard.ZstdDecompressor().decompress(
                chunk.data, max_output_size=chunk.uncompressed_size
            )
        elif chunk.compression == "":
            data = chunk.data
        else:
            raise ValueError(f"unsupported compression {chunk.compression!r}")
    except Exception as exc:
        raise BadRecordError(offset, f"chunk at byte {offset} does not decompress: {exc}") from exc
    if len(data) != chunk.uncompressed_size:
        raise BadRecordError(
            offset, f"chunk at byte {offset} holds {len(data)} bytes, not {chunk.uncompressed_size}"
        )
    if chunk.uncompressed_crc != 0 and zlib.crc32(data) != chunk.uncompressed_crc:
        raise BadRecordError(offset, f"chunk at byte {offset} fails its CRC check")
    records: list[McapRecord] = []
    position = 0
    while position < len(data):
        try:
            record, position = parse_record(data, position, len(data))
        except BadRecordError as exc:
            raise BadRecordError(offset, f"chunk at byte {offset}: {exc}") from exc
        if not isinstance(record, (Schema, Channel, Message)):
            raise BadRecordError(offset, f"chunk at byte {offset} holds a {type(record).__name__} record")
        records.append(record)
    return records


@dataclass
class ScanReport:
    """How a scan went: whether the index was used, where the data stopped, what was wrong."""

    indexed: bool = False
    profile: str = ""
    chunks: int = 0
    truncated_at: int | None = None  # offset of the first incomplete or bad record, None if none
    problems: list[str] = field(default_factory=list)
    message_count_expected: int | None = None  # from the Statistics record, when indexed


@dataclass
class Summary:
    """The summary section's records, by kind."""

    schemas: dict[int, Schema] = field(default_factory=dict)
    channels: dict[int, Channel] = field(default_factory=dict)
    chunk_indexes: list[ChunkIndex] = field(default_factory=list)
    metadata_indexes: list[MetadataIndex] = field(default_factory=list)
    attachment_indexes: list[AttachmentIndex] = field(default_factory=list)
    statistics: Statistics | None = None


def read_summary(buf: bytes) -> tuple[Summary | None, str]:
    """The summary of a finished file, or (None, why not); never raises on bad bytes."""
    size = len(buf)
    footer_at = size - len(MAGIC) - FOOTER_RECORD_BYTES
    if footer_at < len(MAGIC) or buf[size - len(MAGIC) :] != MAGIC:
        return None, "no footer (the file was not finished)"
    try:
        footer, _ = parse_record(buf, footer_at, size - len(MAGIC))
    except BadRecordError as exc:
        return None, f"unreadable footer: {exc}"
    if not isinstance(footer, Footer):
        return None, "no footer (the file was not finished)"
    if footer.summary_start == 0:
        return None, "no summary section"
    if not len(MAGIC) <= footer.summary_start <= footer_at:
        return None, f"footer points to a summary at byte {footer.summary_start}, outside the file"
    if footer.summary_crc != 0:
        crc = zlib.crc32(buf[footer.summary_start : footer_at + RECORD_PREFIX_BYTES + 16])
        if crc != footer.summary_crc:
            return None, "summary section fails its CRC check"
    summary = Summary()
    position = footer.summary_start
    try:
        while position < footer_at:
            record, position = parse_record(buf, position, footer_at)
            if isinstance(record, Schema):
                summary.schemas[record.id] = record
            elif isinstance(record, Channel):
                summary.channels[record.id] = record
            elif isinstance(record, ChunkIndex):
                summary.chunk_indexes.append(record)
            elif isinstance(record, MetadataIndex):
                summary.metadata_indexes.append(record)
            elif isinstance(record, AttachmentIndex):
                summary.attachment_indexes.append(record)
            elif isinstance(record, Statistics):
                summary.statistics = record
    except BadRecordError as exc:
        return None, f"unreadable summary: {exc}"
    return summary, ""


def _header_profile(buf: bytes) -> str:
    """The profile in the Header record, or "" when it is not readable."""
    try:
        header, _ = parse_record(buf, len(MAGIC), len(buf))
    except BadRecordError:
        return ""
    return header.profile if isinstance(header, Header) else ""


def scan(
    buf: bytes, report: ScanReport, *, wanted_channel: Callable[[Channel], bool] | None = None
) -> Iterator[McapRecord]:
    """Every readable Schema, Channel, Message, Metadata and Attachment record of the MCAP in `buf`.

    `buf` must start with the MCAP magic. Uses the index when the file has a valid one (then, if
    `wanted_channel` is given, chunks holding none of the wanted channels are not decompressed),
    and streams otherwise. Never raises on bad bytes: `report` says what was read and what not.
    """
    report.profile = _header_profile(buf)
    summary, why_not = read_summary(buf)
    if summary is not None:
        report.indexed = True
        if summary.statistics is not None:
            report.message_count_expected = summary.statistics.message_count
        yield from _scan_indexed(buf, summary, report, wanted_channel)
    else:
        if summary is None and why_not != "no footer (the file was not finished)":
            report.problems.append(f"index not used: {why_not}; read by streaming")
        yield from _scan_streaming(buf, report)


def _scan_indexed(
    buf: bytes, summary: Summary, report: ScanReport, wanted_channel: Callable[[Channel], bool] | None
) -> Iterator[McapRecord]:
    yield from summary.schemas.values()
    yield from summary.channels.values()
    wanted_ids = (
        None
        if wanted_channel is None
        else {cid for cid, ch in summary.channels.items() if wanted_channel(ch)}
    )
    for index in sorted(summary.chunk_indexes, key=lambda i: i.chunk_start_offset):
        ids = set(index.message_index_offsets)
        if wanted_ids is not None and ids and not ids & wanted_ids:
            continue  # cheap topic filtering: this chunk holds none of the wanted channels
        offset = index.chunk_start_offset
        try:
            chunk, _ = parse_record(buf, offset, min(len(buf), offset + index.chunk_length))
            if not isinstance(chunk, Chunk):
                raise BadRecordError(
                    offset, f"the chunk index points to a {type(chunk).__name__} at byte {offset}"
                )
            records = chunk_records(chunk, offset)
        except BadRecordError as exc:
            report.problems.append(f"skipped a damaged chunk: {exc}")
            continue
        report.chunks += 1
        yield from records
    for kind, indexes, record_type in (
        ("metadata", summary.metadata_indexes, Metadata),
        ("attachment", summary.attachment_indexes, Attachment),
    ):
        for item in indexes:
            try:
                record, _ = parse_record(buf, item.offset, min(len(buf), item.offset + item.length))
                if not isinstance(record, record_type):
                    raise BadRecordError(item.offset, f"the {kind} index points to a {type(record).__name__}")
            except BadRecordError as exc:
                report.problems.append(f"skipped a damaged {kind} record: {exc}")
                continue
            yield record


def _scan_streaming(buf: bytes, report: ScanReport) -> Iterator[McapRecord]:
    position = len(MAGIC)
    end = len(buf)
    data_complete = False  # past DataEnd: only the summary (copies and indexes) follows
    while True:
        if position == end:
            report.truncated_at = position
            lost = "only its summary is lost" if data_complete else "the run did not finish it"
            report.problems.append(f"the file ends at byte {end} without a footer: {lost}")
            return
        try:
            record, next_position = parse_record(buf, position, end)
            if isinstance(record, Chunk):
                inner = chunk_records(record, position)
        except BadRecordError as exc:
            if data_complete and buf[-len(MAGIC) :] == MAGIC:
                # Damage in the summary of a file that still ends like a finished one (so it was
                # not cut) costs nothing here: every message has been read.
                report.problems.append(f"damaged summary, ignored: {exc}")
                return
            report.truncated_at = exc.offset
            report.problems.append(f"stopped reading: {exc}")
            return
        position = next_position
        if data_complete:
            if isinstance(record, Footer):
                _check_closing_magic(buf, position, report)
                return
            continue  # the summary repeats schemas and channels already read
        if isinstance(record, Chunk):
            report.chunks += 1
            yield from inner
        elif isinstance(record, (Schema, Channel, Message, Metadata, Attachment)):
            yield record
        elif isinstance(record, DataEnd):
            data_complete = True
        elif isinstance(record, Footer):
            _check_closing_magic(buf, position, report)
            return


def _check_closing_magic(buf: bytes, position: int, report: ScanReport) -> None:
    if buf[position : position + len(MAGIC)] != MAGIC:
        report.truncated_at = position
        report.problems.append(
            f"the file is cut after its footer, in the closing MCAP magic at byte {position}"
        )
