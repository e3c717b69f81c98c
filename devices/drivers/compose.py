"""Build a cell's devices from the `[devices]` section of the config: one cell-level driver for the whole
cell, per-device overrides on top.

    [devices]
    driver = "sim"                 # cell-level driver: returns a CellDevices (default "sim")

    [devices.options]              # options of the cell-level driver
                                   # (the runner adds seed, faults, sim_config: RUN_OPTIONS)

    [devices.w4]                   # per-device override: w4 comes from this driver instead
    driver = "serial-stage"
    port = "/dev/ttyUSB0"          # every other key is an option of that driver
    timeout_s = 0.5

    [devices.extras.force]         # an extra device, in CellDevices.extras["force"] (no Protocol check)
    driver = "my-force-sensor"

Device keys are the fields of `CellDevices`: w1, w4, w5 (Stage), c1, c2, c3 (Camera), ltmi (Ltmi),
vacuum (Vacuum), uv (UvLamp). An override's factory gets `name` = the key unless its table gives one.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

from devices.clock import Clock
from devices.drivers.registry import RUN_OPTIONS, DriverError, load_driver
from devices.protocols import Camera, CellDevices, Ltmi, Stage, UvLamp, Vacuum

DEVICE_PROTOCOLS: dict[str, type] = {
    "w1": Stage, "w4": Stage, "w5": Stage, "c1": Camera, "c2": Camera, "c3": Camera,
    "ltmi": Ltmi, "vacuum": Vacuum, "uv": UvLamp,
}
"""The Protocol each device of CellDevices must satisfy, by field name."""

DEFAULT_DRIVER = "sim"


@dataclass(frozen=True)
class DeviceSpec:
    """One device-level driver and its options."""

    driver: str
    options: Mapping[str, Any] = field(default_factory=dict)


@dataclass(frozen=True)
class DevicesSpec:
    """The parsed `[devices]` section."""

    driver: str = DEFAULT_DRIVER
    options: Mapping[str, Any] = field(default_factory=dict)
    overrides: Mapping[str, DeviceSpec] = field(default_factory=dict)
    extras: Mapping[str, DeviceSpec] = field(default_factory=dict)


def _driver_table(key: str, table: object) -> DeviceSpec:
    if not isinstance(table, Mapping):
        raise DriverError(f"{key}: expected a table with a 'driver' key, got {table!r}")
    driver = table.get("driver")
    if not isinstance(driver, str) or not driver:
        raise DriverError(f"{key}.driver: expected a driver name (string), got {driver!r}")
    return DeviceSpec(driver, {k: v for k, v in table.items() if k != "driver"})


def parse_devices_config(data: Mapping[str, Any] | None, *, key: str = "devices") -> DevicesSpec:
    """Validate the shape of a `[devices]` table (None or empty: the simulated cell). DriverError names
    the offending key. Driver names are not looked up here (see `check_driver_names`)."""
    if data is None:
        return DevicesSpec()
    if not isinstance(data, Mapping):
        raise DriverError(f"{key}: expected a table, got {data!r}")
    allowed = {"driver", "options", "extras", *DEVICE_PROTOCOLS}
    unknown = sorted(set(data) - allowed)
    if unknown:
        raise DriverError(f"{key}: unknown keys {unknown}; expected 'driver', 'options', 'extras' or "
                          f"device names {list(DEVICE_PROTOCOLS)}")
    driver = data.get("driver", DEFAULT_DRIVER)
    if not isinstance(driver, str) or not driver:
        raise DriverError(f"{key}.driver: expected a driver name (string), got {driver!r}")
    options = data.get("options", {})
    if not isinstance(options, Mapping):
        raise DriverError(f"{key}.options: expected a table, got {options!r}")
    reserved = sorted(set(options) & RUN_OPTIONS)
    if reserved:
        raise DriverError(f"{key}.options: {reserved} are set by the runner, not the config")
    extras = data.get("extras", {})
    if not isinstance(extras, Mapping):
        raise DriverError(f"{key}.extras: expected a table of device tables, got {extras!r}")
    overrides = {name: _driver_table(f"{key}.{name}", data[name]) for name in DEVICE_PROTOCOLS if name in data}
    return DevicesSpec(driver, dict(options), overrides,
                       {name: _driver_table(f"{key}.extras.{name}", table) for name, table in extras.items()})


def check_driver_names(spec: DevicesSpec, known: list[str], *, key: str = "devices") -> None:
    """DriverError naming the key of the first driver name not in `known` (registry.known_driver_names())."""
    named = [(f"{key}.driver", spec.driver)]
    named += [(f"{key}.{name}.driver", d.driver) for name, d in spec.overrides.items()]
    named += [(f"{key}.extras.{name}.driver", d.driver) for name, d in spec.extras.items()]
    for where, name in named:
        if name not in known:
            raise DriverError(f"{where}: unknown driver {name!r}; known drivers: "
                              f"{', '.join(repr(k) for k in known) or 'none'}")


def build_devices(spec: DevicesSpec, clock: Clock, *, run_options: Mapping[str, Any] | None = None) -> CellDevices:
    """Every device of the cell: the cell-level driver's CellDevices with the overrides put in.

    `run_options` (seed, faults, sim_config) are merged into the cell-level driver's options only.
    DriverError when a driver is unknown, fails to load, or returns the wrong kind of object; devices
    already built are closed again when a later one fails.
    """
    built: list[object] = []
    try:
        cell_options = {**spec.options, **(run_options or {})}
        cell = load_driver(spec.driver)(cell_options, clock)
        if not isinstance(cell, CellDevices):
            raise DriverError(f"devices.driver {spec.driver!r} returned {type(cell).__name__}, expected "
                              f"CellDevices (a cell-level driver); name a device-level driver in "
                              f"[devices.<device>] instead")
        replaced: dict[str, object] = {}
        for name, device_spec in spec.overrides.items():
            device = _build_one(f"devices.{name}", name, device_spec, clock, built)
            protocol = DEVICE_PROTOCOLS[name]
            if not isinstance(device, protocol):
                raise DriverError(f"devices.{name}: driver {device_spec.driver!r} returned "
                                  f"{type(device).__name__}, which is not a {protocol.__name__}")
            replaced[name] = device
        extras = dict(cell.extras)
        for name, device_spec in spec.extras.items():
            extras[name] = _build_one(f"devices.extras.{name}", name, device_spec, clock, built)
        return dataclasses.replace(cell, **replaced, extras=extras)  # type: ignore[arg-type]
    except BaseException:
        close_all(built)
        raise


def _build_one(where: str, name: str, spec: DeviceSpec, clock: Clock, built: list[object]) -> object:
    device = load_driver(spec.driver)({"name": name, **spec.options}, clock)
    built.append(device)
    if isinstance(device, CellDevices):
        raise DriverError(f"{where}: driver {spec.driver!r} is a cell-level driver (returned CellDevices); "
                          f"name it in [devices] driver = ...")
    return device


def close_all(devices: list[object]) -> list[str]:
    """Call `close()` on every object that has one, once each; the problems, as text."""
    problems: list[str] = []
    seen: set[int] = set()
    for device in devices:
        close = getattr(device, "close", None)
        if id(device) in seen or not callable(close):
            continue
        seen.add(id(device))
        try:
            close()
        except Exception as error:  # closing must go on for the others
            problems.append(f"{getattr(device, 'name', type(device).__name__)}: {type(error).__name__}: {error}")
    return problems


def close_devices(devices: CellDevices) -> list[str]:
    """Close every device (and extra) that has a `close()` method, e.g. serial links, at the end of a run.
    Returns the problems as text instead of raising, so that one failure does not keep others open."""
    objects = [getattr(devices, f.name) for f in dataclasses.fields(devices) if f.name != "extras"]
    return close_all([*objects, *devices.extras.values()])
