"""Driver registry: device drivers are found by name through the entry-point group `microcell.drivers`.

A driver is a *factory*, `factory(options, clock) -> device`:

- `options` is a plain dict (the driver's TOML table without its `driver` key, see `devices.drivers.compose`);
  a factory refuses option keys it does not know with `DriverError` (use `check_options`);
- `clock` is the run's injected clock (`devices.clock.Clock`); a device that models or timestamps run time
  reads it, a device whose hardware keeps its own time may ignore it;
- it returns one device satisfying a Protocol of `devices.protocols` (a Stage, Camera, Ltmi, Vacuum or
  UvLamp: a *device-level* driver) or a whole `CellDevices` (a *cell-level* driver);
- it raises `DriverError` for bad options (a configuration problem) and `DeviceError` when the hardware
  cannot be reached or does not answer as it should;
- a device holding OS resources (a port, a socket) has a `close()` method; `compose.close_devices` calls it.

A package adds a driver by declaring an entry point in its own pyproject.toml:

    [project.entry-points."microcell.drivers"]
    my-stage = "my_package.stage:make_stage"

Tests and plugins that are not installed as packages call `register(name, factory)` instead (a registered
factory shadows an entry point of the same name).
"""

from __future__ import annotations

import importlib.metadata as metadata
import re
from collections.abc import Callable, Iterable, Iterator, Mapping
from contextlib import contextmanager
from typing import Any

from devices.clock import Clock

GROUP = "microcell.drivers"
"""The entry-point group drivers are registered under."""

DriverFactory = Callable[[dict[str, Any], Clock], object]
"""`factory(options, clock) -> device or CellDevices` (see the module docstring for the contract)."""

MICROCELL_DRIVERS: dict[str, str] = {
    "sim": "devices.drivers.sim:make_cell",
    "serial-stage": "devices.drivers.serial_stage:make_stage",
}
"""The drivers microcell itself ships, as its pyproject.toml registers them in the group."""

RUN_OPTIONS = frozenset({"seed", "faults", "sim_config"})
"""Option keys the runner adds to a cell-level driver's options (see `compose.build_devices`). A cell-level
factory ignores the ones it has no use for."""

_registered: dict[str, DriverFactory] = {}


class DriverError(ValueError):
    """A driver that cannot be found, loaded or configured; the message names the driver and the problem."""


def register(name: str, factory: DriverFactory, *, replace: bool = False) -> None:
    """Register `factory` under `name` without an installed package (tests, local plugins).

    It shadows an entry point of the same name. Registering a name twice is refused unless `replace`.
    """
    if not name or not isinstance(name, str):
        raise DriverError(f"Expected a non-empty driver name, got {name!r}")
    if not callable(factory):
        raise DriverError(f"driver {name!r}: expected a callable factory(options, clock), got {factory!r}")
    if name in _registered and not replace:
        raise DriverError(f"driver {name!r} is already registered ({_registered[name]!r}); pass replace=True")
    _registered[name] = factory


def unregister(name: str) -> None:
    """Forget a driver registered with `register` (no error if it was not)."""
    _registered.pop(name, None)


@contextmanager
def registered(name: str, factory: DriverFactory) -> Iterator[None]:
    """Register `factory` as `name` for the duration of a `with` block (restores what was there)."""
    previous = _registered.get(name)
    register(name, factory, replace=True)
    try:
        yield
    finally:
        if previous is None:
            unregister(name)
        else:
            _registered[name] = previous


def _entry_points() -> list[metadata.EntryPoint]:
    # Every distribution's own entry points, not `entry_points(group=...)`: that keeps one entry point per
    # name, which would hide two packages claiming the same driver name. A distribution found twice on
    # sys.path (the same name) counts once, the first one, as importlib.metadata does.
    found: list[metadata.EntryPoint] = []
    seen: set[str] = set()
    for dist in metadata.distributions():
        name = re.sub(r"[-_.]+", "-", dist.metadata["Name"] or "").lower()
        if name in seen:
            continue
        seen.add(name)
        found.extend(ep for ep in dist.entry_points if ep.group == GROUP)
    return found


def _package(ep: metadata.EntryPoint) -> str:
    dist = getattr(ep, "dist", None)
    return dist.name if dist is not None else f"(module {ep.module})"


def available_drivers() -> dict[str, metadata.EntryPoint]:
    """The installed drivers: entry points of the group `microcell.drivers`, by name (the first one of a
    name; `load_driver` refuses a name that two packages register differently)."""
    found: dict[str, metadata.EntryPoint] = {}
    for ep in _entry_points():
        found.setdefault(ep.name, ep)
    return found


def known_driver_names() -> list[str]:
    """Every name `load_driver` accepts: installed entry points and registered factories, sorted."""
    return sorted(set(available_drivers()) | set(_registered))


def load_driver(name: str) -> DriverFactory:
    """The factory of driver `name`: a registered one, else the installed entry point's object.

    Raises DriverError listing the known names when `name` is unknown, naming both packages when two
    register it differently, and naming the package when it cannot be imported or is not callable.
    """
    if name in _registered:
        return _registered[name]
    candidates = [ep for ep in _entry_points() if ep.name == name]
    if not candidates:
        known = ", ".join(repr(n) for n in known_driver_names()) or "none"
        hint = (f"; it is microcell's own ({MICROCELL_DRIVERS[name]}) but the installed metadata lacks its entry "
                f"point: reinstall microcell (./scripts/setup or pip install -e .)" if name in MICROCELL_DRIVERS
                else "")
        raise DriverError(f"unknown driver {name!r}; known drivers: {known} "
                          f"(entry-point group {GROUP!r}, see docs/drivers.md){hint}")
    distinct = {ep.value: ep for ep in candidates}
    if len(distinct) > 1:
        owners = "; ".join(f"{_package(ep)} ({ep.value})" for ep in distinct.values())
        raise DriverError(f"driver {name!r} is registered by more than one package: {owners}")
    ep = candidates[0]
    try:
        factory = ep.load()
    except Exception as error:  # any import-time failure of a third-party package
        raise DriverError(f"driver {name!r} from package {_package(ep)} failed to load ({ep.value}): "
                          f"{type(error).__name__}: {error}") from error
    if not callable(factory):
        raise DriverError(f"driver {name!r} from package {_package(ep)}: {ep.value} is not callable "
                          f"(expected a factory(options, clock))")
    return factory


def check_options(driver: str, options: Mapping[str, Any], allowed: Iterable[str], *,
                  required: Iterable[str] = (), run_options: bool = False) -> None:
    """Refuse option keys a factory does not know, and missing required ones, with a DriverError naming
    them. With `run_options`, the runner's keys (RUN_OPTIONS) are accepted too."""
    allowed_set = set(allowed) | (RUN_OPTIONS if run_options else set())
    unknown = sorted(set(options) - allowed_set)
    if unknown:
        raise DriverError(f"driver {driver!r}: unknown options {unknown}; "
                          f"expected some of {sorted(allowed_set)}")
    missing = sorted(set(required) - set(options))
    if missing:
        raise DriverError(f"driver {driver!r}: missing required options {missing}")


_MISSING: Any = object()


def option(driver: str, options: Mapping[str, Any], key: str, kind: type | tuple[type, ...],
           default: Any = _MISSING) -> Any:
    """`options[key]` checked to be of `kind` (DriverError naming the key otherwise); `default` when
    absent (DriverError when absent and no default). An int is accepted where a float is expected."""
    if key not in options:
        if default is _MISSING:
            raise DriverError(f"driver {driver!r}: missing required option {key!r}")
        return default
    value = options[key]
    kinds = kind if isinstance(kind, tuple) else (kind,)
    if float in kinds and isinstance(value, int) and not isinstance(value, bool):
        return float(value)
    ok = False if isinstance(value, bool) and bool not in kinds else isinstance(value, kinds)
    if not ok:
        names = " or ".join(k.__name__ for k in kinds)
        raise DriverError(f"driver {driver!r}: option {key!r} must be {names}, got {value!r}")
    return value
