"""The cell's configuration: one TOML file, validated whole, defaults as SPEC.md.

Sections: [run], [process], [control.attitude|centre|depth], [sim]. Unknown sections or keys, wrong types
and out-of-range values are refused with a message naming the key.
"""

from __future__ import annotations

import os
import stat
import tomllib
from pathlib import Path
from typing import Annotated, Any, Literal

from pydantic import AfterValidator, BaseModel, ConfigDict, Field, ValidationError, field_validator, model_validator

from behaviors.params import ControlParams, ProcessParams
from cell.errors import ConfigError
from devices.drivers.compose import check_driver_names, parse_devices_config
from devices.drivers.registry import known_driver_names
from devices.sim import SimConfig
from devices.sim.faults import parse_fault

MAX_SHOWN_CHARS = 80  # a bad value is echoed this far: enough to recognise it, never a flood
MAX_MESSAGE_CHARS = 300  # a validator's message (it may quote the value: that part is cut short first)
MAX_DESCRIPTION_CHARS = 1200  # past this many characters of errors the rest are only counted
VALUE_ERROR_PREFIX = "Value error, "  # pydantic's prefix of a validator's ValueError message
MAX_CONFIG_BYTES = 1 << 20  # a config file is a few kB; a larger "config" is some other file

MAX_RUN_TIME_S = 7200.0
"""The longest run time limit, s: an assembly takes about 300 s (the paper's 276 s); two hours is a run that
never ends. Fault times and pauses are bounded by it too."""

# The operator's nominal part figures ([process]) describe the parts the cell holds (sim.parts): they must agree
# within a machining tolerance, else the tree aligns and glues a part that is not there.
PART_THICKNESS_TOLERANCE_MM = 0.005  # 5 um: thickness of A, depth of B's counterbore
PART_RADIUS_TOLERANCE_MM = 0.010  # 10 um: radii of A and of B's hole and counterbore


def _printable(text: str, limit: int = MAX_SHOWN_CHARS) -> str:
    """One line, no control characters (a key or value may hold anything), at most `limit` characters."""
    shown = "".join(c if c.isprintable() else repr(c)[1:-1] for c in text[: limit * 2])
    return shown if len(shown) <= limit else shown[:limit] + "..."


def _check_fault(spec: str) -> str:
    """A `[run] faults` entry must parse as `cell run --fault` does: name[@time_s][:device]."""
    try:
        parse_fault(spec)
    except ValueError as error:
        raise ValueError(_printable(str(error), MAX_MESSAGE_CHARS)) from None
    return spec


FaultSpecText = Annotated[str, AfterValidator(_check_fault)]


FiniteFloat = Annotated[float, Field(allow_inf_nan=False)]

PlaceMm = Annotated[float, Field(allow_inf_nan=False, ge=-1000.0, le=1000.0)]
"""A place in the cell's world frame, mm: within +-1000 (as the simulator's positions and soft limits)."""


class PreparationParams(BaseModel):
    """The operator's preparation (paper section IV, step 0): rough places of A and B, world (W1) frame, mm.

    The simulated cell knows its own (the nominal places of its trial); a cell without a simulator, e.g. real
    hardware through a cell-level driver, needs them here. Given with the simulator, they replace its own
    (to try the tree on a poor preparation)."""

    model_config = ConfigDict(extra="forbid", frozen=True, allow_inf_nan=False)

    a_center_xy_mm: tuple[PlaceMm, PlaceMm] = Field(description="A's centre in x-y, roughly")
    a_top_z_mm: PlaceMm = Field(description="A's upper surface, to within the focus sweep (+-0.2 mm)")
    b_center_xy_mm: tuple[PlaceMm, PlaceMm] = Field(description="B's counterbore centre in x-y")
    b_floor_z_mm: PlaceMm = Field(description="B's counterbore floor")


class RunParams(BaseModel):
    """How the runner drives the tree: tick period (s of run time), time budget, faults, drivers."""

    model_config = ConfigDict(extra="forbid", frozen=True, allow_inf_nan=False)

    profile: Literal["optimised", "paper"] = Field(
        default="optimised", description="the assembly sequence: the paper's, or the cycle-time optimised one"
    )
    tick_s: float = Field(
        default=0.1, ge=0.01, le=1.0,
        description="10 ms to 1 s of run time per tick: the tree supervises (frames take 50 ms, servo periods "
                    "about 1 s); at most 720,000 ticks in the longest run",
    )
    max_sim_time_s: float = Field(
        default=1200.0, gt=0.0, le=MAX_RUN_TIME_S,
        description="run time limit, s: at most 7200 (an assembly takes about 300 s)",
    )
    faults: tuple[FaultSpecText, ...] = Field(
        default=(), max_length=100, description="faults to inject, as cell run --fault: name[@time_s][:device]"
    )
    calibration_file: str | None = None
    preparation: PreparationParams | None = Field(
        default=None, description="[run.preparation]: needed without the simulated cell (see PreparationParams)"
    )


class CellConfig(BaseModel):
    """The whole configuration of one run."""

    model_config = ConfigDict(extra="forbid", frozen=True, allow_inf_nan=False)

    run: RunParams = Field(default_factory=RunParams)
    process: ProcessParams = Field(default_factory=ProcessParams)
    control: ControlParams = Field(default_factory=ControlParams)
    sim: SimConfig = Field(default_factory=SimConfig)
    devices: dict[str, Any] = Field(
        default_factory=lambda: {"driver": "sim"},
        description="drivers by name (entry-point group microcell.drivers); see docs/drivers.md",
    )

    @field_validator("devices")
    @classmethod
    def _check_devices(cls, value: dict[str, Any]) -> dict[str, Any]:
        check_driver_names(parse_devices_config(value), known_driver_names())  # DriverError is a ValueError
        return value

    @model_validator(mode="after")
    def _check_process_against_the_cell(self) -> CellConfig:
        """With the simulated cell, [process] must describe the cell that [sim] is; see check_process_fits_sim."""
        if parse_devices_config(self.devices).driver == "sim":
            check_process_fits_sim(self.process, self.sim)
        return self


def check_process_fits_sim(process: ProcessParams, sim: SimConfig) -> None:
    """ValueError naming the keys unless `process` describes the parts and the glue of the simulated cell `sim`
    and its lift fits under W4's soft limit.

    The operator's nominal figures ([process]) describe the parts the cell holds: each agrees with sim.parts
    within a machining tolerance (5 um for thickness and depth, 10 um for radii); the glue gap the tree aims
    at is one the glue bonds; the lift from W4's start stays under W4's z soft limit.
    """
    for name, tolerance_mm in (
        ("a_inner_radius_mm", PART_RADIUS_TOLERANCE_MM),
        ("a_outer_radius_mm", PART_RADIUS_TOLERANCE_MM),
        ("a_thickness_mm", PART_THICKNESS_TOLERANCE_MM),
        ("b_hole_radius_mm", PART_RADIUS_TOLERANCE_MM),
        ("b_counterbore_radius_mm", PART_RADIUS_TOLERANCE_MM),
        ("b_counterbore_depth_mm", PART_THICKNESS_TOLERANCE_MM),
    ):
        nominal, held = getattr(process, name), getattr(sim.parts, name)
        if abs(nominal - held) > tolerance_mm + 1e-12:
            raise ValueError(f"process.{name} = {nominal:g} does not describe the cell's part: sim.parts.{name} = "
                             f"{held:g} (they must agree within {tolerance_mm * 1000:g} um)")
    glue = sim.glue
    if not glue.bond_gap_min_um <= process.glue_gap_um <= glue.bond_gap_max_um:
        raise ValueError(f"process.glue_gap_um = {process.glue_gap_um:g} is outside the glue's bonding range "
                         f"[sim.glue.bond_gap_min_um, sim.glue.bond_gap_max_um] = "
                         f"[{glue.bond_gap_min_um:g}, {glue.bond_gap_max_um:g}]")
    if not process.cure_time_s >= glue.cure_dose_s:
        raise ValueError(f"process.cure_time_s = {process.cure_time_s:g} is less than the glue's dose "
                         f"sim.glue.cure_dose_s = {glue.cure_dose_s:g}: the glue would never cure")
    start_z, z_max = sim.machine.w4_start_mm[2], sim.w4.z.max
    if start_z + process.lift_clear_mm > z_max:
        raise ValueError(f"process.lift_clear_mm = {process.lift_clear_mm:g} does not fit under W4's soft limit: "
                         f"sim.machine.w4_start_mm z {start_z:g} + lift > sim.w4.z.max = {z_max:g}")
    if process.lift_clear_mm <= sim.parts.b_counterbore_depth_mm:
        raise ValueError(f"process.lift_clear_mm = {process.lift_clear_mm:g} does not lift A out of B's "
                         f"counterbore (sim.parts.b_counterbore_depth_mm = {sim.parts.b_counterbore_depth_mm:g})")
    lift_s = process.lift_clear_mm / sim.w4.z.speed_per_s
    if lift_s > process.safe_stop_timeout_s:
        raise ValueError(f"process.lift_clear_mm = {process.lift_clear_mm:g} at sim.w4.z.speed_per_s = "
                         f"{sim.w4.z.speed_per_s:g} takes {lift_s:.0f} s, longer than the safe stop waits "
                         f"(process.safe_stop_timeout_s = {process.safe_stop_timeout_s:g}): A would be left short")


def _describe(error: ValidationError) -> str:
    lines: list[str] = []
    items = error.errors()
    for index, item in enumerate(items):
        if sum(len(line) + 2 for line in lines) > MAX_DESCRIPTION_CHARS:
            lines.append(f"and {len(items) - index} more")
            break
        key = _printable(".".join(str(part) for part in item["loc"]))
        got = item.get("input")
        shown = f" (got {_printable(repr(got))})" if "input" in item and not isinstance(got, dict) else ""
        message = item["msg"]
        if item["type"] == "value_error" and message.startswith(VALUE_ERROR_PREFIX):
            # a validator's own message (it names its keys): no "Value error, "
            message = message[len(VALUE_ERROR_PREFIX):]
            if not key:
                lines.append(_printable(message, MAX_MESSAGE_CHARS))
                continue
        lines.append(f"{key or '(top level)'}: {_printable(message, MAX_MESSAGE_CHARS)}{shown}")
    return "; ".join(lines)


def config_from_dict(data: dict[str, Any], source: str = "config") -> CellConfig:
    """Validate a parsed config; ConfigError names every bad key."""
    try:
        return CellConfig.model_validate(data)
    except ValidationError as error:
        raise ConfigError(f"{source}: {_describe(error)}") from None
    except RecursionError:
        raise ConfigError(f"{source}: nested too deeply to be a microcell config") from None


def load_config(path: str | Path | None) -> CellConfig:
    """The config in TOML file `path`, or the defaults when `path` is None."""
    if path is None:
        return CellConfig()
    path = Path(path)
    text = _read_config_text(path, _printable(str(path), MAX_MESSAGE_CHARS))
    try:
        data = tomllib.loads(text)
    except (tomllib.TOMLDecodeError, ValueError) as error:  # ValueError: e.g. an integer of > 4300 digits
        raise ConfigError(f"{path}: not valid TOML: {error}") from None
    except RecursionError:
        raise ConfigError(f"{path}: not valid TOML: nested too deeply") from None
    return config_from_dict(data, str(path))


def _read_config_text(path: Path, shown: str) -> str:
    """The text of config file `path`; ConfigError unless it is a readable regular UTF-8 file of at most
    MAX_CONFIG_BYTES. Anything else (a FIFO, a directory, a device) is refused from its stat, without opening
    it: opening a FIFO blocks until a writer comes, a device may never end. The file is opened non-blocking
    and checked again, in case the path changed in between."""
    try:
        _check_regular(os.stat(path), shown)
        fd = os.open(path, os.O_RDONLY | os.O_NONBLOCK | getattr(os, "O_CLOEXEC", 0))
        with open(fd, "rb") as file:
            _check_regular(os.fstat(file.fileno()), shown)
            data = file.read(MAX_CONFIG_BYTES + 1)
        if len(data) > MAX_CONFIG_BYTES:
            raise ConfigError(f"cannot read config file {shown}: larger than {MAX_CONFIG_BYTES} bytes, "
                              "too large for a config")
        return data.decode("utf-8")
    except ConfigError:
        raise
    except (OSError, UnicodeDecodeError, ValueError) as error:  # ValueError: a NUL in the path
        raise ConfigError(f"cannot read config file {shown}: {error}") from None


def _check_regular(info: os.stat_result, shown: str) -> None:
    if not stat.S_ISREG(info.st_mode):
        raise ConfigError(f"cannot read config file {shown}: not a regular file ({_file_kind(info.st_mode)})")
    if info.st_size > MAX_CONFIG_BYTES:
        raise ConfigError(f"cannot read config file {shown}: {info.st_size} bytes, too large for a config "
                          f"(at most {MAX_CONFIG_BYTES})")


def _file_kind(mode: int) -> str:
    for test, kind in ((stat.S_ISDIR, "a directory"), (stat.S_ISFIFO, "a FIFO"), (stat.S_ISCHR, "a character device"),
                       (stat.S_ISBLK, "a block device"), (stat.S_ISSOCK, "a socket")):
        if test(mode):
            return kind
    return "not a file"


def with_overrides(config: CellConfig, overrides: dict[str, Any]) -> CellConfig:
    """A copy of `config` with dotted keys replaced (e.g. {"control.centre.kp": 0.1}), validated."""
    data = config.model_dump(mode="python")
    for dotted, value in overrides.items():
        node = data
        *parents, leaf = dotted.split(".")
        for part in parents:
            if not isinstance(node.get(part), dict):
                raise ConfigError(f"unknown config key {dotted!r}")
            node = node[part]
        if leaf not in node:
            raise ConfigError(f"unknown config key {dotted!r}")
        node[leaf] = value
    return config_from_dict(data, "overrides")
