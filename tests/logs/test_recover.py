"""recover() turns any truncated copy of a log into a valid indexed file with every complete message."""

from __future__ import annotations

from pathlib import Path

import pytest
from mcap.reader import make_reader

from logs.reader import LogError, read_log
from logs.recover import recover
from logs.testing import SyntheticRun


def _valid_message_count(path: Path) -> int:
    """Messages in `path` as mcap's own indexed reader sees them; it fails on an invalid file."""
    with path.open("rb") as file:
        reader = make_reader(file)
        summary = reader.get_summary()
        assert summary is not None
        assert summary.statistics is not None
        count = sum(1 for _ in reader.iter_messages())
        assert count == summary.statistics.message_count
        return count


def test_truncated_copies_recover_into_valid_files(
    tmp_path: Path, failed_log: tuple[bytes, SyntheticRun]
) -> None:
    data, _ = failed_log
    whole = read_log(data)
    cut_path, out_path = tmp_path / "cut.mcap", tmp_path / "recovered.mcap"
    for offset in [8, 9, 30, 200, *(len(data) * k // 25 for k in range(1, 25)), len(data) - 1]:
        cut_path.write_bytes(data[:offset])
        report = recover(cut_path, out_path)
        assert report.truncated_at is not None
        assert report.truncated_at <= offset
        recovered = read_log(out_path)
        assert not recovered.truncated, offset
        assert recovered.messages == read_log(cut_path).messages, offset
        assert recovered.messages == whole.messages[: len(recovered.messages)]
        assert _valid_message_count(out_path) == report.messages == len(recovered.messages)


def test_a_crashed_run_recovers_its_metadata_and_attachment(
    tmp_path: Path, crashed_log: tuple[bytes, SyntheticRun]
) -> None:
    data, run = crashed_log
    cut_path, out_path = tmp_path / "crashed.mcap", tmp_path / "recovered.mcap"
    cut_path.write_bytes(data)
    report = recover(cut_path, out_path)
    assert report.truncated_at == len(data)
    assert report.chunks >= 2
    assert report.metadata == 3
    assert report.attachments == 1
    recovered = read_log(out_path)
    assert recovered.indexed
    assert recovered.profile == "microcell"
    assert recovered.topics["/tree/tick"] == run.ticks
    assert recovered.attachment("config.toml") is not None
    assert recovered.metadata["microcell"]["seed"] == "7"


def test_a_whole_file_recovers_to_the_same_contents(
    tmp_path: Path, success_log: tuple[bytes, SyntheticRun]
) -> None:
    data, _ = success_log
    in_path, out_path = tmp_path / "whole.mcap", tmp_path / "copy.mcap"
    in_path.write_bytes(data)
    report = recover(in_path, out_path)
    assert report.truncated_at is None
    assert report.problems == []
    assert read_log(out_path).messages == read_log(in_path).messages


def test_recover_refuses_foreign_input_and_overwriting_the_input(tmp_path: Path) -> None:
    foreign = tmp_path / "foreign.bin"
    foreign.write_bytes(b"PK\x03\x04 a zip file")
    with pytest.raises(LogError, match="not an MCAP file"):
        recover(foreign, tmp_path / "out.mcap")
    with pytest.raises(ValueError, match="other than the input"):
        recover(foreign, foreign)
