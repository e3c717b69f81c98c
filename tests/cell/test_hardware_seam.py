"""The runner on a cell without a simulator, as real hardware through a cell-level driver would be.

The driver here builds the simulated cell's devices but hands the runner only the devices (no SimCell in
`extras`): the tree must assemble from the device interfaces and the operator's preparation in the config
alone, the log carries no truth, and the truth kept aside by the test says the assembly is still right.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from cell.config import CellConfig, ConfigError, config_from_dict
from cell.runner import Run
from devices.clock import Clock
from devices.drivers.registry import registered
from devices.protocols import CellDevices
from devices.sim import SimCell, SimConfig
from logs.reader import read_log
from logs.replay import analyse

SEED = 2
HIDDEN: dict[str, SimCell] = {}  # the simulator behind the "hardware", for the test's eyes only
# The simulator behind the "hardware" is the ideal world: on the paper world the controller still aborts
# seed 2's cure under a dim lamp (ReleaseVacuum, release_before_cure: issue #12).
SIM = SimConfig(world="ideal")


def _hardware_like(options: dict[str, Any], clock: Clock) -> CellDevices:
    cell = SimCell(SIM, int(options["seed"]), clock)
    HIDDEN["cell"] = cell
    return dataclasses.replace(cell.devices, extras={})


def _config(**run: Any) -> CellConfig:
    nominal = SimCell(SIM, SEED, _NoClock()).nominal
    preparation = {"a_center_xy_mm": list(nominal.a_center_xy_mm), "a_top_z_mm": nominal.a_upper_z_mm,
                   "b_center_xy_mm": list(nominal.b_center_xy_mm), "b_floor_z_mm": nominal.b_floor_z_mm}
    return config_from_dict({"devices": {"driver": "hardware-like"}, "run": {"preparation": preparation, **run}})


class _NoClock:
    """Enough of a clock to build a SimCell whose nominal preparation is all that is read."""

    def now_ns(self) -> int:
        return 0


@pytest.fixture(autouse=True)
def _driver() -> Any:
    with registered("hardware-like", _hardware_like):
        yield


def test_assembles_from_the_device_interfaces_and_the_configs_preparation(tmp_path: Path) -> None:
    out = tmp_path / "hw.mcap"
    result = Run(_config(), SEED, out).execute()
    assert result.outcome == "success", result.failures
    assert result.truth is None  # nothing knows the truth on hardware
    contents = read_log(out)
    assert contents.last("/sim/truth") is None
    assert analyse(contents)["outcome"] == "success"
    truth = HIDDEN["cell"].truth()  # ... but the test does
    assert truth["center_um"] <= 3.0
    assert abs(truth["depth_um"]) <= 2.0
    assert truth["attitude_deg"] <= 0.3
    assert truth["collisions"] == 0
    assert not truth["released_uncured"]


def test_without_a_preparation_it_refuses_to_start(tmp_path: Path) -> None:
    config = config_from_dict({"devices": {"driver": "hardware-like"}})
    with pytest.raises(ConfigError, match=r"run\.preparation"):
        Run(config, SEED, tmp_path / "none.mcap")
    assert not (tmp_path / "none.mcap").exists()


def test_faults_need_the_simulator(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match="only the simulated cell injects faults"):
        Run(_config(), SEED, tmp_path / "f.mcap", faults=["stain"])


def test_a_preparation_with_non_finite_numbers_is_refused() -> None:
    with pytest.raises(ConfigError, match="a_top_z_mm"):
        config_from_dict({"run": {"preparation": {"a_center_xy_mm": [3, 2], "a_top_z_mm": float("nan"),
                                                  "b_center_xy_mm": [0, 0], "b_floor_z_mm": 0}}})


class _NanCamera:
    """A camera driver gone wrong: the simulated camera's frames, as float images full of NaN."""

    def __init__(self, camera: Any) -> None:
        self._camera = camera
        self.name, self.shape = camera.name, camera.shape

    def __getattr__(self, attribute: str) -> Any:
        return getattr(self._camera, attribute)

    def read_frame(self) -> Any:
        frame = self._camera.read_frame()
        return dataclasses.replace(frame, image=np.full(frame.image.shape, np.nan))


def test_nan_frames_from_a_driver_end_the_run_in_the_safe_stop(tmp_path: Path) -> None:
    def nan_top_camera(options: dict[str, Any], clock: Clock) -> CellDevices:
        devices = _hardware_like(options, clock)
        return dataclasses.replace(devices, c1=_NanCamera(devices.c1))

    out = tmp_path / "nan.mcap"
    with registered("nan-camera", nan_top_camera):
        result = Run(_config().model_copy(update={"devices": {"driver": "nan-camera"}}), SEED, out).execute()
    assert result.outcome == "aborted"
    assert result.reason == "fault:c1:bad_frame"
    assert result.final_state["vacuum_on"]
    assert not result.final_state["uv_on"]
    assert read_log(out).indexed


def test_rerun_of_a_hardware_log_refuses_to_drive_the_cell_again(tmp_path: Path) -> None:
    from cell.rerun import rerun
    from logs.reader import LogError

    out = tmp_path / "hw.mcap"
    Run(_config(max_sim_time_s=3.0), SEED, out).execute()
    with pytest.raises(LogError, match="re-simulates on the simulated cell only"):
        rerun(read_log(out), tmp_path / "again.mcap")
    assert not (tmp_path / "again.mcap").exists()
