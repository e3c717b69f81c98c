"""Device drivers: the hardware seam.

Drivers are factories `factory(options, clock) -> device | CellDevices`, found by name through the
entry-point group `microcell.drivers` (`registry`) and chosen in the config's `[devices]` section
(`compose`). microcell ships "sim" (the simulated cell, `devices.drivers.sim:make_cell`) and "serial-stage"
(`devices.drivers.serial_stage:make_stage`, a Stage over a plain-text serial protocol, `stage_wire`),
with a simulated controller for it on a pseudo-terminal (`stage_controller_sim`). docs/drivers.md says
how to add one.

This package imports only the registry here, so that importing it pulls in neither the simulator nor any
hardware module.
"""

from devices.drivers.registry import (
    GROUP,
    DriverError,
    DriverFactory,
    available_drivers,
    known_driver_names,
    load_driver,
    register,
    registered,
    unregister,
)

__all__ = [
    "GROUP",
    "DriverError",
    "DriverFactory",
    "available_drivers",
    "known_driver_names",
    "load_driver",
    "register",
    "registered",
    "unregister",
]
