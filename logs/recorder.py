"""The tick recorder: owns one MCAP writer from `start` to `finish`, for one run.

Hot path: `write()` is called a few times per tick, so it does only json.dumps, one dict lookup
and one clock read; channels and schemas are registered once, on a topic's first message.
Frames: `frame()` checks the image, copies it (or its crop) and hands the JPEG/PNG encoding to one
worker thread (OpenCV releases the GIL, so on a second core it overlaps the run); the message waits
in a queue, in order, and every later message queues behind it, so the file holds the same messages
in the same order with the same log times and sequence numbers as if each had been written at once:
the log's content does not depend on the thread's timing. The queue is bounded (MAX_PENDING_FRAMES
frames being encoded); a frame the worker could not encode is replaced in its place by an ERROR
`/log` message and the error is raised by the recorder's next call (close() at the latest).
Durability: whenever `flush_period_s` of wall time has passed since the last flush started, the
queue is drained, the chunk closed and the stream flushed, so a crash loses at most about a period.
Used as a context manager the file is finished on every path (closing drains the queue); on an
exception a FATAL `/log` message records what ended the run.
"""

from __future__ import annotations

import collections
import io
import json
import logging
import os
import time
import traceback
from collections.abc import Callable, Mapping, Sequence
from concurrent.futures import Future, ThreadPoolExecutor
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
# Frames queued for (or in) encoding before a frame() call waits for the oldest: bounds the memory
# held (a copy of each frame) and how far the written log can fall behind the calls.
MAX_PENDING_FRAMES = 8


class FrameEncodingError(RuntimeError):
    """A camera frame the recorder's worker thread could not encode (raised on the writing thread)."""


# One message waiting in order: topic, its JSON bytes (or the worker's future of them), log time ns.
_Queued = tuple[str, bytes | Future[bytes], int]


class Recorder:
    """Writes one microcell run to an MCAP file or binary stream (zstd chunks, JSON messages).

    `target` is a path (the recorder opens and closes the file) or a writable binary stream
    (the recorder finishes the MCAP in it but leaves it open). `wall_time_ns` is the wall clock
    used only to pace flushes, injectable so tests can drive it. One thread writes: the recorder
    takes no locks, to keep the hot path cheap; its worker thread only encodes private copies of
    frames and never touches the writer.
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
        # Messages accepted but not yet handed to the writer: non-empty only while a frame is queued.
        self._queue: collections.deque[_Queued] = collections.deque()
        self._frames_queued = 0
        self._encoder: ThreadPoolExecutor | None = None  # started by the first frame
        self._error: FrameEncodingError | None = None  # to raise on the writing thread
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
        if exc is None:
            self.close()
            return
        if not self._closed:
            self._record_exception(exc)
        try:
            self.close()
        except FrameEncodingError:
            # the exception ending the run matters more; the lost frame is in the log as an ERROR
            _log.exception("a frame could not be logged")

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
        self._accept(topic, encode(payload), log_time_ns)
        self._raise_error()

    def _accept(self, topic: str, data: bytes | Future[bytes], log_time_ns: int) -> None:
        """Take one message: written at once, or queued behind a frame still being encoded."""
        if self._closed:
            raise ValueError(f"Cannot write {topic!r}: the recorder is closed")
        if topic not in self._channels:
            schema_for(topic)  # an unknown topic is refused now, not when the message reaches the writer
        if log_time_ns > self._last_log_time_ns:
            self._last_log_time_ns = log_time_ns
        if self._queue or isinstance(data, Future):
            self._queue.append((topic, data, log_time_ns))
            if isinstance(data, Future):
                self._frames_queued += 1
            self._write_queued(MAX_PENDING_FRAMES)
        else:
            self._add(topic, data, log_time_ns)
        self._flush_if_due()

    def _add(self, topic: str, data: bytes, log_time_ns: int) -> None:
        """Hand one message to the MCAP writer (in the open chunk), numbered in file order."""
        self._writer.add_message(
            channel_id=self._channel(topic),
            log_time=log_time_ns,
            data=data,
            publish_time=log_time_ns,
            # file-wide message number: a gap seen by a reader means lost messages
            sequence=self.messages_written & 0xFFFF_FFFF,
        )
        self.messages_written += 1

    def _write_queued(self, max_frames_left: int) -> None:
        """Write queued messages in order, up to the first frame still being encoded once no more than
        `max_frames_left` frames are left; waits for the oldest frames while more are (0: drain all)."""
        queue = self._queue
        while queue:
            topic, data, log_time_ns = queue[0]
            if isinstance(data, Future):
                if not data.done() and self._frames_queued <= max_frames_left:
                    return
                try:
                    encoded = data.result()
                except Exception as error:  # noqa: BLE001 - kept, said in the log, raised by the caller
                    queue.popleft()
                    self._frames_queued -= 1
                    self._frame_failed(topic, log_time_ns, error)
                    continue
                queue.popleft()
                self._frames_queued -= 1
                self._add(topic, encoded, log_time_ns)
            else:
                queue.popleft()
                self._add(topic, data, log_time_ns)

    def _frame_failed(self, topic: str, log_time_ns: int, error: Exception) -> None:
        """In the lost frame's place an ERROR /log message; the error is raised by the next call."""
        what = f"{type(error).__name__}: {error}"
        note = {"timestamp": images.foxglove_time(log_time_ns), "level": LOG_LEVELS["ERROR"],
                "message": f"frame on {topic} not logged: could not encode it ({what})",
                "name": __name__, "file": "", "line": 0}
        self._add("/log", encode(note), log_time_ns)
        if self._error is None:
            self._error = FrameEncodingError(f"Could not encode the frame on {topic} at {log_time_ns} ns: {what}")
            self._error.__cause__ = error

    def _raise_error(self) -> None:
        error, self._error = self._error, None
        if error is not None:
            raise error

    def _encode_later(self, encoder: Callable[..., bytes], *args: Any) -> Future[bytes]:
        if self._encoder is None:
            self._encoder = ThreadPoolExecutor(max_workers=1, thread_name_prefix="recorder-encode")
        return self._encoder.submit(encoder, *args)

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
        if self._closed:
            raise ValueError(f"Cannot log a frame of {camera!r}: the recorder is closed")
        images.check_image(image)
        preview_topic = camera_topic(camera, full=False)
        # The worker encodes copies: the caller may reuse or change its array as soon as this returns.
        snapshot = np.array(image, order="C") if preview or (full and roi_px is None) else None
        full_job: tuple[str, np.ndarray, Sequence[int] | None] | None = None
        if full:
            frame_id = f"{camera}:{reason}" if reason else camera
            if roi_px is None:
                assert snapshot is not None
                full_job = (frame_id, snapshot, None)
            else:
                u0, v0, u1, v1 = (max(int(c), 0) for c in roi_px)
                crop = image[v0:v1, u0:u1]
                images.check_image(crop)  # a window off the image is refused here, as an empty crop
                full_job = (frame_id, np.array(crop, order="C"), (u0, v0, u0 + crop.shape[1], v0 + crop.shape[0]))
        if preview:
            assert snapshot is not None
            self._accept(preview_topic, self._encode_later(images.preview_message, snapshot, camera, log_time_ns),
                         log_time_ns)
        if full_job is not None:
            frame_id, kept, roi = full_job
            self._accept(camera_topic(camera, full=True),
                         self._encode_later(images.full_message, kept, frame_id, log_time_ns, roi), log_time_ns)
        self._raise_error()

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
        flushed = self._flush_if_due()
        self._raise_error()
        return flushed

    def _flush_if_due(self) -> bool:
        now_ns = self._wall_time_ns()
        if now_ns - self._last_flush_ns < self._flush_period_ns:
            return False
        self._flush()
        return True

    def flush(self) -> None:
        """Write every message accepted so far (waiting for frames being encoded), close the chunk in
        progress and push it all to the OS."""
        self._flush()
        self._raise_error()

    def _flush(self) -> None:
        if self._closed:
            return
        # The clock before the flush: the next one is due a period after this data reached the OS.
        started_ns = self._wall_time_ns()
        self._write_queued(0)
        self._writer.flush()
        self._last_flush_ns = started_ns
        self.flushes += 1

    def close(self) -> None:
        """Write what is queued (waiting for the frames being encoded), finish the MCAP (indexes, summary,
        footer) and close the file if the recorder opened it.

        Idempotent; a failure while finishing still closes the file. A frame that could not be encoded
        and was not yet reported is raised here, after the file is finished.
        """
        if self._closed:
            return
        try:
            self._write_queued(0)
        finally:
            self._closed = True
            try:
                self._writer.finish()
                self._stream.flush()
            finally:
                self._stop_encoder(cancel=False)
                if self._owned_file is not None:
                    self._owned_file.close()
                if self._buffer is not None:
                    self._buffer.detach()
        self._raise_error()

    def _stop_encoder(self, *, cancel: bool) -> None:
        if self._encoder is not None:
            self._encoder.shutdown(wait=not cancel, cancel_futures=cancel)
            self._encoder = None

    def _simulate_crash(self) -> None:
        """For tests (logs.testing): stop as a killed process would, leaving the file unfinished (and
        whatever was still queued unwritten)."""
        self._closed = True
        self._stop_encoder(cancel=True)
        self._queue.clear()
        self._frames_queued = 0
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
        except FrameEncodingError:  # the FATAL message is written; the frame's error is in the log too
            _log.exception("a frame could not be logged")
        except Exception:  # the original exception matters more than this note about it
            _log.exception("could not log the exception that ended the run")
