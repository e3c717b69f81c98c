"""The cell's configuration: one TOML file, validated whole, defaults as SPEC.md.

Sections: [run], [process], [control.attitude|centre|depth], [sim]. Unknown sections or keys, wrong types
and out-of-range values are refused with a message naming the key.
"""

from __future__ import annotations

import tomllib
from pathlib import Path
from typing import Annotated, Any, Literal

from pydantic import AfterValidator, BaseModel, ConfigDict, Field, ValidationError, field_validator

from behaviors.params import ControlParams, ProcessParams
from cell.errors import ConfigError
from devices.drivers.compose import check_driver_names, parse_devices_config
from devices.drivers.registry import known_driver_names
from devices.sim import SimConfig
from devices.sim.faults import parse_fault

MAX_SHOWN_CHARS = 80  # a bad value is echoed this far: enough to recognise it, never a flood
MAX_MESSAGE_CHARS = 300  # a validator's message (it may quote the value: that part is cut short first)
MAX_DESCRIPTION_CHARS = 1200  # past this many characters of errors the rest are only counted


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


class PreparationParams(BaseModel):
    """The operator's preparation (paper section IV, step 0): rough places of A and B, world (W1) frame, mm.

    The simulated cell knows its own (the nominal places of its trial); a cell without a simulator, e.g. real
    hardware through a cell-level driver, needs them here. Given with the simulator, they replace its own
    (to try the tree on a poor preparation)."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    a_center_xy_mm: tuple[FiniteFloat, FiniteFloat] = Field(description="A's centre in x-y, roughly")
    a_top_z_mm: FiniteFloat = Field(description="A's upper surface, to within the focus sweep (+-0.2 mm)")
    b_center_xy_mm: tuple[FiniteFloat, FiniteFloat] = Field(description="B's counterbore centre in x-y")
    b_floor_z_mm: FiniteFloat = Field(description="B's counterbore floor")


class RunParams(BaseModel):
    """How the runner drives the tree: tick period (s of run time), time budget, faults, drivers."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    profile: Literal["optimised", "paper"] = Field(
        default="optimised", description="the assembly sequence: the paper's, or the cycle-time optimised one"
    )
    tick_s: float = Field(default=0.1, gt=0.0, le=1.0)
    max_sim_time_s: float = Field(default=1200.0, gt=0.0)
    faults: tuple[FaultSpecText, ...] = Field(
        default=(), description="faults to inject, as cell run --fault: name[@time_s][:device]"
    )
    calibration_file: str | None = None
    preparation: PreparationParams | None = Field(
        default=None, description="[run.preparation]: needed without the simulated cell (see PreparationParams)"
    )


class CellConfig(BaseModel):
    """The whole configuration of one run."""

    model_config = ConfigDict(extra="forbid", frozen=True)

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




def _describe(error: ValidationError) -> str:
    lines: list[str] = []
    items = error.errors()
    for index, item in enumerate(items):
        if sum(len(line) + 2 for line in lines) > MAX_DESCRIPTION_CHARS:
            lines.append(f"and {len(items) - index} more")
            break
        key = _printable(".".join(str(part) for part in item["loc"])) or "(top level)"
        got = item.get("input")
        shown = f" (got {_printable(repr(got))})" if "input" in item and not isinstance(got, dict) else ""
        lines.append(f"{key}: {_printable(item['msg'], MAX_MESSAGE_CHARS)}{shown}")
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
    try:
        text = path.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as error:
        raise ConfigError(f"cannot read config file {path}: {error}") from None
    try:
        data = tomllib.loads(text)
    except (tomllib.TOMLDecodeError, ValueError) as error:  # ValueError: e.g. an integer of > 4300 digits
        raise ConfigError(f"{path}: not valid TOML: {error}") from None
    except RecursionError:
        raise ConfigError(f"{path}: not valid TOML: nested too deeply") from None
    return config_from_dict(data, str(path))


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
