"""The recorder writes valid, indexed, schema-conforming MCAP on every path."""

from __future__ import annotations

import io
import itertools
import json
from pathlib import Path

import jsonschema
import numpy as np
import pytest
from mcap.reader import make_reader

from logs.images import decode_image, frame_camera_and_reason
from logs.reader import read_log
from logs.recorder import Recorder
from logs.testing import EXAMPLE_PAYLOADS


def _clock(step_ns: int) -> object:
    return itertools.count(0, step_ns).__next__


def _write_examples(recorder: Recorder) -> None:
    for i, (topic, payload) in enumerate(EXAMPLE_PAYLOADS.items()):
        recorder.write(topic, payload, 1_000 + i)


def test_round_trip_through_bytesio() -> None:
    buf = io.BytesIO()
    with Recorder(buf) as recorder:
        _write_examples(recorder)
        recorder.metadata("microcell", {"version": "0.1.0", "seed": "3", "git_revision": "abc"})
        recorder.attachment("config.toml", "application/toml", b"seed = 3\n")
    assert not buf.closed  # a caller's stream is finished but left open
    contents = read_log(buf.getvalue())
    assert contents.indexed
    assert not contents.truncated
    assert contents.problems == []
    assert contents.profile == "microcell"
    assert [(m.topic, m.payload) for m in contents.messages] == list(EXAMPLE_PAYLOADS.items())
    assert [m.log_time_ns for m in contents.messages] == list(range(1_000, 1_000 + len(EXAMPLE_PAYLOADS)))
    assert contents.metadata == {"microcell": {"version": "0.1.0", "seed": "3", "git_revision": "abc"}}
    assert contents.attachment("config.toml").data == b"seed = 3\n"


def test_round_trip_through_a_file_and_mcaps_own_reader(tmp_path: Path) -> None:
    path = tmp_path / "run.mcap"
    with Recorder(path) as recorder:
        _write_examples(recorder)
    with path.open("rb") as file:
        reader = make_reader(file)
        summary = reader.get_summary()
        assert summary is not None
        messages = list(reader.iter_messages())
    assert len(messages) == len(EXAMPLE_PAYLOADS)
    assert {ch.topic for ch in summary.channels.values()} == set(EXAMPLE_PAYLOADS)
    for schema, channel, message in messages:
        assert channel.message_encoding == "json"
        assert schema is not None
        assert schema.encoding == "jsonschema"
        jsonschema.validate(json.loads(message.data), json.loads(schema.data))
    assert all(c.compression == "zstd" for c in summary.chunk_indexes)


def test_an_unbuffered_stream_is_finished_and_left_open(tmp_path: Path) -> None:
    path = tmp_path / "raw.mcap"
    with path.open("wb", buffering=0) as raw:
        with Recorder(raw) as recorder:
            _write_examples(recorder)
        assert not raw.closed
    contents = read_log(path)
    assert contents.indexed
    assert len(contents.messages) == len(EXAMPLE_PAYLOADS)


def test_channels_are_registered_on_first_use_only() -> None:
    buf = io.BytesIO()
    with Recorder(buf) as recorder:
        for tick in range(3):
            recorder.write("/device", {**EXAMPLE_PAYLOADS["/device"], "tick": tick}, tick)
    summary = make_reader(io.BytesIO(buf.getvalue())).get_summary()
    assert summary is not None
    assert [c.topic for c in summary.channels.values()] == ["/device"]
    assert len(summary.schemas) == 1


def test_numpy_and_nan_payloads_are_written_as_valid_json() -> None:
    buf = io.BytesIO()
    payload = {**EXAMPLE_PAYLOADS["/controller"], "error": np.array([np.nan, 0.5]), "period": np.int64(4)}
    with Recorder(buf) as recorder:
        recorder.write("/controller", payload, 5)
    (message,) = read_log(buf.getvalue()).messages
    assert message.payload["error"] == [None, 0.5]
    assert message.payload["period"] == 4


def test_frames_give_small_previews_and_lossless_full_frames() -> None:
    rng = np.random.default_rng(1)
    image = rng.integers(0, 256, size=(1024, 1280), dtype=np.uint8)
    buf = io.BytesIO()
    with Recorder(buf) as recorder:
        recorder.frame("top", image, 10)
        recorder.frame("top", image, 20, full=True, reason="used_by:FineCentre")
    contents = read_log(buf.getvalue())
    previews = contents.payloads("/camera/top/preview")
    (full,) = contents.payloads("/camera/top/full")
    assert len(previews) == 2
    assert all(p["format"] == "jpeg" for p in previews)
    assert decode_image(previews[0]).shape == (256, 320)
    assert full["format"] == "png"
    assert full["timestamp"] == {"sec": 0, "nsec": 20}
    assert frame_camera_and_reason(full) == ("top", "used_by:FineCentre")
    np.testing.assert_array_equal(decode_image(full), image)


@pytest.mark.parametrize(
    "image", [np.zeros((4, 4, 3), np.uint8), np.zeros((4, 4), np.float32), np.zeros((0, 5), np.uint8)]
)
def test_frames_refuse_what_is_not_a_grey_image(image: np.ndarray) -> None:
    with Recorder(io.BytesIO()) as recorder, pytest.raises(ValueError, match="image"):
        recorder.frame("top", image, 0)


def test_flushes_a_chunk_per_period_of_wall_time() -> None:
    buf = io.BytesIO()
    # each clock reading is 0.1 s later: one reading per write, so a flush every 10 writes
    with Recorder(buf, wall_time_ns=_clock(100_000_000), flush_period_s=1.0) as recorder:
        for tick in range(100):
            recorder.write("/device", {**EXAMPLE_PAYLOADS["/device"], "tick": tick}, tick)
            if tick == 54:
                flushed_so_far = len(buf.getvalue())
    assert recorder.flushes >= 9
    # what was flushed is already a readable prefix, as after a crash at tick 54
    prefix = read_log(buf.getvalue()[:flushed_so_far])
    assert prefix.truncated
    assert len(prefix.payloads("/device")) >= 45


def test_no_flush_before_the_period() -> None:
    with Recorder(io.BytesIO(), wall_time_ns=_clock(1_000)) as recorder:
        for tick in range(100):
            recorder.write("/device", {**EXAMPLE_PAYLOADS["/device"], "tick": tick}, tick)
        assert recorder.flushes == 0
        assert not recorder.flush_if_due()


def test_an_exception_still_finishes_the_file_and_says_why(tmp_path: Path) -> None:
    path = tmp_path / "crash.mcap"

    def crashing_run() -> None:
        with Recorder(path) as recorder:
            recorder.write("/device", EXAMPLE_PAYLOADS["/device"], 7_000)
            raise RuntimeError("stage W4 stalled")

    with pytest.raises(RuntimeError, match="stage W4 stalled"):
        crashing_run()
    contents = read_log(path)
    assert contents.indexed
    assert not contents.truncated
    (fatal,) = contents.payloads("/log")
    assert fatal["level"] == 5
    assert "RuntimeError: stage W4 stalled" in fatal["message"]
    assert fatal["file"].endswith("test_recorder.py")
    assert contents.messages[-1].log_time_ns == 7_000


def test_close_is_idempotent_and_writing_after_it_is_refused() -> None:
    buf = io.BytesIO()
    recorder = Recorder(buf)
    recorder.write("/device", EXAMPLE_PAYLOADS["/device"], 1)
    recorder.close()
    size = len(buf.getvalue())
    recorder.close()
    assert recorder.closed
    assert len(buf.getvalue()) == size
    with pytest.raises(ValueError, match="closed"):
        recorder.write("/device", EXAMPLE_PAYLOADS["/device"], 2)


def test_unknown_topic_and_bad_metadata_are_refused() -> None:
    with Recorder(io.BytesIO()) as recorder:
        with pytest.raises(ValueError, match="microcell log topic"):
            recorder.write("/typo", {}, 0)
        with pytest.raises(ValueError, match="str -> str"):
            recorder.metadata("microcell", {"seed": 3})  # type: ignore[dict-item]
        with pytest.raises(ValueError, match="log level"):
            recorder.log("LOUD", "x", 0)


def test_log_levels_by_name_and_number() -> None:
    buf = io.BytesIO()
    with Recorder(buf) as recorder:
        recorder.log("warning", "light dropped", 1_500_000_000, name="devices.sim", file="cam.py", line=3)
        recorder.log(4, "no circle", 1_600_000_000)
    first, second = read_log(buf.getvalue()).payloads("/log")
    assert first == {
        "timestamp": {"sec": 1, "nsec": 500_000_000},
        "level": 3,
        "message": "light dropped",
        "name": "devices.sim",
        "file": "cam.py",
        "line": 3,
    }
    assert second["level"] == 4


def test_bad_flush_period_is_refused() -> None:
    with pytest.raises(ValueError, match="positive flush period"):
        Recorder(io.BytesIO(), flush_period_s=0)
