"""Issue #5, bad input gets a clear answer: `cell run --out`.

A log path that cannot be written is a usage error before the run starts (exit 2, one "cell: error:" line
naming the path, nothing left behind).
"""

from __future__ import annotations

import os
from pathlib import Path

import pytest

from logs.reader import read_log
from tests.cell.cli_helpers import assert_one_error_line, run_cell

SHORT_RUN = "[run]\nmax_sim_time_s = 0.3\n"


def test_out_an_existing_directory_is_a_usage_error_before_the_run(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    folder = tmp_path / "logs"
    folder.mkdir()
    code, out, err = run_cell(["run", "--seed", "1", "--out", str(folder), "--json"], capsys)
    assert (code, out) == (2, "")
    assert_one_error_line(err, str(folder), "is a directory")
    assert list(folder.iterdir()) == []


def test_out_below_a_file_is_a_usage_error(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    blocker = tmp_path / "notes.txt"
    blocker.write_text("a file, not a folder\n")
    target = blocker / "sub" / "run.mcap"
    code, out, err = run_cell(["run", "--out", str(target)], capsys)
    assert (code, out) == (2, "")
    assert_one_error_line(err, str(target), "not a directory")
    assert blocker.read_text() == "a file, not a folder\n"


@pytest.mark.skipif(os.geteuid() == 0, reason="root writes into a read-only folder")
def test_out_in_a_read_only_folder_is_a_usage_error(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    folder = tmp_path / "read-only"
    folder.mkdir()
    folder.chmod(0o500)
    try:
        code, _, err = run_cell(["run", "--out", str(folder / "new" / "run.mcap")], capsys)
        assert code == 2
        assert_one_error_line(err, str(folder / "new" / "run.mcap"), "cannot write")
        assert list(folder.iterdir()) == []
    finally:
        folder.chmod(0o700)


def test_out_where_the_path_cannot_exist_is_a_usage_error(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    target = tmp_path / ("n" * 300) / "run.mcap"  # a name over the file system's limit
    code, out, err = run_cell(["run", "--out", str(target)], capsys)
    assert (code, out) == (2, "")
    assert_one_error_line(err, "cannot write the file there")
    assert list(tmp_path.iterdir()) == []


def test_out_in_new_folders_and_over_an_old_log_still_runs(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    config = tmp_path / "short.toml"
    config.write_text(SHORT_RUN)
    target = tmp_path / "a" / "b" / "run.mcap"
    for _ in range(2):  # the second time over the log of the first
        code, _, err = run_cell(["run", "--config", str(config), "--out", str(target), "--json"], capsys)
        assert code in (0, 1), err
        contents = read_log(target)
        assert contents.last("/run/summary") is not None
        assert not contents.truncated
