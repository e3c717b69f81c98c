"""The recorder's frame-encoding worker: nothing lost, nothing reordered, close() drains it, errors surface.

Frames are encoded on a worker thread while later messages wait behind them; these tests slow the
encoder down (or hold it at a gate) so that a recorder that wrote a message before the frame ahead of
it, dropped a queued message, or closed without draining, would produce a different file.
"""

from __future__ import annotations

import io
import itertools
import json
import threading
import time
from collections.abc import Callable, Iterator
from typing import Any

import numpy as np
import pytest
from mcap.reader import make_reader

from logs import images
from logs.images import decode_image
from logs.jsonenc import encode
from logs.reader import read_log
from logs.recorder import MAX_PENDING_FRAMES, FrameEncodingError, Recorder
from logs.testing import EXAMPLE_PAYLOADS

Raw = tuple[str, int, int, bytes]  # topic, log time, sequence, data


def _raw(data: bytes) -> list[Raw]:
    """Every message of a finished MCAP in file order, through mcap's own (indexed) reader."""
    reader = make_reader(io.BytesIO(data))
    assert reader.get_summary() is not None
    return [(channel.topic, message.log_time, message.sequence, message.data)
            for _, channel, message in reader.iter_messages(log_time_order=False)]


def _frame(i: int, shape: tuple[int, int] = (96, 128)) -> np.ndarray:
    return np.random.default_rng(i).integers(0, 256, size=shape, dtype=np.uint8)


def _expected_frame_bytes(image: np.ndarray, kind: str, frame_id: str, t: int, roi: list[int] | None) -> bytes:
    """What the recorder must log for a frame, built the slow, obvious way (jsonenc over the payload dict)."""
    if kind == "jpeg":
        payload = images.compressed_image(images.preview_jpeg(image), "jpeg", frame_id, t)
    else:
        payload = images.compressed_image(images.full_png(image), "png", frame_id, t)
    if roi is not None:
        payload["roi_px"] = roi
    return encode(payload)


def _script(recorder: Recorder, n: int = 60) -> list[Raw]:
    """Interleave frames (previews, full frames, crops) with plain messages; the messages expected, in order."""
    expected: list[Raw] = []
    for i in range(n):
        t = 1_000 * (i + 1)
        image = _frame(i)
        step = i % 4
        if step == 0:
            recorder.frame("c1", image, t)
            expected.append(("/camera/c1/preview", t, -1, _expected_frame_bytes(image, "jpeg", "c1", t, None)))
        elif step == 1:
            recorder.frame("c2", image, t, full=True, reason=f"used_by:Leaf{i}", preview=False)
            expected.append(("/camera/c2/full", t, -1,
                             _expected_frame_bytes(image, "png", f"c2:used_by:Leaf{i}", t, None)))
        elif step == 2:
            recorder.frame("c3", image, t, full=True, reason="r", roi_px=(10, 20, 50, 70))
            expected.append(("/camera/c3/preview", t, -1, _expected_frame_bytes(image, "jpeg", "c3", t, None)))
            expected.append(("/camera/c3/full", t, -1,
                             _expected_frame_bytes(image[20:70, 10:50], "png", "c3:r", t, [10, 20, 50, 70])))
        payload = {**EXAMPLE_PAYLOADS["/device"], "tick": i}
        recorder.write("/device", payload, t + 1)
        expected.append(("/device", t + 1, -1, encode(payload)))
    return [(topic, t, seq, data) for seq, (topic, t, _, data) in enumerate(expected)]


@pytest.fixture
def slow_encoder(monkeypatch: pytest.MonkeyPatch) -> Callable[[float], None]:
    """Make every frame take at least `delay_s` (varying a little) on the worker."""

    def install(delay_s: float) -> None:
        jitter = itertools.cycle([1.0, 0.3, 1.7, 0.6])
        for name in ("preview_message", "full_message"):
            original = getattr(images, name)

            def slow(*args: Any, _original: Callable[..., bytes] = original) -> bytes:
                time.sleep(delay_s * next(jitter))
                return _original(*args)

            monkeypatch.setattr(images, name, slow)

    return install


@pytest.fixture
def gate(monkeypatch: pytest.MonkeyPatch) -> Iterator[threading.Event]:
    """Hold every frame's encoding until the returned event is set (set at the end in any case)."""
    event = threading.Event()
    for name in ("preview_message", "full_message"):
        original = getattr(images, name)

        def held(*args: Any, _original: Callable[..., bytes] = original) -> bytes:
            assert event.wait(10.0), "the test never opened the gate"
            return _original(*args)

        monkeypatch.setattr(images, name, held)
    yield event
    event.set()


@pytest.mark.parametrize("delay_s", [0.0, 0.002])
def test_every_message_is_written_once_in_order_with_its_time_and_number(
    slow_encoder: Callable[[float], None], delay_s: float
) -> None:
    slow_encoder(delay_s)
    buf = io.BytesIO()
    with Recorder(buf) as recorder:
        expected = _script(recorder)
    assert _raw(buf.getvalue()) == expected


def test_the_file_does_not_depend_on_how_fast_the_worker_is(slow_encoder: Callable[[float], None]) -> None:
    fast = io.BytesIO()
    with Recorder(fast, wall_time_ns=lambda: 0) as recorder:
        _script(recorder, n=24)
    slow_encoder(0.004)
    slow = io.BytesIO()
    with Recorder(slow, wall_time_ns=lambda: 0) as recorder:
        _script(recorder, n=24)
    # the wall clock stands still, so no flush falls due in either: even the bytes of the file are the same
    assert _raw(slow.getvalue()) == _raw(fast.getvalue())
    assert slow.getvalue() == fast.getvalue()


def test_close_drains_the_queue(gate: threading.Event) -> None:
    buf = io.BytesIO()
    recorder = Recorder(buf)
    expected = _script(recorder, n=6)  # 6 frame messages queued behind the gate: fewer than the queue holds
    assert recorder.messages_written == 0  # everything waits behind the first frame
    threading.Timer(0.2, gate.set).start()
    recorder.close()
    assert _raw(buf.getvalue()) == expected
    contents = read_log(buf.getvalue())
    assert contents.indexed
    assert not contents.truncated


def test_a_full_queue_makes_frame_wait_for_the_oldest(gate: threading.Event) -> None:
    recorder = Recorder(io.BytesIO())
    for i in range(MAX_PENDING_FRAMES):
        recorder.frame("c1", _frame(i), i)  # returns at once: the queue has room
    done = threading.Event()

    def one_more() -> None:
        recorder.frame("c1", _frame(99), 99)
        done.set()

    worker = threading.Thread(target=one_more)
    worker.start()
    assert not done.wait(0.2), "frame() returned with more than MAX_PENDING_FRAMES frames queued"
    gate.set()
    assert done.wait(10.0)
    worker.join()
    assert recorder.messages_written >= 1
    recorder.close()
    assert recorder.messages_written == MAX_PENDING_FRAMES + 1


def test_a_flush_writes_everything_accepted_before_it(slow_encoder: Callable[[float], None]) -> None:
    slow_encoder(0.02)
    buf = io.BytesIO()
    # each clock reading is 0.1 s later, one per message: a flush falls due at the 5th message
    with Recorder(buf, wall_time_ns=itertools.count(0, 100_000_000).__next__, flush_period_s=0.5) as recorder:
        image = _frame(1)
        recorder.frame("c1", image, 10, full=True, reason="used_by:X", preview=False)
        for tick in range(3):
            recorder.write("/device", {**EXAMPLE_PAYLOADS["/device"], "tick": tick}, 20 + tick)
        assert recorder.flushes == 0
        recorder.write("/device", {**EXAMPLE_PAYLOADS["/device"], "tick": 3}, 30)
        assert recorder.flushes == 1
        flushed = buf.getvalue()
    prefix = read_log(flushed)
    assert prefix.truncated  # not finished, but what was flushed reads: the frame and every tick after it
    np.testing.assert_array_equal(decode_image(prefix.payloads("/camera/c1/full")[0]), image)
    assert [p["tick"] for p in prefix.payloads("/device")] == [0, 1, 2, 3]


def test_the_caller_may_change_its_array_once_frame_returns(gate: threading.Event) -> None:
    buf = io.BytesIO()
    image = _frame(5)
    original = image.copy()
    with Recorder(buf) as recorder:
        recorder.frame("c1", image, 1, full=True, reason="used_by:X")
        recorder.frame("c1", image, 2, full=True, reason="used_by:Y", roi_px=(0, 0, 40, 30))
        image[:] = 0  # before the worker has even started on it
        gate.set()
    contents = read_log(buf.getvalue())
    whole, crop = contents.payloads("/camera/c1/full")
    np.testing.assert_array_equal(decode_image(whole), original)
    np.testing.assert_array_equal(decode_image(crop), original[:30, :40])
    assert decode_image(contents.payloads("/camera/c1/preview")[0]).max() > 0


def _break_the_png_encoder(monkeypatch: pytest.MonkeyPatch, gate: threading.Event, error: BaseException) -> None:
    """Lossless frames fail with `error` on the worker, once `gate` is set."""

    def broken(*args: Any) -> bytes:
        assert gate.wait(10.0)
        raise error

    monkeypatch.setattr(images, "full_message", broken)


def test_an_encoding_error_is_logged_in_place_and_raised_by_a_later_call(
    monkeypatch: pytest.MonkeyPatch, gate: threading.Event
) -> None:
    _break_the_png_encoder(monkeypatch, gate, ValueError("OpenCV could not PNG-encode it"))
    buf = io.BytesIO()
    recorder = Recorder(buf)
    recorder.frame("c1", _frame(1), 100, full=True, reason="used_by:X", preview=False)
    gate.set()

    def keep_writing() -> None:
        for tick in range(1000):  # the error comes at the latest with the flush that waits for the frame
            recorder.write("/device", {**EXAMPLE_PAYLOADS["/device"], "tick": tick}, 200 + tick)
            time.sleep(0.001)
        recorder.flush()

    with pytest.raises(FrameEncodingError, match="/camera/c1/full.*OpenCV could not PNG-encode it") as caught:
        keep_writing()
    assert isinstance(caught.value.__cause__, ValueError)
    recorder.write("/device", {**EXAMPLE_PAYLOADS["/device"], "tick": 9_999}, 5_000)  # reported once, then goes on
    recorder.close()
    contents = read_log(buf.getvalue())
    assert contents.indexed
    first = contents.messages[0]
    assert first.topic == "/log"  # in the frame's place
    assert first.log_time_ns == 100
    assert first.payload["level"] == 4
    assert "frame on /camera/c1/full not logged" in first.payload["message"]
    assert contents.payloads("/camera/c1/full") == []
    assert contents.payloads("/device")[-1]["tick"] == 9_999


def test_an_encoding_error_found_by_close_is_raised_after_the_file_is_finished(
    monkeypatch: pytest.MonkeyPatch, gate: threading.Event
) -> None:
    _break_the_png_encoder(monkeypatch, gate, MemoryError("no room for the PNG"))
    buf = io.BytesIO()
    recorder = Recorder(buf)
    recorder.frame("c1", _frame(1), 100, full=True, reason="used_by:X", preview=False)
    recorder.write("/device", EXAMPLE_PAYLOADS["/device"], 101)
    gate.set()
    with pytest.raises(FrameEncodingError, match="no room for the PNG"):
        recorder.close()
    assert recorder.closed
    contents = read_log(buf.getvalue())
    assert contents.indexed
    assert [m.topic for m in contents.messages] == ["/log", "/device"]


@pytest.mark.parametrize("encoded_before_the_end", [True, False])
def test_an_error_while_the_run_is_ending_does_not_hide_the_runs_own_exception(
    monkeypatch: pytest.MonkeyPatch, gate: threading.Event, encoded_before_the_end: bool
) -> None:
    def broken(*args: Any) -> bytes:
        assert gate.wait(10.0)
        raise ValueError("bad frame")

    monkeypatch.setattr(images, "preview_message", broken)
    buf = io.BytesIO()

    def crashing_run() -> None:
        with Recorder(buf) as recorder:
            recorder.frame("c1", _frame(1), 100)
            if encoded_before_the_end:  # found by the FATAL message's write, else by close()
                gate.set()
                time.sleep(0.05)
            else:
                threading.Timer(0.05, gate.set).start()
            raise KeyError("stage W4 stalled")

    with pytest.raises(KeyError, match="stage W4 stalled"):
        crashing_run()
    contents = read_log(buf.getvalue())
    assert contents.indexed
    logged = contents.payloads("/log")
    assert any("not logged" in p["message"] for p in logged)
    assert any(p["level"] == 5 and "stage W4 stalled" in p["message"] for p in logged)


def test_frame_checks_its_arguments_at_once() -> None:
    with Recorder(io.BytesIO()) as recorder:
        with pytest.raises(ValueError, match="non-empty"):
            recorder.frame("c1", _frame(1), 1, full=True, roi_px=(500, 500, 600, 600))  # off the image
        with pytest.raises(ValueError, match="camera name"):
            recorder.frame("c 1", _frame(1), 1)
    with pytest.raises(ValueError, match="closed"):
        recorder.frame("c1", _frame(1), 2)


def test_a_crop_that_starts_off_the_image_says_where_it_lies() -> None:
    buf = io.BytesIO()
    image = _frame(3)
    with Recorder(buf) as recorder:
        recorder.frame("c1", image, 1, full=True, reason="used_by:X", preview=False, roi_px=(-10, -5, 30, 20))
    (full,) = read_log(buf.getvalue()).payloads("/camera/c1/full")
    assert full["roi_px"] == [0, 0, 30, 20]
    np.testing.assert_array_equal(decode_image(full), image[:20, :30])


def test_the_fast_frame_json_is_what_jsonenc_writes() -> None:
    data = bytes(range(256)) * 3
    for roi in (None, [1, 2, 3, 4]):
        for frame_id in ("c1", "c1:used_by:Leaf", 'odd"id\u00e9'):
            payload = images.compressed_image(data, "png", frame_id, 1_234_567_890_123)
            if roi is not None:
                payload["roi_px"] = roi
            fast = images.compressed_image_json(data, "png", frame_id, 1_234_567_890_123, roi)
            assert fast == encode(payload)
            assert json.loads(fast) == payload


def test_a_simulated_crash_stops_the_worker_and_drops_the_queue(gate: threading.Event) -> None:
    recorder = Recorder(io.BytesIO())
    recorder.frame("c1", _frame(1), 1)
    recorder._simulate_crash()
    gate.set()
    assert recorder.closed
    assert recorder._encoder is None
    with pytest.raises(ValueError, match="closed"):
        recorder.write("/device", EXAMPLE_PAYLOADS["/device"], 2)
