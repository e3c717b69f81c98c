"""read_log copes with whatever a crash or a disk leaves behind, and refuses what is not a log."""

from __future__ import annotations

import io
import random
from pathlib import Path

import pytest

from logs.reader import LogError, read_log
from logs.recover import recover
from logs.testing import SyntheticRun


def _cut_offsets(size: int, count: int = 60) -> list[int]:
    """A spread of cut points, dense near the start and end where the header and summary are."""
    offsets = set(range(1, 40)) | set(range(size - 80, size)) | {size * k // count for k in range(1, count)}
    return sorted(o for o in offsets if 0 < o < size)


def test_reads_a_file_path_and_a_stream_alike(
    tmp_path: Path, success_log: tuple[bytes, SyntheticRun]
) -> None:
    data, _ = success_log
    path = tmp_path / "run.mcap"
    path.write_bytes(data)
    from_path, from_stream = read_log(path), read_log(io.BytesIO(data))
    assert from_path.messages == from_stream.messages
    assert from_path.source == str(path)
    assert from_path.indexed


def test_truncated_copies_read_without_exceptions(success_log: tuple[bytes, SyntheticRun]) -> None:
    data, run = success_log
    whole = read_log(data)
    previous = 0
    for offset in _cut_offsets(len(data)):
        contents = read_log(data[:offset])
        assert contents.truncated, offset
        assert contents.problems, offset
        # what is read of a prefix is a prefix of what is read of the whole
        assert contents.messages == whole.messages[: len(contents.messages)], offset
        assert len(contents.messages) >= previous, offset
        previous = len(contents.messages)
    assert previous >= len(whole.messages) - 60  # the cut only loses the unflushed tail
    assert whole.topics["/tree/tick"] == run.ticks


def test_a_crash_without_footer_is_read_up_to_the_last_flush(crashed_log: tuple[bytes, SyntheticRun]) -> None:
    data, run = crashed_log
    contents = read_log(data)
    assert contents.truncated
    assert not contents.indexed
    assert "without a footer" in contents.problems[0]
    assert contents.topics["/tree/tick"] == run.ticks
    assert contents.metadata["microcell"]["seed"] == "7"


def test_a_damaged_chunk_is_skipped_when_the_index_is_good(success_log: tuple[bytes, SyntheticRun]) -> None:
    data, _ = success_log
    whole = read_log(data)
    damaged = bytearray(data)
    middle = len(data) // 2
    damaged[middle : middle + 64] = bytes(64)
    contents = read_log(bytes(damaged))
    assert contents.indexed
    assert any("damaged chunk" in p for p in contents.problems)
    assert any("messages of the" in p for p in contents.problems)
    assert 0 < len(contents.messages) < len(whole.messages)
    assert {m.topic for m in contents.messages} <= set(whole.topics)


def test_a_damaged_summary_falls_back_to_streaming(success_log: tuple[bytes, SyntheticRun]) -> None:
    data, _ = success_log
    damaged = bytearray(data)
    damaged[-60] ^= 0xFF  # inside the summary section, which its CRC covers
    contents = read_log(bytes(damaged))
    assert not contents.indexed
    assert not contents.truncated
    assert contents.problems[0] == "index not used: summary section fails its CRC check; read by streaming"
    assert contents.messages == read_log(data).messages


def test_damage_in_an_unfinished_file_stops_the_stream_there(crashed_log: tuple[bytes, SyntheticRun]) -> None:
    data, _ = crashed_log
    damaged = bytearray(data)
    middle = len(data) // 2
    damaged[middle : middle + 64] = b"\xff" * 64
    contents = read_log(bytes(damaged))
    assert contents.truncated
    assert any("stopped reading" in p for p in contents.problems)
    assert contents.messages == read_log(data).messages[: len(contents.messages)]


def test_topic_filter_reads_only_those_topics(failed_log: tuple[bytes, SyntheticRun]) -> None:
    data, run = failed_log
    contents = read_log(data, topics=["/run/summary", "/failure"])
    assert set(contents.topics) == {"/run/summary", "/failure"}
    assert len(contents.payloads("/failure")) == run.failures
    assert contents.problems == []
    assert contents.last("/run/summary")["failed_leaf"] == "FineCentre"  # type: ignore[index]


def test_schemas_are_read_back_per_topic(success_log: tuple[bytes, SyntheticRun]) -> None:
    contents = read_log(success_log[0])
    assert contents.schemas["/tree/tick"][0] == "microcell.TreeTick"
    assert contents.schemas["/camera/top/preview"][0] == "foxglove.CompressedImage"


def test_empty_file_is_a_log_error(tmp_path: Path) -> None:
    path = tmp_path / "empty.mcap"
    path.write_bytes(b"")
    with pytest.raises(LogError, match=r"empty\.mcap: the file is empty"):
        read_log(path)


def test_foreign_file_is_a_log_error_naming_it(tmp_path: Path) -> None:
    path = tmp_path / "notes.txt"
    path.write_text("these are not the logs you are looking for\n" * 10)
    with pytest.raises(LogError, match=r"notes\.txt: not an MCAP file"):
        read_log(path)


def test_missing_file_is_a_log_error(tmp_path: Path) -> None:
    with pytest.raises(LogError, match="cannot read"):
        read_log(tmp_path / "nowhere.mcap")


def test_log_error_is_a_value_error() -> None:
    with pytest.raises(ValueError, match="empty"):
        read_log(b"")


def test_random_damage_never_raises(
    tmp_path: Path, success_log: tuple[bytes, SyntheticRun], crashed_log: tuple[bytes, SyntheticRun]
) -> None:
    rng = random.Random(11)
    for data in (success_log[0], crashed_log[0]):
        for _ in range(60):
            damaged = bytearray(data)
            start = rng.randrange(8, len(data))  # past the magic: with a bad magic it is no MCAP at all
            for i in range(start, min(len(data), start + rng.choice([1, 4, 32]))):
                damaged[i] = rng.randrange(256)
            contents = read_log(bytes(damaged))
            assert contents.truncated or contents.problems or contents.messages  # an answer, no exception
            path = tmp_path / "damaged.mcap"
            path.write_bytes(bytes(damaged))
            recover(path, tmp_path / "recovered.mcap")
            assert read_log(tmp_path / "recovered.mcap").truncated is False


def test_a_cut_at_zero_bytes_is_empty_not_truncated(success_log: tuple[bytes, SyntheticRun]) -> None:
    with pytest.raises(LogError, match="empty"):
        read_log(success_log[0][:0])
