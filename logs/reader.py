"""Reading a microcell log back: every decodable message in order, metadata, attachments.

A log from a crashed run is the one most worth reading, so nothing here gives up on a damaged
file: what can be decoded is returned, `truncated` says the file was cut short and `problems`
says what was lost. Only a file that is not an MCAP log at all (empty, foreign, missing) raises
`LogError`, with a message that names the file.

Every payload of a microcell topic is checked against its channel's schema (`logs.schemas`, by a small
structural check written here: types, required fields, enums, bounds; extra fields are let through) before
it is kept, so the analysis downstream can trust the fields it reads. A message that fails is dropped and
counted: `dropped` holds, per topic, how many and the first reason, and `problems` one line per topic.
A log that has messages on the essential topics (/tree/tick, /run/summary) but not one of them usable,
or whose messages are all on topics microcell does not write, is a `LogError` too.
"""

from __future__ import annotations

import io
import json
import mmap
import os
from collections.abc import Iterable, Iterator
from contextlib import ExitStack, contextmanager
from dataclasses import dataclass, field
from typing import IO, Any

from mcap.records import Attachment, Channel, Message, Metadata, Schema

from logs.payload_check import Check, check_for, printable, shown_value
from logs.scan import MAGIC, ScanReport, scan

LogSource = str | os.PathLike[str] | bytes | bytearray | IO[bytes]

# Messages on channels no Channel record declared: the first few are named, the rest only counted.
MAX_MESSAGE_PROBLEMS = 20
# Deeper JSON than this is no microcell payload (theirs nest 4 or 5 deep); deeper would reach the limits of
# recursion in whatever walks it later (repr, json.dumps).
MAX_PAYLOAD_DEPTH = 64
# Without a usable message on one of these, a log cannot say what happened.
ESSENTIAL_TOPICS = ("/tree/tick", "/run/summary")
MAX_REASON_CHARS = 160


class LogError(ValueError):
    """The file is not a readable MCAP log at all (missing, empty, foreign)."""


@dataclass(frozen=True, slots=True)
class LogMessage:
    """One decoded message: its topic, log time (integer ns) and JSON payload."""

    topic: str
    log_time_ns: int
    payload: dict[str, Any]


@dataclass(frozen=True, slots=True)
class LogAttachment:
    """A file attached to the log (e.g. the run's config.toml)."""

    name: str
    media_type: str
    data: bytes
    log_time_ns: int


@dataclass
class LogContents:
    """What a log holds. `messages` are in file (write) order."""

    source: str
    messages: list[LogMessage] = field(default_factory=list)
    metadata: dict[str, dict[str, str]] = field(default_factory=dict)
    attachments: list[LogAttachment] = field(default_factory=list)
    schemas: dict[str, tuple[str, dict[str, Any]]] = field(default_factory=dict)  # topic -> (name, schema)
    truncated: bool = False
    problems: list[str] = field(default_factory=list)
    indexed: bool = False
    profile: str = ""
    dropped: dict[str, tuple[int, str]] = field(default_factory=dict)  # topic -> (count, first reason)
    _by_topic: dict[str, list[LogMessage]] | None = field(default=None, repr=False, compare=False)

    def _index(self) -> dict[str, list[LogMessage]]:
        if self._by_topic is None:
            by_topic: dict[str, list[LogMessage]] = {}
            for message in self.messages:
                by_topic.setdefault(message.topic, []).append(message)
            self._by_topic = by_topic
        return self._by_topic

    def iter(self, *topics: str) -> Iterator[LogMessage]:
        """The messages of the given topics (all messages if none given), in file order."""
        if not topics:
            return iter(self.messages)
        if len(topics) == 1:
            return iter(self._index().get(topics[0], []))
        wanted = set(topics)
        return (m for m in self.messages if m.topic in wanted)

    def payloads(self, topic: str) -> list[dict[str, Any]]:
        """The payloads of one topic, in file order."""
        return [m.payload for m in self._index().get(topic, [])]

    def last(self, topic: str) -> dict[str, Any] | None:
        """The last payload of a topic, or None if it has none."""
        messages = self._index().get(topic)
        return messages[-1].payload if messages else None

    @property
    def topics(self) -> dict[str, int]:
        """Message count per topic."""
        return {topic: len(messages) for topic, messages in self._index().items()}

    def attachment(self, name: str) -> LogAttachment | None:
        """The attachment called `name`, or None."""
        return next((a for a in self.attachments if a.name == name), None)


def _source_name(source: LogSource) -> str:
    if isinstance(source, (str, os.PathLike)):
        return os.fspath(source)
    if isinstance(source, (bytes, bytearray)):
        return "<bytes>"
    return str(getattr(source, "name", "<stream>"))


@contextmanager
def open_log_bytes(source: LogSource) -> Iterator[bytes]:
    """The bytes of a log (a read-only map for files), checked to start like an MCAP; LogError if not."""
    name = _source_name(source)
    if isinstance(source, (str, os.PathLike)):
        # Only opening and mapping the file are guarded: an OSError of the caller's body (e.g. writing a
        # recovered copy) is not this file's and must not be reported as "cannot read".
        with ExitStack() as stack:
            try:
                file = stack.enter_context(open(source, "rb"))
                size = os.fstat(file.fileno()).st_size
                if size == 0:
                    raise LogError(f"{name}: the file is empty (0 bytes), not an MCAP log")
                # A map, not a read: a topic-filtered read of an indexed log touches only its chunks.
                mapped = stack.enter_context(mmap.mmap(file.fileno(), 0, access=mmap.ACCESS_READ))
                _check_magic(name, mapped[: len(MAGIC)], size)
            except OSError as exc:
                raise LogError(f"{name}: cannot read the file: {exc.strerror or exc}") from exc
            yield mapped  # type: ignore[misc]  # an mmap slices to bytes like bytes does
        return
    if isinstance(source, (bytes, bytearray)):
        data = bytes(source)
    else:
        data = source.read()
        if isinstance(source, io.IOBase) and source.seekable():
            source.seek(0)
    if not data:
        raise LogError(f"{name}: the data is empty (0 bytes), not an MCAP log")
    _check_magic(name, data[: len(MAGIC)], len(data))
    yield data


def _check_magic(name: str, head: bytes, size: int) -> None:
    """LogError unless `head` is the MCAP magic, or the start of it in a file cut that short."""
    if head == MAGIC or (size < len(MAGIC) and MAGIC.startswith(head)):
        return
    raise LogError(f"{name}: not an MCAP file (it starts with {head!r}, an MCAP log with {MAGIC!r})")


def read_log(source: LogSource, *, topics: Iterable[str] | None = None) -> LogContents:
    """Read a microcell MCAP log: messages (only of `topics`, if given), metadata, attachments.

    Copes with truncated and damaged files (see `LogContents.truncated` and `.problems`); raises
    LogError, naming the file, only if it is missing, empty or not an MCAP file.
    """
    wanted = None if topics is None else frozenset(topics)
    contents = LogContents(source=_source_name(source))
    with open_log_bytes(source) as buf:
        report = ScanReport()
        if len(buf) < len(MAGIC):
            report.truncated_at = len(buf)
            report.problems.append(f"the file is cut inside the MCAP magic ({len(buf)} bytes)")
        else:
            seen = _collect(scan(buf, report, wanted_channel=_wanted(wanted)), contents, wanted)
            _check_count(report, seen, wanted)
    contents.indexed = report.indexed
    contents.profile = report.profile
    contents.truncated = report.truncated_at is not None
    contents.problems[:0] = report.problems
    _check_usable(contents, wanted)
    return contents


def _wanted(wanted: frozenset[str] | None) -> Any:
    if wanted is None:
        return None
    return lambda channel: channel.topic in wanted


def _collect(records: Iterable[Any], contents: LogContents, wanted: frozenset[str] | None) -> int:
    """Decode the scanned records into `contents`; the number of messages of wanted channels seen."""
    schemas: dict[int, Schema] = {}
    channels: dict[int, Channel] = {}
    checks: dict[int, Check | None] = {}  # channel id -> the check of its topic's payloads
    unknown_channel = 0
    seen = 0
    for record in records:
        if isinstance(record, Message):
            channel = channels.get(record.channel_id)
            if channel is None:
                unknown_channel += 1
                seen += wanted is None
                if unknown_channel <= MAX_MESSAGE_PROBLEMS:
                    contents.problems.append(f"message on unknown channel {record.channel_id}")
                continue
            if wanted is not None and channel.topic not in wanted:
                continue
            seen += 1
            if record.channel_id not in checks:
                checks[record.channel_id] = check_for(channel.topic)
            payload, reason = _decode(record.data, channel, checks[record.channel_id])
            if reason is not None:
                _drop(contents, channel.topic, reason)
                continue
            contents.messages.append(LogMessage(channel.topic, record.log_time, payload))
        elif isinstance(record, Channel):
            channels.setdefault(record.id, record)
            schema = schemas.get(record.schema_id)
            if schema is not None and record.topic not in contents.schemas:
                contents.schemas[record.topic] = (schema.name, _schema_dict(schema))
        elif isinstance(record, Schema):
            schemas.setdefault(record.id, record)
        elif isinstance(record, Metadata):
            contents.metadata[record.name] = dict(record.metadata)
        elif isinstance(record, Attachment):
            contents.attachments.append(
                LogAttachment(record.name, record.media_type, bytes(record.data), record.log_time)
            )
    if unknown_channel > MAX_MESSAGE_PROBLEMS:
        contents.problems.append(f"{unknown_channel} messages on unknown channels in all")
    counts = contents.topics
    for topic, (count, first) in contents.dropped.items():
        total = count + counts.get(topic, 0)
        contents.problems.append(f"{topic}: {count} of {total} message{'s' if total != 1 else ''} dropped "
                                 f"as unusable; the first: {first}")
    return seen


def _none(_: str) -> None:
    return None  # NaN, Infinity, -Infinity: logged as null by microcell (strict JSON has no literal for them)


def _decode(data: bytes, channel: Channel, check: Check | None) -> tuple[dict[str, Any], str | None]:
    """The payload of a message and None, or ({}, why it is unusable)."""
    if channel.message_encoding not in ("json", ""):
        return {}, f"message encoding {shown_value(channel.message_encoding)}, not json"
    try:
        payload = json.loads(data, parse_constant=_none)
    except RecursionError:
        return {}, "undecodable: JSON nested too deeply"
    except ValueError as exc:  # UnicodeDecodeError and JSONDecodeError are ValueErrors
        return {}, f"undecodable: {shown_value(str(exc))}"
    if not isinstance(payload, dict):
        return {}, f"undecodable: a JSON {type(payload).__name__}, not an object"
    if data.count(b"[") + data.count(b"{") > MAX_PAYLOAD_DEPTH and _depth(payload) > MAX_PAYLOAD_DEPTH:
        return {}, f"JSON nested more than {MAX_PAYLOAD_DEPTH} deep"
    if check is not None:
        reason = check(payload)
        if reason is not None:
            return {}, f"not as its schema says: {reason.lstrip('.')}"
    return payload, None


def _depth(value: Any) -> int:
    """How deep lists and objects nest in `value` (iterative: `value` may nest deeper than the stack)."""
    deepest = 0
    stack = [(value, 1)]
    while stack:
        item, depth = stack.pop()
        if depth > deepest:
            deepest = depth
            if deepest > MAX_PAYLOAD_DEPTH:
                break
        children = item.values() if isinstance(item, dict) else item if isinstance(item, list) else ()
        stack.extend((child, depth + 1) for child in children if isinstance(child, (dict, list)))
    return deepest


def _drop(contents: LogContents, topic: str, reason: str) -> None:
    count, first = contents.dropped.get(topic, (0, reason))
    contents.dropped[topic] = (count + 1, first)


def _check_usable(contents: LogContents, wanted: frozenset[str] | None) -> None:
    """LogError for a log that cannot answer anything: essential topics all unusable, or no microcell topic."""
    name = printable(contents.source, 300)
    essential = [t for t in ESSENTIAL_TOPICS if wanted is None or t in wanted]
    counts = contents.topics
    if essential and any(t in contents.dropped for t in essential) and not any(counts.get(t) for t in essential):
        lines = "; ".join(f"{t}: {contents.dropped[t][0]} dropped, the first: {contents.dropped[t][1]}"
                          for t in essential if t in contents.dropped)
        raise LogError(f"{name}: no usable {' or '.join(essential)} message, so nothing to analyse ({lines})")
    if wanted is None and (contents.messages or contents.dropped) and not any(
        check_for(topic) is not None for topic in [*counts, *contents.dropped]
    ):
        topics = sorted({*counts, *contents.dropped})
        shown = ", ".join(printable(t, 40) for t in topics[:8]) + (", ..." if len(topics) > 8 else "")
        raise LogError(f"{name}: an MCAP file, but not a microcell log (none of its topics is microcell's: "
                       f"{shown})")


def _schema_dict(schema: Schema) -> dict[str, Any]:
    try:
        parsed = json.loads(schema.data) if schema.encoding == "jsonschema" else {}
    except (ValueError, RecursionError):
        return {}
    return parsed if isinstance(parsed, dict) else {}


def _check_count(report: ScanReport, seen: int, wanted: frozenset[str] | None) -> None:
    """Compare the messages read (kept or dropped) with the count the file's statistics promise."""
    expected = report.message_count_expected
    if wanted is None and expected is not None and expected != seen:
        report.problems.append(f"read {seen} messages of the {expected} the log holds")
