"""The driver seam: the entry-point registry, programmatic registration, the [devices] config shape and
composing a cell from a cell-level driver and per-device overrides."""

from __future__ import annotations

import importlib
import sys
import textwrap
import tomllib
from collections.abc import Iterator
from importlib.metadata import EntryPoint
from pathlib import Path
from typing import Any

import pytest

from devices.clock import Clock, SimClock
from devices.drivers import registry
from devices.drivers.compose import (
    DEVICE_PROTOCOLS,
    DevicesSpec,
    build_devices,
    check_driver_names,
    close_devices,
    parse_devices_config,
)
from devices.drivers.registry import (
    GROUP,
    MICROCELL_DRIVERS,
    DriverError,
    available_drivers,
    known_driver_names,
    load_driver,
    register,
    registered,
    unregister,
)
from devices.drivers.serial_stage import SerialStage, make_stage
from devices.drivers.sim import SIM_EXTRA, make_cell
from devices.drivers.stage_controller_sim import StageControllerSim, sim_stage
from devices.fakes import FakeStage, fake_cell
from devices.protocols import CellDevices, Stage
from devices.sim import SimCell

REPO = Path(__file__).resolve().parents[2]


def fake_cell_driver(options: dict[str, Any], clock: Clock) -> CellDevices:
    registry.check_options("fake-cell", options, (), run_options=True)
    return fake_cell(clock)


def fake_stage_driver(options: dict[str, Any], clock: Clock) -> FakeStage:
    registry.check_options("fake-stage", options, ("name", "z"))
    return FakeStage(options.get("name", "stage"), ("x", "y", "z"), {"x": 0.0, "y": 0.0, "z": options.get("z", 0.0)})


@pytest.fixture
def microcell_drivers() -> Iterator[None]:
    """microcell's own drivers, registered programmatically (an editable install's entry points are only
    refreshed when pyproject.toml changes), plus two fakes."""
    added = []
    for name, value in MICROCELL_DRIVERS.items():
        if name not in available_drivers():
            register(name, EntryPoint(name, value, GROUP).load())
            added.append(name)
    register("fake-cell", fake_cell_driver)
    register("fake-stage", fake_stage_driver)
    yield
    for name in [*added, "fake-cell", "fake-stage"]:
        unregister(name)


def make_distribution(root: Path, name: str, entry_points: dict[str, str], module: str = "") -> None:
    """A minimal installed distribution (dist-info with entry points) under `root`, plus a module."""
    info = root / f"{name}-1.0.dist-info"
    info.mkdir(parents=True)
    (info / "METADATA").write_text(f"Metadata-Version: 2.1\nName: {name}\nVersion: 1.0\n")
    lines = "\n".join(f"{k} = {v}" for k, v in entry_points.items())
    (info / "entry_points.txt").write_text(f"[{GROUP}]\n{lines}\n")
    if module:
        (root / f"{name.replace('-', '_')}.py").write_text(textwrap.dedent(module))


@pytest.fixture
def plugin_path(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Iterator[Path]:
    monkeypatch.syspath_prepend(str(tmp_path))
    importlib.invalidate_caches()
    before = set(sys.modules)
    yield tmp_path
    for module in set(sys.modules) - before:
        if module.startswith("acme_"):
            del sys.modules[module]


# --- the registry ------------------------------------------------------------------------------------

def test_unknown_name_lists_the_known_ones() -> None:
    with registered("my-stage", fake_stage_driver), pytest.raises(DriverError) as info:
        load_driver("no-such-driver")
    message = str(info.value)
    assert "unknown driver 'no-such-driver'" in message
    assert "'my-stage'" in message
    assert GROUP in message
    assert isinstance(info.value, ValueError)


def test_register_load_and_unregister() -> None:
    register("my-stage", fake_stage_driver)
    try:
        assert load_driver("my-stage") is fake_stage_driver
        assert "my-stage" in known_driver_names()
        with pytest.raises(DriverError, match="already registered"):
            register("my-stage", fake_cell_driver)
        register("my-stage", fake_cell_driver, replace=True)
        assert load_driver("my-stage") is fake_cell_driver
    finally:
        unregister("my-stage")
    assert "my-stage" not in known_driver_names()
    with pytest.raises(DriverError, match="unknown driver"):
        load_driver("my-stage")


def test_registered_restores_what_was_there() -> None:
    with registered("my-stage", fake_stage_driver):
        with registered("my-stage", fake_cell_driver):
            assert load_driver("my-stage") is fake_cell_driver
        assert load_driver("my-stage") is fake_stage_driver
    assert "my-stage" not in known_driver_names()


@pytest.mark.parametrize("bad", [None, 3, "not callable"])
def test_register_refuses_what_is_not_a_factory(bad: object) -> None:
    with pytest.raises(DriverError, match="callable"):
        register("bad", bad)  # type: ignore[arg-type]
    with pytest.raises(DriverError, match="non-empty"):
        register("", fake_cell_driver)


def test_entry_points_of_an_installed_package_are_found(plugin_path: Path) -> None:
    make_distribution(plugin_path, "acme-stages", {"acme-stage": "acme_stages:make"}, """
        from devices.fakes import FakeStage

        def make(options, clock):
            return FakeStage(options.get("name", "acme"), ("x",), {"x": 0.0})
    """)
    found = available_drivers()
    assert found["acme-stage"].value == "acme_stages:make"
    assert "acme-stage" in known_driver_names()
    stage = load_driver("acme-stage")({"name": "w1"}, SimClock())
    assert isinstance(stage, Stage)
    assert stage.name == "w1"


def test_a_package_that_fails_to_load_is_named(plugin_path: Path) -> None:
    make_distribution(plugin_path, "acme-broken", {"acme-broken": "acme_broken_missing:make"})
    with pytest.raises(DriverError) as info:
        load_driver("acme-broken")
    message = str(info.value)
    assert "acme-broken" in message
    assert "failed to load" in message
    assert "ModuleNotFoundError" in message


def test_an_entry_point_that_is_not_callable_is_named(plugin_path: Path) -> None:
    make_distribution(plugin_path, "acme-const", {"acme-const": "acme_const:FACTORY"}, "FACTORY = 42\n")
    with pytest.raises(DriverError, match="from package acme-const: acme_const:FACTORY is not callable"):
        load_driver("acme-const")


def test_two_packages_registering_one_name_differently_are_refused(plugin_path: Path) -> None:
    make_distribution(plugin_path / "a", "acme-one", {"acme-x": "acme_one:make"})
    make_distribution(plugin_path / "b", "acme-two", {"acme-x": "acme_two:make"})
    sys.path[:0] = [str(plugin_path / "a"), str(plugin_path / "b")]
    try:
        with pytest.raises(DriverError) as info:
            load_driver("acme-x")
        assert "acme-one" in str(info.value)
        assert "acme-two" in str(info.value)
    finally:
        del sys.path[:2]


def test_a_registered_factory_shadows_an_entry_point(plugin_path: Path) -> None:
    make_distribution(plugin_path, "acme-shadow", {"acme-shadow": "acme_shadow_missing:make"})
    with registered("acme-shadow", fake_stage_driver):
        assert load_driver("acme-shadow") is fake_stage_driver


def test_a_missing_builtin_entry_point_says_to_reinstall(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(registry, "_entry_points", list)
    with pytest.raises(DriverError, match="reinstall microcell"):
        load_driver("serial-stage")


@pytest.mark.parametrize("name", sorted(MICROCELL_DRIVERS))
def test_microcell_drivers_resolve(name: str) -> None:
    factory = EntryPoint(name, MICROCELL_DRIVERS[name], GROUP).load()
    assert callable(factory)


def test_pyproject_registers_microcell_drivers() -> None:
    project = tomllib.loads((REPO / "pyproject.toml").read_text(encoding="utf-8"))["project"]
    declared = project.get("entry-points", {}).get(GROUP)
    if declared is None:
        pytest.skip(f'pyproject.toml has no [project.entry-points."{GROUP}"] yet')
    assert declared == MICROCELL_DRIVERS


def test_option_checks_name_the_key() -> None:
    with pytest.raises(DriverError, match="option 'n' must be int"):
        registry.option("d", {"n": True}, "n", int)
    with pytest.raises(DriverError, match="missing required option 'n'"):
        registry.option("d", {}, "n", int)
    assert registry.option("d", {"t": 1}, "t", float) == 1.0
    assert registry.option("d", {}, "t", float, 0.5) == 0.5
    with pytest.raises(DriverError, match="unknown options \\['seed'\\]"):
        registry.check_options("d", {"seed": 1}, ())
    registry.check_options("d", {"seed": 1}, (), run_options=True)


# --- the [devices] config --------------------------------------------------------------------------------

def test_the_default_is_the_simulated_cell() -> None:
    assert parse_devices_config(None) == DevicesSpec()
    assert parse_devices_config({}).driver == "sim"


def test_config_shape_parses() -> None:
    spec = parse_devices_config(tomllib.loads(textwrap.dedent("""
        [devices]
        driver = "sim"

        [devices.w4]
        driver = "serial-stage"
        port = "/dev/ttyUSB0"
        timeout_s = 0.5

        [devices.extras.force]
        driver = "acme-force"
        range_n = 2.0
    """))["devices"])
    assert spec.driver == "sim"
    assert spec.overrides["w4"].driver == "serial-stage"
    assert spec.overrides["w4"].options == {"port": "/dev/ttyUSB0", "timeout_s": 0.5}
    assert spec.extras["force"].options == {"range_n": 2.0}
    with pytest.raises(DriverError, match="devices.extras.force.driver: unknown driver 'acme-force'"):
        check_driver_names(spec, ["serial-stage", "sim"])


@pytest.mark.parametrize(("data", "message"), [
    ({"w7": {"driver": "x"}}, "devices: unknown keys \\['w7'\\]"),
    ({"driver": 3}, "devices.driver: expected a driver name"),
    ({"w4": {"port": "/dev/ttyUSB0"}}, "devices.w4.driver: expected a driver name"),
    ({"w4": "serial-stage"}, "devices.w4: expected a table"),
    ({"options": 3}, "devices.options: expected a table"),
    ({"options": {"seed": 3}}, "set by the runner"),
    ({"extras": {"f": {}}}, "devices.extras.f.driver"),
])
def test_bad_config_names_the_key(data: dict[str, Any], message: str) -> None:
    with pytest.raises(DriverError, match=message):
        parse_devices_config(data)


def test_every_cell_device_has_a_protocol() -> None:
    fields = {f for f in CellDevices.__dataclass_fields__ if f != "extras"}
    assert set(DEVICE_PROTOCOLS) == fields


# --- composing a cell --------------------------------------------------------------------------------------

def test_cell_driver_with_overrides(microcell_drivers: None) -> None:
    clock = SimClock()
    spec = parse_devices_config({"driver": "fake-cell", "w4": {"driver": "fake-stage", "z": 2.0},
                                 "extras": {"spare": {"driver": "fake-stage"}}})
    devices = build_devices(spec, clock, run_options={"seed": 1, "faults": [], "sim_config": None})
    assert isinstance(devices.w4, FakeStage)
    assert devices.w4.name == "w4"  # the key, passed as the option `name`
    assert devices.w4.position()["z"] == 2.0
    assert isinstance(devices.extras["spare"], FakeStage)
    assert devices.w1.name == "w1"


def test_serial_stage_override_over_a_pty(microcell_drivers: None) -> None:
    clock = SimClock()
    with StageControllerSim(sim_stage("w4", clock)) as ctl:
        spec = parse_devices_config({"driver": "fake-cell",
                                     "w4": {"driver": "serial-stage", "port": ctl.port, "timeout_s": 2.0}})
        devices = build_devices(spec, clock)
        assert isinstance(devices.w4, SerialStage)
        assert devices.w4.name == "w4"
        devices.w4.move_to({"x": 1.0})
        assert ctl.received[-1] == "MOV x 1.000000 mm"
        assert close_devices(devices) == []
    with pytest.raises(Exception, match="link_closed"):
        devices.w4.position()


def test_a_device_driver_of_the_wrong_kind_is_refused(microcell_drivers: None) -> None:
    clock = SimClock()
    with registered("not-a-camera", fake_stage_driver):
        spec = parse_devices_config({"driver": "fake-cell", "c1": {"driver": "not-a-camera"}})
        with pytest.raises(DriverError, match="devices.c1: driver 'not-a-camera' returned FakeStage, "
                                              "which is not a Camera"):
            build_devices(spec, clock)


def test_levels_are_not_mixed_up(microcell_drivers: None) -> None:
    clock = SimClock()
    with pytest.raises(DriverError, match="expected CellDevices"):
        build_devices(parse_devices_config({"driver": "fake-stage"}), clock)
    with registered("lenient-cell", lambda options, clock: fake_cell(clock)), \
            pytest.raises(DriverError, match="devices.w1: driver 'lenient-cell' is a cell-level driver"):
        build_devices(parse_devices_config({"driver": "fake-cell", "w1": {"driver": "lenient-cell"}}), clock)


def test_devices_built_before_a_failure_are_closed(microcell_drivers: None) -> None:
    clock = SimClock()
    closed: list[str] = []

    class Closable(FakeStage):
        def close(self) -> None:
            closed.append(self.name)

    def closable(options: dict[str, Any], clock: Clock) -> Closable:
        return Closable(options["name"], ("x", "y", "z"), {"x": 0.0, "y": 0.0, "z": 0.0})

    with registered("closable", closable):
        spec = parse_devices_config({"driver": "fake-cell", "w1": {"driver": "closable"},
                                     "w4": {"driver": "no-such-driver"}})
        with pytest.raises(DriverError, match="unknown driver 'no-such-driver'"):
            build_devices(spec, clock)
    assert closed == ["w1"]


def test_close_devices_reports_problems_and_goes_on() -> None:
    clock = SimClock()

    class Stubborn(FakeStage):
        def close(self) -> None:
            raise OSError("port busy")

    class Fine(FakeStage):
        closed = False

        def close(self) -> None:
            self.closed = True

    start = {"x": 0.0, "y": 0.0, "z": 0.0}
    fine = Fine("w4", ("x", "y", "z"), start)
    devices = fake_cell(clock, w1=Stubborn("w1", ("x", "y", "z"), start), w4=fine)
    assert close_devices(devices) == ["w1: OSError: port busy"]
    assert fine.closed


# --- the "sim" driver ----------------------------------------------------------------------------------------

def test_sim_driver_builds_the_simulated_cell() -> None:
    clock = SimClock()
    devices = make_cell({"seed": 3, "faults": ["stage-stall@5:w4"]}, clock)
    cell = devices.extras[SIM_EXTRA]
    assert isinstance(cell, SimCell)
    assert cell.seed == 3
    assert devices.w4 is cell.w4
    assert [f.name for f in cell.faults] == ["stage-stall"]


@pytest.mark.parametrize(("options", "message"), [
    ({"seed": "3"}, "option 'seed' must be int"),
    ({"faults": ["no-such-fault"]}, "driver 'sim'"),
    ({"sim_config": {"no_such_section": {}}}, "not a valid SimConfig"),
    ({"speed": 2}, "unknown options \\['speed'\\]"),
])
def test_sim_driver_refuses_bad_options(options: dict[str, Any], message: str) -> None:
    with pytest.raises(DriverError, match=message):
        make_cell(options, SimClock())


def test_sim_cell_with_a_serial_stage_override(microcell_drivers: None) -> None:
    clock = SimClock()
    with StageControllerSim(sim_stage("w1", clock)) as ctl:
        spec = parse_devices_config({"w1": {"driver": "serial-stage", "port": ctl.port, "timeout_s": 2.0}})
        devices = build_devices(spec, clock, run_options={"seed": 0, "faults": []})
        try:
            assert isinstance(devices.extras[SIM_EXTRA], SimCell)
            assert isinstance(devices.w1, SerialStage)
            assert not isinstance(devices.w4, SerialStage)
        finally:
            close_devices(devices)
    assert make_stage is load_driver("serial-stage")
