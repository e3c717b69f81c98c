"""The tick recorder: owns one MCAP writer from `start` to `finish`, for one run.

Hot path: `write()` is called a few times per tick, so it does only json.dumps, one dict lookup
and one clock read; channels and schemas are registered once, on a topic's first message.
Durability: a chunk is closed and the stream flushed whenever a second of wall time has passed
since the last flush, so a crash loses at most about that. Used as a context manager the file is
finished on every path; on an exception a FATAL `/log` message records what ended the run.
"""

from __future__ import annotations

import io
import json
import logging
import os
import time
import traceback
from collections.abc import Callable, Mapping
from types import TracebackType
from typing import IO, Any, Self

import numpy as np
from mcap.writer import CompressionType, Writer

from logs import images
from logs.jsonenc import encode
from logs.schemas import LOG_LEVELS, camera_topic, schema_for

_log = logging.getLogger(__name__)

NS_PER_S = 1_000_000_000
PROFILE = "microcell"
LIBRARY = "microcell.logs"
# Big enough that chunks are closed by the wall-time flush, not by size, in a normal run;
# a full-size PNG frame (about 1 MB) still gets a chunk of its own.
CHUNK_SIZE_BYTES = 1024 * 1024


class Recorder:
    """Writes one microcell run to an MCAP file or binary stream (zstd chunks, JSON messages).

    `target` is a path (the recorder opens and closes the file) or a writable binary stream
    (the recorder finishes the MCAP in it but leaves it open). `wall_time_ns` is the wall clock
    used only to pace flushes, injectable so tests can drive it. One thread writes: the recorder
    takes no locks, to keep the hot path cheap.
    """

    def __init__(
        self,
        target: str | os.PathLike[str] | IO[bytes],
        *,
        profile: str = PROFILE,
        flush_period_s: float = 0.5,
        wall_time_ns: Callable[[], int] = time.time_ns,
        chunk_size_bytes: int = CHUNK_SIZE_BYTES,
    ) -> None:
        if not flush_period_s > 0.0:
            raise ValueError(f"Expected a positive flush period in seconds, got {flush_period_s!r}")
        self._owned_file: IO[bytes] | None = None
        self._buffer: io.BufferedWriter | None = None
        if isinstance(target, (str, os.PathLike)):
            self._owned_file = open(target, "wb")  # noqa: SIM115 - closed in close()
            stream: IO[bytes] = self._owned_file
        elif isinstance(target, io.RawIOBase):
            # Buffer it ourselves (mcap would, out of our reach) so close() can flush and detach the
            # buffer without closing the caller's stream.
            self._buffer = io.BufferedWriter(target)
            stream = self._buffer
        else:
            stream = target
        self._stream = stream
        try:
            self._writer = Writer(stream, chunk_size=chunk_size_bytes, compression=CompressionType.ZSTD)
            self._writer.start(profile=profile, library=LIBRARY)
        except BaseException:
            if self._owned_file is not None:
                self._owned_file.close()
            raise
        self._wall_time_ns = wall_time_ns
        self._flush_period_ns = round(flush_period_s * NS_PER_S)
        self._last_flush_ns = wall_time_ns()
        self._channels: dict[str, int] = {}
        self._schemas: dict[str, int] = {}
        self._last_log_time_ns = 0
        self._closed = False
        self.messages_written = 0
        self.flushes = 0

    # --- context manager -------------------------------------------------------------------

    def __enter__(self) -> Self:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        if exc is not None and not self._closed:
            self._record_exception(exc)
        self.close()

    # --- writing ---------------------------------------------------------------------------

    def _channel(self, topic: str) -> int:
        """The channel id of `topic`, registering its schema and channel on first use."""
        channel_id = self._channels.get(topic)
        if channel_id is None:
            schema_name, schema = schema_for(topic)
            schema_id = self._schemas.get(schema_name)
            if schema_id is None:
                schema_id = self._writer.register_schema(
                    name=schema_name, encoding="jsonschema", data=json.dumps(schema).encode()
                )
                self._schemas[schema_name] = schema_id
            channel_id = self._writer.register_channel(
                topic=topic, message_encoding="json", schema_id=schema_id
            )
            self._channels[topic] = channel_id
        return channel_id

    def write(self, topic: str, payload: Mapping[str, Any], log_time_ns: int) -> None:
        """Log `payload` (a JSON-able dict, numpy allowed, NaN/inf -> null) on `topic` at `log_time_ns`."""
        self._write_bytes(topic, encode(payload), log_time_ns)

    def _write_bytes(self, topic: str, data: bytes, log_time_ns: int) -> None:
        if self._closed:
            raise ValueError(f"Cannot write {topic!r}: the recorder is closed")
        channel_id = self._channel(topic)
        self._writer.add_message(
            channel_id=channel_id,
            log_time=log_time_ns,
            data=data,
            publish_time=log_time_ns,
            # file-wide message number: a gap seen by a reader means lost messages
            sequence=self.messages_written & 0xFFFF_FFFF,
        )
        self.messages_written += 1
        if log_time_ns > self._last_log_time_ns:
            self._last_log_time_ns = log_time_ns
        self.flush_if_due()

    def frame(
        self,
        camera: str,
        image: np.ndarray,
        log_time_ns: int,
        *,
        full: bool = False,
        reason: str = "",
        preview: bool = True,
        roi_px: tuple[int, int, int, int] | None = None,
    ) -> None:
        """Log a camera frame (rows, cols) uint8: a ~320 px JPEG preview (unless `preview` is False) and,
        if `full`, a lossless PNG.

        The full frame's frame_id is "<camera>:<reason>" (just "<camera>" without a reason), so a
        replay can tell why it was kept ("used_by:FindCentreA", "before_failure", ...). With `roi_px`
        = (u0, v0, u1, v1) only that window is kept, and the payload's `roi_px` says where it lies, so
        perception can be re-run on it in full-image pixel coordinates.
        """
        if preview:
            preview_payload = images.compressed_image(images.preview_jpeg(image), "jpeg", camera, log_time_ns)
            self._write_bytes(camera_topic(camera, full=False), encode(preview_payload), log_time_ns)
        if full:
            frame_id = f"{camera}:{reason}" if reason else camera
            kept = image
            if roi_px is not None:
                u0, v0, u1, v1 = (int(c) for c in roi_px)
                kept = image[max(v0, 0):v1, max(u0, 0):u1]
            full_frame = images.compressed_image(images.full_png(kept), "png", frame_id, log_time_ns)
            if roi_px is not None:
                full_frame["roi_px"] = [max(int(roi_px[0]), 0), max(int(roi_px[1]), 0),
                                        int(roi_px[0]) + kept.shape[1], int(roi_px[1]) + kept.shape[0]]
            self._write_bytes(camera_topic(camera, full=True), encode(full_frame), log_time_ns)

    def log(
        self,
        level: str | int,
        message: str,
        log_time_ns: int,
        *,
        name: str = "",
        file: str = "",
        line: int = 0,
    ) -> None:
        """Log a text message on `/log` (foxglove.Log); `level` is DEBUG/INFO/WARNING/ERROR/FATAL or 1..5."""
        level_value = LOG_LEVELS.get(level.upper(), 0) if isinstance(level, str) else int(level)
        if not 1 <= level_value <= 5:
            raise ValueError(f"Expected a log level DEBUG..FATAL or 1..5, got {level!r}")
        payload = {
            "timestamp": images.foxglove_time(log_time_ns),
            "level": level_value,
            "message": message,
            "name": name,
            "file": file,
            "line": max(int(line), 0),
        }
        self.write("/log", payload, log_time_ns)

    def metadata(self, name: str, data: Mapping[str, str]) -> None:
        """Write a metadata record `name` (e.g. "microcell", "config", "calibration") of str -> str."""
        if self._closed:
            raise ValueError(f"Cannot write metadata {name!r}: the recorder is closed")
        bad = {
            k: type(v).__name__ for k, v in data.items() if not isinstance(k, str) or not isinstance(v, str)
        }
        if bad:
            raise ValueError(f"Expected metadata {name!r} of str -> str, got non-str values for {bad}")
        self._writer.add_metadata(name=name, data=dict(data))

    def attachment(self, name: str, media_type: str, data: bytes, log_time_ns: int = 0) -> None:
        """Attach a file (e.g. "config.toml", "application/toml") to the log."""
        if self._closed:
            raise ValueError(f"Cannot attach {name!r}: the recorder is closed")
        self._writer.add_attachment(
            create_time=log_time_ns, log_time=log_time_ns, name=name, media_type=media_type, data=bytes(data)
        )

    # --- durability ------------------------------------------------------------------------

    def flush_if_due(self) -> bool:
        """Flush if `flush_period_s` of wall time has passed since the last flush; True if it flushed.

        `write()` calls this; a runner that may go a long time without writing can call it each tick.
        """
        now_ns = self._wall_time_ns()
        if now_ns - self._last_flush_ns < self._flush_period_ns:
            return False
        self.flush()
        return True

    def flush(self) -> None:
        """Close the chunk in progress and push everything written so far to the OS."""
        if self._closed:
            return
        # The clock before the flush: the next one is due a period after this data reached the OS.
        started_ns = self._wall_time_ns()
        self._writer.flush()
        self._last_flush_ns = started_ns
        self.flushes += 1

    def close(self) -> None:
        """Finish the MCAP (indexes, summary, footer) and close the file if the recorder opened it.

        Idempotent; a failure while finishing still closes the file.
        """
        if self._closed:
            return
        self._closed = True
        try:
            self._writer.finish()
            self._stream.flush()
        finally:
            if self._owned_file is not None:
                self._owned_file.close()
            if self._buffer is not None:
                self._buffer.detach()

    def _simulate_crash(self) -> None:
        """For tests (logs.testing): stop as a killed process would, leaving the file unfinished."""
        self._closed = True
        if self._owned_file is not None:
            self._owned_file.close()
        if self._buffer is not None:
            self._buffer.detach()

    @property
    def closed(self) -> bool:
        """True once `close()` has run."""
        return self._closed

    def _record_exception(self, exc: BaseException) -> None:
        """Log the exception that is ending the run as a FATAL /log message, never raising."""
        try:
            frames = traceback.extract_tb(exc.__traceback__)
            where = frames[-1] if frames else None
            self.log(
                "FATAL",
                f"run ended by {type(exc).__name__}: {exc}",
                self._last_log_time_ns,
                name=__name__,
                file=where.filename if where else "",
                line=(where.lineno or 0) if where else 0,
            )
        except Exception:  # the original exception matters more than this note about it
            _log.exception("could not log the exception that ended the run")
