"""Plots and the HTML report render from a log alone, and the report fetches nothing."""

from __future__ import annotations

import io
import re
from pathlib import Path

import pytest

from logs.plots import render_plots, write_plots
from logs.reader import read_log
from logs.recorder import Recorder
from logs.report import frames_around, render_report, write_report
from logs.testing import EXAMPLE_PAYLOADS, SyntheticRun

PNG_MAGIC = b"\x89PNG\r\n\x1a\n"


def test_all_plots_of_a_full_run(tmp_path: Path, success_log: tuple[bytes, SyntheticRun]) -> None:
    paths = write_plots(read_log(success_log[0]), tmp_path / "plots")
    assert sorted(p.name for p in paths) == [
        "attitude_error.png",
        "centre_error.png",
        "depth_error.png",
        "path_of_a.png",
        "stage_timeline.png",
    ]
    assert all(p.read_bytes().startswith(PNG_MAGIC) for p in paths)


def test_plots_skip_what_the_log_has_no_data_for(crashed_log: tuple[bytes, SyntheticRun]) -> None:
    plots = render_plots(read_log(crashed_log[0]))
    assert "attitude_error.png" in plots
    assert "centre_error.png" not in plots  # the crash came before fine centre
    # one controller period, one open stage, a single truth pose (no path to draw)
    assert render_plots(read_log(_examples_only())).keys() == {"attitude_error.png", "stage_timeline.png"}


def _examples_only() -> bytes:
    buf = io.BytesIO()
    with Recorder(buf) as recorder:
        for i, (topic, payload) in enumerate(EXAMPLE_PAYLOADS.items()):
            recorder.write(topic, payload, i)
    return buf.getvalue()


def test_report_is_self_contained(tmp_path: Path, failed_log: tuple[bytes, SyntheticRun]) -> None:
    path = write_report(read_log(failed_log[0]), tmp_path / "out" / "report.html")
    text = path.read_text(encoding="utf-8")
    assert text.startswith("<!DOCTYPE html>")
    sources = re.findall(r'(?:src|href)="([^"]*)"', text)
    assert sources
    assert all(s.startswith("data:image/") for s in sources)
    assert "http://" not in text
    assert "https://" not in text
    assert "<script" not in text


def test_report_shows_the_failure_its_frames_and_the_tree(failed_log: tuple[bytes, SyntheticRun]) -> None:
    text = render_report(read_log(failed_log[0]), title="trial 37")
    assert "<h1>trial 37 <span class='outcome failed'>failed</span></h1>" in text
    assert "failed leaf: FineCentre" in text
    assert text.count("data:image/png;base64") >= 4 + 3  # plots + the three full frames
    assert "used_by:FineCentre" in text
    assert "The tree at tick" in text
    assert "retries_exhausted" in text


def test_frames_around_a_time(failed_log: tuple[bytes, SyntheticRun]) -> None:
    contents = read_log(failed_log[0])
    last_ns = contents.messages[-1].log_time_ns
    full, previews = frames_around(contents, last_ns, full_frames=2, previews_before=3, previews_after=2)
    assert len(full) == 2
    assert [m.log_time_ns for m in full] == sorted(m.log_time_ns for m in full)
    assert len(previews) == 3
    assert all(m.topic == "/camera/top/preview" for m in previews)


@pytest.mark.parametrize("fixture", ["crashed_log", "success_log"])
def test_report_of_other_outcomes(fixture: str, request: pytest.FixtureRequest) -> None:
    data, _ = request.getfixturevalue(fixture)
    text = render_report(read_log(data))
    assert "Frames around" in text
