"""Issue 10, validation that means physics: every config value and CLI number is bounded to a physically
meaningful range and the combinations are checked ([process] against the simulated cell, the lift against
W4's soft limit), so that nothing the loader accepts can overflow the simulator or the runner, or hang them.

The examples of the issue are refused with one clear line naming the key; a property draws configs from
the declared bounds: each validates or is a ConfigError, and for the accepted ones the simulator's
arithmetic (move durations, cure time, blur) stays finite.
"""

from __future__ import annotations

import math
import os
import stat
import threading
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Annotated, Any, get_args, get_origin

import annotated_types
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from pydantic import BaseModel
from pydantic.fields import FieldInfo

import cell.config
from behaviors.params import MAX_FOCUS_SAMPLES
from cell.cli import _pause_spec, build_parser, main
from cell.config import CellConfig, ConfigError, check_process_fits_sim, config_from_dict, load_config
from devices.clock import NS_PER_S, SimClock
from devices.drivers.registry import known_driver_names
from devices.protocols import InterlockError
from devices.sim.config import SimConfig
from devices.sim.faults import MAX_FAULT_TIME_S, parse_fault
from devices.sim.glue import Glue
from devices.sim.stages import SimStage, quantise
from devices.sim.views import defocus_sigma_px

INT64_MAX = 2**63 - 1


@pytest.fixture(scope="module", autouse=True)
def _drivers_looked_up_once() -> Iterator[None]:
    """The driver names of the installed entry points, looked up once (each lookup costs 0.1 s or more)."""
    names = known_driver_names()
    with pytest.MonkeyPatch.context() as patch:
        patch.setattr(cell.config, "known_driver_names", lambda: names)
        yield

# --- every number of the config is bounded on both sides ----------------------------------------------


@dataclass(frozen=True)
class Leaf:
    """One number of the config: its dotted key (a tuple element has its index) and its bounds."""

    key: str
    kind: type
    lo: float | None
    lo_open: bool
    hi: float | None
    hi_open: bool
    optional: bool = False


def _bounds(metadata: list[Any]) -> tuple[float | None, bool, float | None, bool]:
    lo: float | None = None
    hi: float | None = None
    lo_open = hi_open = False
    for item in metadata:
        if isinstance(item, FieldInfo):
            inner = _bounds(item.metadata)
            if inner[0] is not None:
                lo, lo_open = inner[0], inner[1]
            if inner[2] is not None:
                hi, hi_open = inner[2], inner[3]
        elif isinstance(item, annotated_types.Ge):
            lo, lo_open = float(item.ge), False  # type: ignore[arg-type]
        elif isinstance(item, annotated_types.Gt):
            lo, lo_open = float(item.gt), True  # type: ignore[arg-type]
        elif isinstance(item, annotated_types.Le):
            hi, hi_open = float(item.le), False  # type: ignore[arg-type]
        elif isinstance(item, annotated_types.Lt):
            hi, hi_open = float(item.lt), True  # type: ignore[arg-type]
    return lo, lo_open, hi, hi_open


def _numeric(annotation: Any) -> tuple[type, bool] | None:
    """(float or int, optional) of a number's annotation, None for anything else."""
    if annotation in (float, int):
        return annotation, False
    args = get_args(annotation)
    if type(None) in args and len(args) == 2:
        other = next(a for a in args if a is not type(None))
        if other in (float, int):
            return other, True
    return None


def _leaves(model: type[BaseModel], prefix: str = "") -> Iterator[Leaf]:
    for name, field in model.model_fields.items():
        key, annotation = prefix + name, field.annotation
        if isinstance(annotation, type) and issubclass(annotation, BaseModel):
            yield from _leaves(annotation, key + ".")
        elif get_origin(annotation) is tuple and Ellipsis not in get_args(annotation):
            for index, element in enumerate(get_args(annotation)):
                base, metadata = (get_args(element)[0], list(get_args(element)[1:])) \
                    if get_origin(element) is Annotated else (element, [])
                if _numeric(base):
                    yield Leaf(f"{key}.{index}", base, *_bounds(metadata))
        elif (numeric := _numeric(annotation)) is not None:
            yield Leaf(key, numeric[0], *_bounds(field.metadata), optional=numeric[1])


LEAVES = tuple(_leaves(CellConfig))


def test_every_number_of_the_config_has_a_lower_and_an_upper_bound() -> None:
    assert len(LEAVES) > 150  # the walk reaches [run], [process], [control.*] and every table of [sim]
    unbounded = [leaf.key for leaf in LEAVES if leaf.lo is None or leaf.hi is None]
    assert unbounded == []


def test_the_defaults_are_valid_and_unchanged() -> None:
    config = config_from_dict({})
    assert config == CellConfig()
    assert config.sim == SimConfig()
    assert (config.sim.glue.uv_intensity, config.sim.glue.cure_dose_s, config.sim.w4.z.speed_per_s) == (1.0, 10.0, 1.0)
    assert (config.run.tick_s, config.run.max_sim_time_s, config.process.lift_clear_mm) == (0.1, 1200.0, 1.0)


# --- the issue's examples, and more of each kind ---------------------------------------------------------


def _servo(**changes: float) -> str:
    values = {"kp": 0.05, "ki": 0.38, "period_s": 0.9, "tolerance": 0.6, "max_step": 40.0, **changes}
    return "[control.centre]\n" + "".join(f"{key} = {value!r}\n" for key, value in values.items())


REFUSED = [
    # overflow of the tick path (issue 10, class 2)
    ("[sim.glue]\nuv_intensity = 1e-300\n", "sim.glue.uv_intensity"),
    ("[sim.w4.z]\nspeed_per_s = 1e-300\n", "sim.w4.z.speed_per_s"),
    ("[sim.w1.x]\nresolution = 1e-300\n", "sim.w1.x.resolution"),
    ("[sim.c1]\ndepth_of_field_um = 1e-300\n", "sim.c1.depth_of_field_um"),
    ("[sim.c2]\num_per_px = 1e-300\n", "sim.c2.um_per_px"),
    ("[sim.ltmi]\nreading_time_s = 1e-300\n", "sim.ltmi.reading_time_s"),
    ("[sim.w4.z]\nmax = 1e300\n", "sim.w4.z.max"),
    ("[sim.machine]\nw4_start_mm = [10.0, 10.0, 1e300]\n", "sim.machine.w4_start_mm.2"),
    ("[sim.stains]\ncount = [1, 1000000000]\n", "sim.stains.count.1"),
    ("[sim.disturbances]\nvibration_fault_px = [1.0, 1e300]\n", "sim.disturbances.vibration_fault_px.1"),
    ("[run]\ntick_s = 1e-300\n", "run.tick_s"),
    ("[run]\nmax_sim_time_s = 1e12\n", "run.max_sim_time_s"),
    ('[run]\nfaults = ["estop@1e300"]\n', "run.faults.0"),
    ("[run.preparation]\na_center_xy_mm = [3.0, 2.0]\na_top_z_mm = 1e300\nb_center_xy_mm = [0.0, 0.0]\n"
     "b_floor_z_mm = 0.0\n", "run.preparation.a_top_z_mm"),
    (_servo(kp=1e6), "control.centre.kp"),
    (_servo(max_step=1e300), "control.centre.max_step"),
    (_servo(period_s=1e-300), "control.centre.period_s"),
    ("[process]\nfocus_step_mm = 1e-300\n", "process.focus_step_mm"),
    ("[process]\nfocus_step_mm = 0.001\na_focus_half_range_mm = 2.0\n", "a_focus_half_range_mm"),  # 4000 frames
    # success that is no assembly (class 8), the lift refused by the soft limit (class 3)
    ("[process]\nglue_gap_um = 30\n", "glue_gap_um"),
    ("[process]\na_thickness_mm = 0.022\n", "process.a_thickness_mm"),
    ("[process]\nlift_clear_mm = 30\n", "process.lift_clear_mm"),
    ("[process]\nlift_clear_mm = 0.01\n", "process.lift_clear_mm"),
    ("[process]\nb_counterbore_radius_mm = 1.6\n", "process.b_counterbore_radius_mm"),
    ("[process]\nb_counterbore_depth_mm = 0.07\n", "process.b_counterbore_depth_mm"),
    ("[process]\nglue_gap_um = 2.5\nmin_gap_um = 3.0\n", "min_gap_um"),
    ("[process]\ncure_time_s = 5.0\n", "process.cure_time_s"),
    ("[sim.glue]\nbond_gap_min_um = 12.0\ntarget_gap_um = 15.0\n", "process.glue_gap_um"),
    ("[sim.parts]\na_thickness_mm = 0.022\n", "sim.parts.a_thickness_mm"),
    ("[sim.w4.z]\nmax = 5.5\n", "process.lift_clear_mm"),
]


def _write(folder: Path, text: str) -> Path:
    path = folder / "cell.toml"
    path.write_text(text, encoding="utf-8")
    return path


@pytest.mark.parametrize(("text", "key"), REFUSED)
def test_a_value_out_of_its_physical_range_is_a_config_error_naming_the_key(
    tmp_path: Path, text: str, key: str
) -> None:
    path = _write(tmp_path, text)
    with pytest.raises(ConfigError) as caught:
        load_config(path)
    message = str(caught.value)
    assert str(path) in message
    assert key in message
    assert "\n" not in message
    assert len(message) < 600


@pytest.mark.parametrize(("text", "key"), [
    ("[process]\nglue_gap_um = 30\n", "glue_gap_um"),
    ("[process]\na_thickness_mm = 0.022\n", "process.a_thickness_mm"),
    ("[process]\nlift_clear_mm = 30\n", "process.lift_clear_mm"),
    ("[sim.glue]\nuv_intensity = 1e-300\n", "sim.glue.uv_intensity"),
    ("[sim.w4.z]\nspeed_per_s = 1e-300\n", "sim.w4.z.speed_per_s"),
])
def test_cell_run_refuses_the_issues_examples_with_one_line_and_exit_2(
    tmp_path: Path, text: str, key: str, capsys: pytest.CaptureFixture[str]
) -> None:
    path = _write(tmp_path, text)
    out = tmp_path / "run.mcap"
    assert main(["run", "--config", str(path), "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert err.startswith("cell: error: ")
    assert err.count("\n") == 1
    assert key in err
    assert not out.exists()


def test_the_simulator_cross_checks_name_both_sides() -> None:
    base = CellConfig()
    with pytest.raises(ValueError, match=r"process\.a_outer_radius_mm.*sim\.parts\.a_outer_radius_mm.*10 um"):
        check_process_fits_sim(base.process.model_copy(update={"a_outer_radius_mm": 1.52}), base.sim)
    with pytest.raises(ValueError, match=r"sim\.glue\.bond_gap_min_um, sim\.glue\.bond_gap_max_um"):
        check_process_fits_sim(base.process.model_copy(update={"glue_gap_um": 1.0}), base.sim)
    with pytest.raises(ValueError, match=r"sim\.machine\.w4_start_mm z 5 \+ lift > sim\.w4\.z\.max = 25"):
        check_process_fits_sim(base.process.model_copy(update={"lift_clear_mm": 20.5}), base.sim)


def test_within_the_machining_tolerance_the_operators_figures_are_accepted(tmp_path: Path) -> None:
    # 4 um off A's thickness, 9 um off the counterbore radius: the parts are these, as made
    config = load_config(_write(tmp_path, "[process]\na_thickness_mm = 0.034\nb_counterbore_radius_mm = 1.534\n"))
    assert (config.process.a_thickness_mm, config.process.b_counterbore_radius_mm) == (0.034, 1.534)
    # a glue gap inside the bonding range, a lift that fits: as the operator likes
    config = load_config(_write(tmp_path, "[process]\nglue_gap_um = 24.0\nlift_clear_mm = 20.0\n"))
    assert (config.process.glue_gap_um, config.process.lift_clear_mm) == (24.0, 20.0)


def test_without_the_simulator_process_is_not_checked_against_sim() -> None:
    # another cell-level driver: [sim] is not the cell, the operator's figures are all there is
    data = {"devices": {"driver": "serial-stage"}, "process": {"a_thickness_mm": 0.022, "lift_clear_mm": 30.0}}
    config = config_from_dict(data)
    assert config.process.a_thickness_mm == 0.022


# --- CLI numbers ----------------------------------------------------------------------------------------


@pytest.mark.parametrize(("argv", "option"), [
    (["calibrate", "--seed", "-1"], "--seed"),
    (["calibrate", "--seed", "4294967296"], "--seed"),
    (["run", "--seed", "-1"], "--seed"),
    (["run", "--seed", "9" * 5000], "--seed"),
    (["campaign", "--seed", "-5"], "--seed"),
    (["run", "--pause-at", "10:inf"], "--pause-at"),
    (["run", "--pause-at", "10:1e12"], "--pause-at"),
    (["run", "--pause-at", "nan:1"], "--pause-at"),
    (["run", "--pause-at", "7201:1"], "--pause-at"),
    (["run", "--pause-at", "10"], "--pause-at"),
    (["campaign", "--trials", "10000000000"], "--trials"),
    (["campaign", "--trials", "0"], "--trials"),
    (["campaign", "--workers", "0"], "--workers"),
    (["campaign", "--workers", "257"], "--workers"),
    (["replay", "x.mcap", "--at-time", "inf"], "--at-time"),
    (["replay", "x.mcap", "--at-time", "-1"], "--at-time"),
    (["replay", "x.mcap", "--at-tick", "-1"], "--at-tick"),
])
def test_a_cli_number_out_of_range_exits_2_with_one_error_line(
    argv: list[str], option: str, tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
    capsys: pytest.CaptureFixture[str]
) -> None:
    monkeypatch.chdir(tmp_path)  # nothing may be written, but if it were: not into the checkout
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert "Traceback" not in err
    assert err.count("\n") == 1  # one line, no usage block
    assert err.startswith(f"cell: error: {argv[0]}: argument {option}")
    assert len(err) < 300
    assert list(tmp_path.iterdir()) == []


def test_cell_run_refuses_a_fault_time_beyond_any_run(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "run.mcap"
    assert main(["run", "--fault", "estop@1e300", "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert err.startswith("cell: error: ")
    assert err.count("\n") == 1
    assert "estop@1e300" in err
    assert not out.exists()


def test_cli_numbers_at_their_bounds_are_accepted() -> None:
    parser = build_parser()
    assert parser.parse_args(["run", "--seed", "0"]).seed == 0
    assert parser.parse_args(["calibrate", "--seed", str(2**32 - 1)]).seed == 2**32 - 1
    assert parser.parse_args(["campaign", "--trials", "100000", "--workers", "256"]).trials == 100_000
    assert parser.parse_args(["replay", "x", "--at-time", "0", "--at-tick", "0"]).at_time == 0.0
    assert _pause_spec("7200:7200") == (7200.0, 7200.0)
    assert _pause_spec("0:0") == (0.0, 0.0)


@pytest.mark.parametrize("spec", ["estop@1e300", "estop@inf", "stage-stall@7200.5:w4", "stain@-0.5"])
def test_a_fault_time_must_be_finite_and_within_a_run(spec: str) -> None:
    with pytest.raises(ValueError, match=spec.replace(".", r"\.")):
        parse_fault(spec)


def test_the_latest_fault_time_is_accepted() -> None:
    assert parse_fault(f"estop@{MAX_FAULT_TIME_S:g}").at_ns == round(MAX_FAULT_TIME_S * NS_PER_S)


# --- a --config that is no regular file is refused without opening it ----------------------------------


def _refused_quickly(path: Path) -> str:
    """The ConfigError of load_config(path), which must come within 5 s (a FIFO would block for ever)."""
    outcome: list[BaseException | None] = []

    def load() -> None:
        try:
            load_config(path)
            outcome.append(None)
        except BaseException as error:  # noqa: BLE001 - handed to the test's thread
            outcome.append(error)

    thread = threading.Thread(target=load, daemon=True)
    thread.start()
    thread.join(5.0)
    assert not thread.is_alive(), f"load_config({path}) blocked"
    assert isinstance(outcome[0], ConfigError), outcome
    return str(outcome[0])


@pytest.mark.skipif(not hasattr(os, "mkfifo"), reason="no FIFOs here")
def test_a_fifo_as_config_is_refused_without_blocking(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    fifo = tmp_path / "cell.toml"
    os.mkfifo(fifo)
    assert "not a regular file (a FIFO)" in _refused_quickly(fifo)
    assert stat.S_ISFIFO(os.stat(fifo).st_mode)
    assert main(["tree", "--config", str(fifo)]) == 2
    assert capsys.readouterr().err.startswith("cell: error: cannot read config file")


def test_a_directory_or_a_device_as_config_is_refused(tmp_path: Path) -> None:
    assert "a directory" in _refused_quickly(tmp_path)
    if Path("/dev/null").exists():
        assert "a character device" in _refused_quickly(Path("/dev/null"))


def test_a_huge_file_as_config_is_refused(tmp_path: Path) -> None:
    path = tmp_path / "huge.toml"
    with open(path, "wb") as file:
        file.truncate(2 << 20)  # sparse: 2 MiB of NULs
    assert "too large" in _refused_quickly(path)


# --- property: values drawn within the declared bounds ----------------------------------------------------


def _value(leaf: Leaf) -> st.SearchStrategy[Any]:
    assert leaf.lo is not None
    assert leaf.hi is not None
    if leaf.kind is int:
        values: st.SearchStrategy[Any] = st.integers(int(leaf.lo) + leaf.lo_open, int(leaf.hi) - leaf.hi_open)
    else:
        edges = [bound for bound, is_open in ((leaf.lo, leaf.lo_open), (leaf.hi, leaf.hi_open)) if not is_open]
        inside = st.floats(leaf.lo, leaf.hi, exclude_min=leaf.lo_open, exclude_max=leaf.hi_open,
                           allow_nan=False, allow_infinity=False)
        values = st.one_of(st.sampled_from(edges), inside) if edges else inside
    return st.one_of(st.none(), values) if leaf.optional else values


def _set(data: dict[str, Any], key: str, value: Any) -> None:
    *parents, last = key.split(".")
    node: Any = data
    for part in parents:
        node = node[int(part)] if isinstance(node, list) else node[part]
    if isinstance(node, list):
        node[int(last)] = value
    else:
        node[last] = value


def _default_data() -> dict[str, Any]:
    return CellConfig().model_dump(mode="json")  # tuples as lists, as TOML gives them


@st.composite
def _bounded_configs(draw: st.DrawFn, max_keys: int) -> dict[str, Any]:
    leaves = draw(st.lists(st.sampled_from(LEAVES), min_size=1, max_size=max_keys, unique_by=lambda leaf: leaf.key))
    data = _default_data()
    for leaf in leaves:
        _set(data, leaf.key, draw(_value(leaf)))
    return data


class _World:
    """What Glue needs of the world to compute its cure time."""

    def add_event_source(self, source: object) -> None:
        pass


def _assert_the_sims_arithmetic_is_finite(config: CellConfig) -> None:
    sim = config.sim
    for stage in (sim.w1, sim.w4, sim.w5):
        for axis, cfg in stage.axes().items():
            target = quantise(cfg.max - cfg.resolution, cfg.resolution)
            if not cfg.min <= target <= cfg.max:
                continue
            clock = SimClock()
            moving = SimStage("w", {axis: cfg}, {axis: cfg.min}, clock, np.random.default_rng(0))
            try:
                moving.move_to({axis: target})  # the longest move of the axis
            except InterlockError:
                continue
            end_ns = moving.next_change_ns(0)
            assert end_ns is None or 0 < end_ns <= INT64_MAX
            assert all(math.isfinite(v) for v in moving.true_speed(0).values())
            assert all(math.isfinite(v) for v in moving.true_position(INT64_MAX // 2).values())
    glue = Glue(sim.glue, _World())  # type: ignore[arg-type]
    glue.exposure_on(0)
    cure_ns = glue.next_event_ns()
    assert cure_ns is not None
    assert 0 <= cure_ns <= INT64_MAX
    assert math.isfinite(config.process.cure_time_s / sim.glue.uv_intensity)
    for dz_um in (0.0, sim.c1.depth_of_field_um, 2.0e6):
        assert math.isfinite(defocus_sigma_px(sim.c1, dz_um))
    process = config.process
    assert 2 * process.a_focus_half_range_mm / process.focus_step_mm <= MAX_FOCUS_SAMPLES
    assert config.run.max_sim_time_s / config.run.tick_s <= 7200 / 0.01
    assert sim.machine.w4_start_mm[2] + process.lift_clear_mm <= sim.w4.z.max
    for spec in config.run.faults:
        assert 0 <= parse_fault(spec).at_ns <= INT64_MAX


def _validated_or_refused(data: dict[str, Any]) -> CellConfig | None:
    try:
        return config_from_dict(data)
    except ConfigError as error:  # any other exception fails the test
        message = str(error)
    assert message
    assert "\n" not in message
    return None


@settings(max_examples=250, deadline=None, derandomize=True, database=None,
          suppress_health_check=[HealthCheck.too_slow])
@given(data=_bounded_configs(max_keys=6))
def test_a_few_values_drawn_within_their_bounds_validate_or_are_a_config_error(data: dict[str, Any]) -> None:
    config = _validated_or_refused(data)
    if config is not None:
        _assert_the_sims_arithmetic_is_finite(config)


@settings(max_examples=100, deadline=None, derandomize=True, database=None,
          suppress_health_check=[HealthCheck.too_slow])
@given(data=_bounded_configs(max_keys=len(LEAVES)))
def test_many_values_drawn_within_their_bounds_validate_or_are_a_config_error(data: dict[str, Any]) -> None:
    config = _validated_or_refused(data)
    if config is not None:
        _assert_the_sims_arithmetic_is_finite(config)


def test_each_value_at_each_of_its_bounds_validates_or_is_a_config_error() -> None:
    """Every number alone at its smallest and its largest allowed value: the extremes the property may miss.
    Most are accepted on their own (the rest are refused by a combination check, e.g. a glue gap outside
    the glue's range); the accepted ones keep the simulator's arithmetic finite."""
    accepted = refused = 0
    for leaf in LEAVES:
        assert leaf.lo is not None
        assert leaf.hi is not None
        for bound, is_open, toward in ((leaf.lo, leaf.lo_open, math.inf), (leaf.hi, leaf.hi_open, -math.inf)):
            value: float | int = bound
            if is_open:
                value = int(bound) + (1 if toward > 0 else -1) if leaf.kind is int else math.nextafter(bound, toward)
            elif leaf.kind is int:
                value = int(bound)
            data = _default_data()
            _set(data, leaf.key, value)
            config = _validated_or_refused(data)
            if config is None:
                refused += 1
                continue
            accepted += 1
            _assert_the_sims_arithmetic_is_finite(config)
    assert accepted > refused


@pytest.mark.parametrize(("table", "match"), [
    # the seeds may draw A 2 mm lower than nominal: a trial could start with A in B (a collision at tick 1)
    ({"placement": {"a_offset_max_mm": 2.0}}, "a trial could begin with A in contact with B"),
    ({"placement": {"b_nominal_floor_center_mm": [0.0, 0.0, 1000.0]}}, "the top view on W1 must reach B"),
    ({"placement": {"b_nominal_floor_center_mm": [0.0, 0.0, 0.0]}, "w4": {"x": {"min": 8.0, "max": 25.0}}},
     "W4 must carry A from its start to B"),
    ({"machine": {"w5_pivot_mm": [0.0, -1000.0, -0.5]}}, "W5 turns B about a centre under it"),
])
def test_a_sim_placement_the_machine_cannot_work_with_is_refused(table: dict[str, Any], match: str) -> None:
    with pytest.raises(ValueError, match=match):
        SimConfig.model_validate(table)


def test_a_lift_the_safe_stop_cannot_finish_in_time_is_refused() -> None:
    data = {"process": {"lift_clear_mm": 14.0}, "sim": {"w4": {"z": {"speed_per_s": 0.001}}}}
    with pytest.raises(ConfigError, match="longer than the safe stop waits"):
        config_from_dict(data)
    data["process"]["safe_stop_timeout_s"] = 3600.0
    with pytest.raises(ConfigError, match="takes 14000 s"):
        config_from_dict(data)
    config_from_dict({"process": {"lift_clear_mm": 1.0}, "sim": {"w4": {"z": {"speed_per_s": 0.01}}}})


def test_at_tick_takes_any_tick_a_log_may_hold() -> None:
    # a foreign or damaged log may number its ticks past any real run's (the replay fuzzer made 1e30)
    assert build_parser().parse_args(["replay", "x", "--at-tick", str(10**30)]).at_tick == 10**30
