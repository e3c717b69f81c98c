"""Issue #5, bad input gets a clear answer: config values the loader must refuse.

A bad `[run] faults` entry is a ConfigError of the loader, naming the file and the key, as `cell run --fault`
would refuse it; so is a camera shape outside 16..8192 px per dimension (a huge one was a MemoryError).
"""

from __future__ import annotations

from pathlib import Path

import pytest

from cell.cli import main
from cell.config import ConfigError, load_config

SHORT_RUN = "[run]\nmax_sim_time_s = 0.3\n"


@pytest.mark.parametrize(
    ("spec", "why"),
    [
        ("nonsense", "unknown fault name 'nonsense'"),
        ("Stain", "expected name[@time_s][:device]"),
        ("stage-stall@x:w4", "expected a time in seconds after '@'"),
        ("stain@-1", "non-negative time"),
        ("stain@nan", "non-negative time"),
        ("ltmi-dropout@40:c1", "cannot target 'c1'"),
        ("stain stain", "expected name[@time_s][:device]"),
        ("", "expected name[@time_s][:device]"),
    ],
)
def test_a_bad_fault_in_the_config_is_a_config_error_naming_file_and_key(tmp_path: Path, spec: str, why: str) -> None:
    path = tmp_path / "faults.toml"
    path.write_text(f'[run]\nfaults = ["stain", "{spec}"]\n')
    with pytest.raises(ConfigError) as caught:
        load_config(path)
    message = str(caught.value)
    assert str(path) in message
    assert "run.faults.1" in message
    assert why in message


@pytest.mark.parametrize("value", ["1", "true", '"stain"', "[1.5]", "[[]]", "[{}]"])
def test_faults_of_the_wrong_type_are_a_config_error(tmp_path: Path, value: str) -> None:
    path = tmp_path / "faults.toml"
    path.write_text(f"[run]\nfaults = {value}\n")
    with pytest.raises(ConfigError, match=r"run\.faults"):
        load_config(path)


def test_good_faults_in_the_config_load(tmp_path: Path) -> None:
    path = tmp_path / "faults.toml"
    path.write_text('[run]\nfaults = ["stain", "ltmi-dropout@40", "stage-stall@30:w4", " vibration "]\n')
    assert load_config(path).run.faults == ("stain", "ltmi-dropout@40", "stage-stall@30:w4", " vibration ")


def test_a_long_bad_fault_gives_a_short_message(tmp_path: Path) -> None:
    path = tmp_path / "faults.toml"
    path.write_text("[run]\nfaults = [" + ", ".join(['"' + "x" * 5000 + '"'] * 40) + "]\n")
    with pytest.raises(ConfigError, match=r"run\.faults\.0") as caught:
        load_config(path)
    assert len(str(caught.value)) < 2000
    assert "more" in str(caught.value)


def _refused_before_writing(path: Path, config_text: str, capsys: pytest.CaptureFixture[str]) -> str:
    """`cell run --config path` with `config_text` in it: exit 2, a "cell: error:" line, no log written."""
    path.write_text(config_text)
    out = path.with_suffix(".mcap")
    assert main(["run", "--config", str(path), "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert err.startswith("cell: error: ")
    assert not out.exists()
    return err


def test_cell_run_refuses_a_bad_config_fault_before_writing_anything(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    path = tmp_path / "faults.toml"
    err = _refused_before_writing(path, SHORT_RUN + 'faults = ["uv-failure@later"]\n', capsys)
    assert err.count("\n") == 1
    assert str(path) in err
    assert "run.faults.0" in err


@pytest.mark.parametrize("camera", ["c1", "c2", "c3"])
@pytest.mark.parametrize(("shape", "bad"), [("[8193, 1280]", "shape.0"), ("[1024, 15]", "shape.1"),
                                             ("[2147483648, 2]", "shape.0"), ("[100000, 100000]", "shape.1")])
def test_a_camera_shape_out_of_bounds_is_a_config_error_naming_the_key(
    tmp_path: Path, camera: str, shape: str, bad: str
) -> None:
    path = tmp_path / "shape.toml"
    path.write_text(f"[sim.{camera}]\nshape = {shape}\n")
    with pytest.raises(ConfigError) as caught:
        load_config(path)
    assert str(path) in str(caught.value)
    assert f"sim.{camera}.{bad}" in str(caught.value)


@pytest.mark.parametrize("shape", [(16, 16), (16, 8192), (1024, 1280), (2048, 2448), (2048, 2560)])
def test_camera_shapes_within_bounds_load(tmp_path: Path, shape: tuple[int, int]) -> None:
    path = tmp_path / "shape.toml"
    path.write_text(f"[sim.c1]\nshape = [{shape[0]}, {shape[1]}]\n[sim.c3]\nshape = [{shape[0]}, {shape[1]}]\n")
    config = load_config(path)
    assert config.sim.c1.shape == shape
    assert config.sim.c3.shape == shape


def test_cell_run_with_a_huge_camera_refuses_before_writing_anything(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    err = _refused_before_writing(tmp_path / "huge.toml", SHORT_RUN + "[sim.c1]\nshape = [100000, 100000]\n", capsys)
    assert "sim.c1.shape.0" in err


@pytest.mark.parametrize("shape", [(8192, 8192), (2048, 2561), (8191, 1280)])
def test_a_frame_of_more_than_four_times_the_default_pixels_is_refused(tmp_path: Path, shape: tuple[int, int]) -> None:
    path = tmp_path / "shape.toml"
    path.write_text(f"[sim.c3]\nshape = [{shape[0]}, {shape[1]}]\n")
    with pytest.raises(ConfigError, match=r"c3.shape .* Mpx; at most 5.2 Mpx"):
        load_config(path)
