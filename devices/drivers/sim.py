"""Driver "sim": the whole simulated cell (`devices.sim.SimCell`) as a cell-level driver."""

from __future__ import annotations

from typing import Any

from pydantic import ValidationError

from devices.clock import Clock
from devices.drivers.registry import DriverError, check_options, option
from devices.protocols import CellDevices
from devices.sim import SimCell, SimConfig

SIM_EXTRA = "sim"
"""Key of the SimCell in the returned `CellDevices.extras` (the runner's and evaluator's view of truth)."""


def make_cell(options: dict[str, Any], clock: Clock) -> CellDevices:
    """The simulated cell's devices, with the SimCell itself in `extras["sim"]`.

    Options (the runner passes the first three, see `compose.build_devices`): `seed` (int, default 0),
    `faults` (list of fault specs `name[@time_s][:device]`, default none), `sim_config` (a SimConfig or its
    dict, default SimConfig()). No other options.
    """
    driver = "sim"
    check_options(driver, options, ("seed", "faults", "sim_config"))
    seed = option(driver, options, "seed", int, 0)
    faults = option(driver, options, "faults", (list, tuple), ())
    raw_config = option(driver, options, "sim_config", (SimConfig, dict), None)
    try:
        config = raw_config if isinstance(raw_config, SimConfig) else SimConfig.model_validate(raw_config or {})
    except ValidationError as error:
        raise DriverError(f"driver 'sim': option 'sim_config' is not a valid SimConfig: {error}") from None
    try:
        cell = SimCell(config, seed, clock, faults=list(faults))
    except ValueError as error:  # a bad fault spec
        raise DriverError(f"driver 'sim': {error}") from None
    cell.devices.extras[SIM_EXTRA] = cell
    return cell.devices
