"""Issue #10 item 9: what gave a traceback gives one `cell: error:` line and exit 2, and loses nothing.

Outputs that cannot be written (a directory, a path below a file, the input itself by any path) are refused
before any work; logs cut off before their metadata are refused by rerun/reperceive by name; an ASCII-only
stdout prints non-ASCII paths escaped; an unexpected exception is one line (the traceback with -v).
"""

from __future__ import annotations

import errno
import os
import shutil
import subprocess
import sys
from pathlib import Path
from typing import Any

import pytest

from cell.cli import main
from logs.reader import read_log
from logs.recorder import Recorder
from logs.testing import write_synthetic_run
from tests.cell.cli_helpers import assert_one_error_line, run_cell

SHORT_RUN = "[run]\nmax_sim_time_s = 0.3\n"


def _refused(argv: list[str], capsys: pytest.CaptureFixture[str], *names: str) -> None:
    code, out, err = run_cell(argv, capsys)
    assert (code, out) == (2, ""), (code, out, err)
    assert_one_error_line(err, *names)


@pytest.fixture(scope="module")
def short_log(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """One real (short) `cell run` log, made once; tests copy it."""
    folder = tmp_path_factory.mktemp("short")
    config = folder / "short.toml"
    config.write_text(SHORT_RUN)
    log = folder / "run.mcap"
    assert main(["run", "--config", str(config), "--out", str(log), "--json"]) in (0, 1)
    return log


@pytest.fixture
def log(short_log: Path, tmp_path: Path) -> tuple[Path, bytes]:
    """A copy of the short log in this test's folder, and its bytes (to check it is left unchanged)."""
    target = tmp_path / "run.mcap"
    shutil.copyfile(short_log, target)
    return target, target.read_bytes()


def _must_not_run(monkeypatch: pytest.MonkeyPatch, module: str, name: str) -> None:
    """Make `module.name` fail the test if it is called: the refusal must come before that work."""
    import importlib

    def refuse(*args: Any, **kwargs: Any) -> Any:
        raise AssertionError(f"{module}.{name} was called before the output was checked")

    monkeypatch.setattr(importlib.import_module(module), name, refuse)


# --- cell logs recover -o -------------------------------------------------------------------------


@pytest.mark.parametrize("spelling", ["same", "dot", "symlink", "hardlink"])
def test_recover_refuses_to_write_over_its_input_by_any_path(
    log: tuple[Path, bytes], spelling: str, capsys: pytest.CaptureFixture[str]
) -> None:
    path, before = log
    out = {"same": path, "dot": path.parent / "." / path.name, "symlink": path.parent / "link.mcap",
           "hardlink": path.parent / "hard.mcap"}[spelling]
    if spelling == "symlink":
        out.symlink_to(path.name)
    if spelling == "hardlink":
        os.link(path, out)
    _refused(["logs", "recover", str(path), "-o", str(out)], capsys, "-o", "is the input file", str(path.name))
    assert path.read_bytes() == before


def test_recover_refuses_a_directory_or_a_path_below_a_file(
    log: tuple[Path, bytes], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    path, before = log
    folder = tmp_path / "folder"
    folder.mkdir()
    _refused(["logs", "recover", str(path), "-o", str(folder)], capsys, str(folder), "is a directory")
    _refused(["logs", "recover", str(path), "-o", str(path / "x.mcap")], capsys, str(path / "x.mcap"),
             "not a directory")
    assert path.read_bytes() == before
    assert list(folder.iterdir()) == []


def test_recover_that_fails_while_writing_leaves_the_old_output_as_it_was(
    log: tuple[Path, bytes], tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    path, before = log
    out = tmp_path / "recovered.mcap"
    out.write_bytes(b"an older recovered copy")

    def disk_full(*args: Any, **kwargs: Any) -> None:
        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))

    monkeypatch.setattr("logs.recover._rewrite", disk_full)
    _refused(["logs", "recover", str(path), "-o", str(out)], capsys, str(out), "No space left on device")
    assert out.read_bytes() == b"an older recovered copy"
    assert path.read_bytes() == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["recovered.mcap", "run.mcap"]  # no temporary left


def test_recover_into_new_folders_and_through_a_symlink_still_works(
    log: tuple[Path, bytes], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    path, before = log
    out = tmp_path / "a" / "b" / "recovered.mcap"
    code, stdout, err = run_cell(["logs", "recover", str(path), "-o", str(out)], capsys)
    assert (code, err) == (0, "")
    assert read_log(out).metadata.keys() == read_log(path).metadata.keys()
    link = tmp_path / "link.mcap"
    link.symlink_to(out)
    assert main(["logs", "recover", str(path), "-o", str(link)]) == 0
    assert link.is_symlink()
    assert read_log(link).indexed
    assert path.read_bytes() == before


# --- cell rerun --out ---------------------------------------------------------------------------


@pytest.mark.parametrize("spelling", ["same", "symlink"])
def test_rerun_refuses_to_write_over_the_log_it_reruns(
    log: tuple[Path, bytes], spelling: str, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    path, before = log
    out = path
    if spelling == "symlink":
        out = path.parent / "link.mcap"
        out.symlink_to(path)
    _must_not_run(monkeypatch, "cell.rerun", "run_assembly")
    _refused(["rerun", str(path), "--out", str(out)], capsys, "--out", str(out), "is the input file")
    assert path.read_bytes() == before


def test_rerun_refuses_an_out_that_is_its_config_a_directory_or_below_a_file(
    log: tuple[Path, bytes], tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    path, before = log
    config = tmp_path / "changed.toml"
    config.write_text(SHORT_RUN)
    folder = tmp_path / "folder"
    folder.mkdir()
    _must_not_run(monkeypatch, "cell.rerun", "run_assembly")
    _refused(["rerun", str(path), "--config", str(config), "--out", str(config)], capsys, str(config),
             "is the input file")
    _refused(["rerun", str(path), "--out", str(folder)], capsys, str(folder), "is a directory")
    _refused(["rerun", str(path), "--out", str(config / "x.mcap")], capsys, str(config / "x.mcap"),
             "not a directory")
    _refused(["rerun", str(path), "--out", ""], capsys, "--out", "empty")
    assert path.read_bytes() == before
    assert config.read_text() == SHORT_RUN
    assert list(folder.iterdir()) == []


@pytest.mark.skipif(os.geteuid() == 0, reason="root writes into a read-only folder")
def test_rerun_refuses_an_out_in_a_read_only_folder(
    log: tuple[Path, bytes], tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    path, _ = log
    folder = tmp_path / "read-only"
    folder.mkdir()
    folder.chmod(0o500)
    _must_not_run(monkeypatch, "cell.rerun", "run_assembly")
    try:
        _refused(["rerun", str(path), "--out", str(folder / "rerun.mcap")], capsys, "cannot write")
    finally:
        folder.chmod(0o700)


# --- cell calibrate --out, cell replay --plots / --report ------------------------------------------


def test_calibrate_refuses_a_directory_before_calibrating(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    folder = tmp_path / "cal"
    folder.mkdir()
    _must_not_run(monkeypatch, "cell.calibrate_sim", "calibrate_simulated_cell")
    _refused(["calibrate", "--out", str(folder)], capsys, "--out", str(folder), "is a directory")
    blocker = tmp_path / "notes.txt"
    blocker.write_text("a file\n")
    _refused(["calibrate", "--out", str(blocker / "cal.json")], capsys, str(blocker / "cal.json"), "not a directory")
    assert blocker.read_text() == "a file\n"
    assert list(folder.iterdir()) == []


def test_calibrate_refuses_to_write_over_its_config(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    config = tmp_path / "cell.toml"
    config.write_text(SHORT_RUN)
    _must_not_run(monkeypatch, "cell.calibrate_sim", "calibrate_simulated_cell")
    _refused(["calibrate", "--config", str(config), "--out", str(config)], capsys, str(config), "is the input file")
    assert config.read_text() == SHORT_RUN


def test_replay_refuses_plots_into_a_file_and_a_report_onto_a_directory_before_the_analysis(
    log: tuple[Path, bytes], tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    path, before = log
    notes = tmp_path / "notes.txt"
    notes.write_text("not a folder\n")
    folder = tmp_path / "reports"
    folder.mkdir()
    _must_not_run(monkeypatch, "logs.replay", "analyse")
    _refused(["replay", str(path), "--plots", str(notes)], capsys, "--plots", str(notes), "not a directory")
    _refused(["replay", str(path), "--report", str(folder)], capsys, "--report", str(folder), "is a directory")
    _refused(["replay", str(path), "--report", str(path)], capsys, str(path), "is the input file")
    _refused(["replay", str(path), "--plots", str(notes / "plots")], capsys, str(notes / "plots"), "not a directory")
    _refused(["replay", str(path), "--report", ""], capsys, "--report", "empty")
    assert path.read_bytes() == before
    assert notes.read_text() == "not a folder\n"
    assert list(folder.iterdir()) == []


@pytest.mark.skipif(not hasattr(os, "mkfifo"), reason="no FIFOs")
def test_an_output_fifo_nobody_reads_is_refused_without_hanging(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    fifo = tmp_path / "cal.json"
    os.mkfifo(fifo)
    _must_not_run(monkeypatch, "cell.calibrate_sim", "calibrate_simulated_cell")
    _refused(["calibrate", "--out", str(fifo)], capsys, str(fifo), "FIFO")


# --- rerun / reperceive on logs without the metadata they need ---------------------------------------


def _cut_log(path: Path, source: Path, records: list[str]) -> None:
    """A log killed just after it was opened: the first `records` metadata of a real log, then nothing."""
    metadata = read_log(source).metadata
    recorder = Recorder(path)
    for name in records:
        recorder.metadata(name, metadata[name])
    recorder._simulate_crash()


@pytest.mark.parametrize(("records", "missing"), [
    ([], "microcell"), (["microcell"], "config"), (["microcell", "config"], "calibration"),
])
@pytest.mark.parametrize("command", ["rerun", "reperceive"])
def test_a_log_cut_off_before_its_metadata_is_refused_by_name(
    short_log: Path, tmp_path: Path, records: list[str], missing: str, command: str,
    monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    path = tmp_path / "cut.mcap"
    _cut_log(path, short_log, records)
    before = path.read_bytes()
    _must_not_run(monkeypatch, "cell.rerun", "run_assembly")
    code, out, err = run_cell([command, str(path)], capsys)
    assert (code, out) == (2, "")
    expected = missing if command == "rerun" or missing != "microcell" else "config"  # reperceive needs no seed
    assert_one_error_line(err, str(path), f"no {expected} metadata", "cut off")
    assert path.read_bytes() == before


@pytest.mark.parametrize("command", ["rerun", "reperceive"])
def test_a_log_not_written_by_cell_run_is_refused_by_name(
    tmp_path: Path, command: str, capsys: pytest.CaptureFixture[str]
) -> None:
    path = tmp_path / "synthetic.mcap"
    write_synthetic_run(path)  # its config and calibration metadata have other fields than cell run's
    before = path.read_bytes()
    _refused([command, str(path)], capsys, str(path), "metadata has no 'json' field")
    assert path.read_bytes() == before


@pytest.mark.parametrize(("name", "data", "expected"), [
    ("microcell", {"seed": "one"}, "seed 'one' is not an integer"),
    ("microcell", {"seed": "1", "faults": "no-such-fault"}, "faults metadata"),
    ("config", {"json": "{not json"}, "config metadata is not valid JSON"),
    ("config", {"json": "[1, 2]"}, "config metadata is not a JSON object"),
    ("config", {"json": '{"run": {"max_sim_time_s": "long"}}'}, "the log's config"),
    ("calibration", {"json": "{}"}, "calibration metadata is unusable"),
])
def test_unusable_metadata_is_refused_by_name(
    short_log: Path, tmp_path: Path, name: str, data: dict[str, str], expected: str,
    monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    metadata = read_log(short_log).metadata
    path = tmp_path / "odd.mcap"
    with Recorder(path) as recorder:
        for record in ("microcell", "config", "calibration"):
            recorder.metadata(record, data if record == name else metadata[record])
    _must_not_run(monkeypatch, "cell.rerun", "run_assembly")
    _refused(["rerun", str(path)], capsys, str(path), expected)


def test_a_log_with_its_metadata_but_no_tick_reruns_and_reperceives(
    short_log: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    path = tmp_path / "cut.mcap"
    _cut_log(path, short_log, ["microcell", "config", "calibration"])
    code, out, err = run_cell(["reperceive", str(path), "--json"], capsys)
    assert (code, err) == (0, "")
    code, out, err = run_cell(["rerun", str(path), "--json"], capsys)
    assert code == 1
    assert err == ""
    assert '"first_difference_tick": 1' in out


def test_reperceive_shows_a_path_with_brackets_as_it_is(
    log: tuple[Path, bytes], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    path, _ = log
    odd = tmp_path / "[bold]trial[" / "x].mcap"  # rich markup in the path: shown as text, not parsed (a MarkupError)
    odd.parent.mkdir()
    shutil.copyfile(path, odd)
    code, out, err = run_cell(["reperceive", str(odd)], capsys)
    assert (code, err) == (0, "")
    assert "[bold]trial[/x].mcap" in out.replace("\n", "").replace(" ", "")


# --- the terminal's encoding and the last line of defence -------------------------------------------


def _asciirun_cell(*argv: str, cwd: Path) -> subprocess.CompletedProcess[str]:
    env = {**os.environ, "PYTHONIOENCODING": "ascii", "COLUMNS": "200"}
    return subprocess.run([sys.executable, "-m", "cell.cli", *argv], cwd=cwd, env=env, capture_output=True,
                          text=True, encoding="ascii", errors="strict", timeout=120)


def test_an_ascii_terminal_gets_non_ascii_paths_escaped(tmp_path: Path) -> None:
    (tmp_path / "short.toml").write_text(SHORT_RUN)
    for extra in (["--json"], []):
        done = _asciirun_cell("run", "--config", "short.toml", "--out", "runs/réussi.mcap", *extra, cwd=tmp_path)
        assert done.returncode in (0, 1), done.stderr
        assert "Traceback" not in done.stderr
        assert "UnicodeEncodeError" not in done.stderr
        assert ("r\\u00e9ussi" if extra else "r\\xe9ussi") in done.stdout
    assert (tmp_path / "runs" / "réussi.mcap").is_file()
    done = _asciirun_cell("replay", "runs/réussi.mcap", cwd=tmp_path)
    assert done.returncode == 0
    assert "Traceback" not in done.stderr
    done = _asciirun_cell("replay", "runs/absent-é.mcap", cwd=tmp_path)
    assert done.returncode == 2
    assert_one_error_line(done.stderr, "absent-\\xe9.mcap")


def test_an_unexpected_exception_is_one_line_and_the_traceback_only_with_v(
    log: tuple[Path, bytes], monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    path, before = log

    def broken(*args: Any, **kwargs: Any) -> Any:
        raise RuntimeError("a bug\nover two lines")

    monkeypatch.setattr("logs.replay.analyse", broken)
    code, out, err = run_cell(["replay", str(path)], capsys)
    assert (code, out) == (1, "")
    assert err == ("cell: error: internal error: RuntimeError: a bug\\nover two lines "
                   "(please report; details with -v)\n")
    code, out, err = run_cell(["-v", "replay", str(path)], capsys)
    assert code == 1
    assert "Traceback (most recent call last)" in err
    assert err.endswith("(please report; details with -v)\n")
    assert path.read_bytes() == before


def test_an_unexpected_os_error_is_one_line_naming_the_file(
    log: tuple[Path, bytes], tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    path, _ = log
    report = tmp_path / "report.html"

    def disk_full(*args: Any, **kwargs: Any) -> Any:
        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC), str(report))

    monkeypatch.setattr("logs.report.write_report", disk_full)
    code, out, err = run_cell(["replay", str(path), "--report", str(report)], capsys)
    assert (code, out) == (1, "")
    assert_one_error_line(err, str(report), "No space left on device")
    assert "internal error" not in err
