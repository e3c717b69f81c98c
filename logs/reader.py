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
import math
import mmap
import os
from collections.abc import Callable, Iterable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field
from typing import IO, Any

from mcap.records import Attachment, Channel, Message, Metadata, Schema

from logs.scan import MAGIC, ScanReport, scan
from logs.schemas import CAMERA_TOPIC, FOXGLOVE_COMPRESSED_IMAGE, TOPIC_SCHEMAS, JsonSchema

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
        try:
            with open(source, "rb") as file:
                size = os.fstat(file.fileno()).st_size
                if size == 0:
                    raise LogError(f"{name}: the file is empty (0 bytes), not an MCAP log")
                # A map, not a read: a topic-filtered read of an indexed log touches only its chunks.
                with mmap.mmap(file.fileno(), 0, access=mmap.ACCESS_READ) as mapped:
                    _check_magic(name, mapped[: len(MAGIC)], size)
                    yield mapped  # type: ignore[misc]  # an mmap slices to bytes like bytes does
        except OSError as exc:
            raise LogError(f"{name}: cannot read the file: {exc.strerror or exc}") from exc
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
        return {}, f"message encoding {_shown(channel.message_encoding)}, not json"
    try:
        payload = json.loads(data, parse_constant=_none)
    except RecursionError:
        return {}, "undecodable: JSON nested too deeply"
    except ValueError as exc:  # UnicodeDecodeError and JSONDecodeError are ValueErrors
        return {}, f"undecodable: {_shown(str(exc))}"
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
    name = _printable(contents.source, 300)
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
        shown = ", ".join(_printable(t, 40) for t in topics[:8]) + (", ..." if len(topics) > 8 else "")
        raise LogError(f"{name}: an MCAP file, but not a microcell log (none of its topics is microcell's: "
                       f"{shown})")


# --- checking a payload against its topic's schema ---------------------------------------------------
# A small structural check of the JSON-schema keywords logs.schemas uses (type, properties, required,
# additionalProperties as a schema, items, minItems, maxItems, enum, const, oneOf, minimum, maximum),
# compiled once per schema into closures. A check returns None, or the path and reason of the first
# mismatch (".nodes[3].id: expected a string, got 5"). `additionalProperties: false` is not enforced: a
# field the analysis does not know does not make a message unusable.

Check = Callable[[Any], "str | None"]

_TYPE_NAMES = {"object": "an object", "array": "an array", "string": "a string", "integer": "an integer",
               "number": "a number", "boolean": "a boolean", "null": "null"}
# The Python classes json.loads gives for each JSON type (bool is no integer here, as in JSON).
_TYPE_CLASSES: dict[str, tuple[type, ...]] = {
    "object": (dict,), "array": (list,), "string": (str,), "integer": (int,), "number": (int, float),
    "boolean": (bool,), "null": (type(None),),
}


def _type_check(names: tuple[str, ...]) -> Check:
    """The check of a `type` keyword: the value's class among those of `names` (+ the JSON number rules)."""
    classes = frozenset(c for n in names for c in _TYPE_CLASSES.get(n, ()))
    integral_floats = "integer" in names and "number" not in names  # 3.0 is an integer in JSON schema
    expected = " or ".join(_TYPE_NAMES.get(n, n) for n in names)
    if any(n not in _TYPE_CLASSES for n in names):
        return lambda value: None  # a type this check does not know: let it through

    def check_type(value: Any) -> str | None:
        cls = value.__class__
        if cls in classes:
            if cls is not float or math.isfinite(value):
                return None
        elif cls is float and integral_floats and value.is_integer():
            return None
        return f": expected {expected}, got {_shown(value)}"

    return check_type


def _shown(value: Any, limit: int = 40) -> str:
    """A short description of a JSON value for a reason: a scalar itself, a container by its size."""
    if isinstance(value, dict):
        return f"an object of {len(value)} field{'s' if len(value) != 1 else ''}"
    if isinstance(value, list):
        return f"an array of {len(value)} item{'s' if len(value) != 1 else ''}"
    return _printable(repr(value), limit)


def _printable(text: str, limit: int) -> str:
    """One line, no control characters, at most `limit` characters (the input may hold anything)."""
    shown = "".join(c if c.isprintable() else repr(c)[1:-1] for c in text[: limit * 2])
    return shown if len(shown) <= limit else shown[:limit] + "..."


def _sure_classes(schema: JsonSchema) -> frozenset[type]:
    """The classes of a value that pass `schema` whatever the value, when `schema` has only a `type`."""
    kinds = schema.get("type")
    if set(schema) != {"type"} or not isinstance(kinds, (str, list)):
        return frozenset()
    names = (kinds,) if isinstance(kinds, str) else tuple(kinds)
    return frozenset(c for n in names for c in _TYPE_CLASSES.get(n, ()) if c is not float)


def _let_through(value: Any) -> str | None:
    return None


def compile_check(schema: JsonSchema) -> Check:
    """A function that checks a decoded JSON value against `schema` (see above)."""
    steps: list[Check] = []
    kinds = schema.get("type")
    if kinds is not None:
        steps.append(_type_check((kinds,) if isinstance(kinds, str) else tuple(kinds)))
    if "enum" in schema or "const" in schema:
        allowed = tuple(schema["enum"]) if "enum" in schema else (schema["const"],)

        def check_enum(value: Any) -> str | None:
            if any(value == a and type(value) is type(a) for a in allowed):
                return None
            return f": expected one of {', '.join(map(repr, allowed))}, got {_shown(value)}"

        steps.append(check_enum)
    if "oneOf" in schema:  # as anyOf: enough for the alternatives logs.schemas uses (consts)
        options = [compile_check(option) for option in schema["oneOf"]]

        def check_options(value: Any) -> str | None:
            if any(option(value) is None for option in options):
                return None
            return f": none of the allowed alternatives, got {_shown(value)}"

        steps.append(check_options)
    if "minimum" in schema or "maximum" in schema:
        low, high = schema.get("minimum"), schema.get("maximum")

        def check_range(value: Any) -> str | None:
            if value.__class__ not in (int, float):
                return None
            if (low is not None and value < low) or (high is not None and value > high):
                return f": expected a value in [{low}, {high}], got {_shown(value)}"
            return None

        steps.append(check_range)
    properties = {name: compile_check(sub) for name, sub in schema.get("properties", {}).items()}
    required = tuple(schema.get("required", ()))
    extra = schema.get("additionalProperties")
    extra_check = compile_check(extra) if isinstance(extra, dict) else None
    if properties or required or extra_check is not None:
        # (name, the classes that pass at once, the full check): a string field costs one set lookup
        listed = tuple((name, _sure_classes(schema["properties"][name]), check) for name, check in properties.items())
        unlisted = extra_check

        def check_object(value: Any) -> str | None:
            if value.__class__ is not dict:
                return None
            for name in required:
                if name not in value:
                    return f": the field {name!r} is missing"
            for name, sure, check in listed:
                if name in value:
                    item = value[name]
                    if item.__class__ in sure:
                        continue
                    error = check(item)
                    if error is not None:
                        return f".{name}{error}"
            if unlisted is not None:
                for name, item in value.items():
                    if name not in properties:
                        error = unlisted(item)
                        if error is not None:
                            return f".{_printable(str(name), 40)}{error}"
            return None

        steps.append(check_object)
    items = compile_check(schema["items"]) if isinstance(schema.get("items"), dict) else None
    min_items, max_items = schema.get("minItems"), schema.get("maxItems")
    if items is not None or min_items is not None or max_items is not None:
        each = items if items is not _let_through else None

        def check_array(value: Any) -> str | None:
            if value.__class__ is not list:
                return None
            if (min_items is not None and len(value) < min_items) or (
                max_items is not None and len(value) > max_items
            ):
                return f": expected {min_items}..{max_items} items, got {len(value)}"
            if each is not None:
                for index, item in enumerate(value):
                    error = each(item)
                    if error is not None:
                        return f"[{index}]{error}"
            return None

        steps.append(check_array)
    if not steps:
        return _let_through
    if len(steps) == 1:
        return steps[0]
    if len(steps) == 2:
        first, second = steps

        def check_two(value: Any) -> str | None:
            error = first(value)
            return error if error is not None else second(value)

        return check_two

    def check_all(value: Any) -> str | None:
        for step in steps:
            error = step(value)
            if error is not None:
                return error
        return None

    return check_all


_CHECKS: dict[str, Check] = {}


def check_for(topic: str) -> Check | None:
    """The payload check of a microcell topic (compiled on first use), None for a topic microcell does not log."""
    check = _CHECKS.get(topic)
    if check is None:
        schema = TOPIC_SCHEMAS.get(topic)
        if schema is None and CAMERA_TOPIC.match(topic):
            schema = FOXGLOVE_COMPRESSED_IMAGE
        if schema is None:
            return None
        check = _CHECKS[topic] = compile_check(schema)
    return check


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
