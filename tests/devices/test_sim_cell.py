import math

import numpy as np
import pytest

from devices.clock import SimClock
from devices.protocols import InterlockError
from devices.sim import SimCell, SimConfig
from tests.devices.helpers import (
    FLAT,
    FLAT_IDEAL,
    FLAT_IDEAL_NO_STEP_LIMIT,
    FLAT_NO_STEP_LIMIT,
    IDEAL,
    a_center,
    b_center,
    move_a_to,
    oracle_insert,
    settle,
)

TRUTH_KEYS = {"center_um", "depth_um", "gap_um", "attitude_deg", "collisions", "released_uncured", "lost_by_fault",
              "bonded", "cured",
              # what the cell could not know (the referee, commit f2d40bb)
              "a_thickness_um", "a_bow_um", "ltmi_readings", "ltmi_error_um_max", "ltmi_error_um_rms"}


def frames(cell: SimCell, clock: SimClock) -> list[np.ndarray]:
    cams = [cell.devices.c1, cell.devices.c2, cell.devices.c3]
    for cam in cams:
        cam.trigger()
    clock.advance(0.05)
    return [cam.read_frame().image for cam in cams]


def scripted_run(seed: int) -> tuple[dict, dict, list[np.ndarray]]:
    clock = SimClock()
    cell = SimCell(SimConfig(), seed, clock)
    d = cell.devices
    d.w1.move_to({"z": d.w1.position()["z"] + 0.01})
    d.w4.move_to({"x": 8.0})
    d.w5.move_to({"theta_x": 0.3})
    clock.advance(2.5)
    out = frames(cell, clock)
    d.ltmi.trigger()
    clock.advance(0.2)
    reading = d.ltmi.read()
    return cell.truth() | {"reading": reading.height_mm}, cell.truth_state(), out


def test_same_seed_same_truth_and_identical_frames() -> None:
    t1, s1, f1 = scripted_run(5)
    t2, s2, f2 = scripted_run(5)
    assert t1 == t2
    assert s1 == s2
    for a, b in zip(f1, f2, strict=True):
        assert np.array_equal(a, b)
    t3, _, f3 = scripted_run(6)
    assert t3 != t1
    assert not np.array_equal(f3[0], f1[0])


def test_truth_keys_and_start_state() -> None:
    clock = SimClock()
    cell = SimCell(SimConfig(), 1, clock)
    truth = cell.truth()
    assert set(truth) == TRUTH_KEYS
    assert truth["collisions"] == 0
    assert truth["bonded"] is False
    assert truth["cured"] is False
    assert truth["released_uncured"] is False
    assert truth["lost_by_fault"] is False
    assert all(isinstance(v, float) for v in cell.truth_state().values())
    nominal = cell.nominal
    assert nominal.a_center_xy_mm == (3.0, 2.0)
    assert nominal.a_upper_z_mm == pytest.approx(1.53)
    assert nominal.w4_start == {"x": 10.0, "y": 10.0, "z": 5.0}
    assert abs(nominal.w1_start["z"] - 1.53) <= 0.05
    assert cell.w1.position() == pytest.approx(nominal.w1_start)


def test_trial_draws_stay_in_their_ranges() -> None:
    for seed in range(20):
        cell = SimCell(SimConfig(), seed, SimClock())
        a, b = a_center(cell), b_center(cell)
        assert np.all(np.abs(a - [3.0, 2.0, 1.5]) <= 0.2 + 1e-9)
        assert np.all(np.abs(b[:2]) <= 0.2 + 2e-3)  # + B's tilt about the pivot below it
        assert abs(b[2]) <= 0.02 + 1e-3
        assert cell.truth()["attitude_deg"] < math.hypot(1.5, 1.5) + math.hypot(2.0, 2.0)


def test_machine_is_fixed_by_config_not_seed() -> None:
    # Same commanded W4 move, two seeds: the same (misaligned) displacement of A.
    moves = []
    for seed in (1, 2):
        clock = SimClock()
        cell = SimCell(IDEAL, seed, clock)  # the paper world's motion source draws crosstalk per trial
        start = a_center(cell)
        cell.w4.move_to({"x": 7.0})
        settle(clock, cell.w4)
        moves.append(a_center(cell) - start)
    assert np.allclose(moves[0], moves[1], atol=2e-3)  # up to the 0.3 um repeatability


def test_open_loop_three_mm_lands_20_to_30_um_off() -> None:
    for seed, goal in ((1, {"x": 7.0}), (2, {"y": 13.0}), (3, {"x": 7.8787, "y": 7.8787})):
        clock = SimClock()
        cell = SimCell(SimConfig(), seed, clock)
        start = a_center(cell)
        cell.w4.move_to(goal)
        settle(clock, cell.w4)
        commanded = np.array([goal.get("x", 10.0) - 10.0, goal.get("y", 10.0) - 10.0, 0.0])
        error_um = np.linalg.norm(a_center(cell) - start - commanded) * 1000.0
        assert 20.0 <= error_um <= 30.0


def test_w5_theta_axes_give_j1_close_to_identity() -> None:
    from devices.sim.views import camera_rotation

    def phis(cell: SimCell) -> np.ndarray:
        s = cell.truth_state()
        n = np.array([s["b_normal_x"], s["b_normal_y"], s["b_normal_z"]])
        n2 = camera_rotation(cell.config.c2.beta_deg) @ n
        n3 = camera_rotation(cell.config.c3.beta_deg) @ n
        return np.degrees([math.pi / 2 - math.atan(n2[0] / n2[2]), math.pi / 2 - math.atan(n3[1] / n3[2])])

    clock = SimClock()
    cell = SimCell(SimConfig(), 3, clock)
    columns = []
    for axis in ("theta_x", "theta_y"):
        before = phis(cell)
        cell.w5.move_to({axis: 1.0})
        settle(clock, cell.w5)
        columns.append(phis(cell) - before)
        cell.w5.move_to({axis: 0.0})
        settle(clock, cell.w5)
    J1 = np.array(columns).T
    assert np.allclose(J1, np.eye(2), atol=0.03)
    assert not np.allclose(J1, np.eye(2), atol=1e-4)


def test_z_before_xy_is_refused_by_w4() -> None:
    clock = SimClock()
    cell = SimCell(SimConfig(), 1, clock)
    with pytest.raises(InterlockError) as info:
        cell.w4.move_to({"z": 3.6})
    assert info.value.code == "z_before_xy"
    assert "align x-y first" in str(info.value)
    assert cell.w4.target()["z"] == 5.0
    cell.w4.move_to({"z": 4.0})  # still high above B: allowed
    cell.w4.move_to({"z": 6.0})  # lifting: always allowed


def test_insert_cure_bond_release_and_lift() -> None:
    clock = SimClock()
    cell = SimCell(FLAT_IDEAL, 4, clock)
    oracle_insert(cell, clock, gap_um=10.0)
    truth = cell.truth()
    assert truth["collisions"] == 0
    assert truth["center_um"] < 2.0
    assert abs(truth["depth_um"]) < 2.0
    with pytest.raises(InterlockError) as info:
        cell.devices.vacuum.vacuum_off()
    assert info.value.code == "release_before_cure"
    assert cell.devices.vacuum.is_on()
    uv = cell.devices.uv
    uv.uv_on()
    uv.uv_on()
    clock.advance(4.0)
    uv.uv_off()
    clock.advance(3.0)
    uv.uv_on()
    clock.advance(5.9)
    assert uv.dose_s() == pytest.approx(9.9)
    assert not cell.truth()["cured"]
    clock.advance(0.2)
    assert cell.truth()["cured"]
    assert cell.truth()["bonded"]
    uv.uv_off()
    assert not uv.is_on()
    cell.devices.vacuum.vacuum_off()
    cell.devices.vacuum.vacuum_off()
    before = cell.truth()
    cell.w4.move_to({"z": cell.w4.target()["z"] + 1.0})
    settle(clock, cell.w4)
    after = cell.truth()
    assert after["center_um"] == pytest.approx(before["center_um"], abs=1e-6)
    assert after["gap_um"] == pytest.approx(before["gap_um"], abs=1e-6)
    assert not after["released_uncured"]


def test_cure_outside_the_bond_range_does_not_bond() -> None:
    clock = SimClock()
    cell = SimCell(FLAT_IDEAL, 4, clock)
    oracle_insert(cell, clock, gap_um=40.0)
    cell.devices.uv.uv_on()
    clock.advance(10.1)
    truth = cell.truth()
    assert truth["cured"]
    assert not truth["bonded"]


def test_collision_is_counted_once_per_contact_and_tilts_a() -> None:
    clock = SimClock()
    cell = SimCell(FLAT_IDEAL_NO_STEP_LIMIT, 4, clock)
    oracle_insert(cell, clock, gap_um=10.0)
    attitude_before = cell.truth()["attitude_deg"]
    z = cell.w4.target()["z"]
    cell.w4.move_to({"z": z - 0.030})  # 20 um into the floor
    settle(clock, cell.w4)
    truth = cell.truth()
    assert truth["collisions"] == 1
    assert truth["gap_um"] >= -1e-3  # clamped at contact, not through the floor
    assert truth["gap_um"] < 6.0
    assert truth["attitude_deg"] == pytest.approx(attitude_before + 0.2, abs=0.05)
    cell.w4.move_to({"z": z - 0.040})  # pushing further is the same contact
    settle(clock, cell.w4)
    assert cell.truth()["collisions"] == 1
    cell.w4.move_to({"z": z + 0.1})
    settle(clock, cell.w4)
    cell.w4.move_to({"z": z - 0.1})
    settle(clock, cell.w4)
    assert cell.truth()["collisions"] == 2


def test_sideways_into_the_counterbore_wall_is_a_collision() -> None:
    clock = SimClock()
    cell = SimCell(FLAT_NO_STEP_LIMIT, 4, clock)
    oracle_insert(cell, clock, gap_um=10.0)
    b = b_center(cell)
    move_a_to(cell, clock, b + np.array([0.06, 0.0, 0.010]), axes="x")
    truth = cell.truth()
    assert truth["collisions"] == 1
    assert truth["center_um"] < 30.0  # stopped by the wall (25 um of play)


def test_the_step_interlock_refuses_both_collisions_above() -> None:
    clock = SimClock()
    cell = SimCell(FLAT, 4, clock)
    oracle_insert(cell, clock, gap_um=10.0)
    target = cell.w4.target()
    for move in ({"z": target["z"] - 0.030}, {"x": target["x"] + 0.06}):
        with pytest.raises(InterlockError, match="step_too_large"):
            cell.w4.move_to(move)
        assert cell.w4.target() == target
    settle(clock, cell.w4)
    assert cell.truth()["collisions"] == 0


def test_forced_release_shifts_a() -> None:
    clock = SimClock()
    cell = SimCell(FLAT, 4, clock)
    oracle_insert(cell, clock, gap_um=10.0)
    before = a_center(cell)
    cell.vacuum.force_release()
    assert not cell.devices.vacuum.is_on()
    shift_um = np.linalg.norm(a_center(cell) - before) * 1000.0
    assert 5.0 <= shift_um <= 20.0
    assert cell.truth()["released_uncured"]
    assert cell.truth()["lost_by_fault"]  # the part came off the sucker: not the cell's doing
    cell.w4.move_to({"z": cell.w4.target()["z"] + 1.0})
    settle(clock, cell.w4)
    assert np.linalg.norm(a_center(cell) - before) * 1000.0 == pytest.approx(shift_um)


@pytest.mark.parametrize("reference", ["nominal", "a_true"])
def test_w1_starts_near_its_focus_reference(reference: str) -> None:
    cfg = SimConfig.model_validate({"placement": {"w1_start_z_reference": reference}})
    for seed in range(5):
        cell = SimCell(cfg, seed, SimClock())
        s = cell.truth_state()
        a_upper_z = s["a_center_z_mm"] + 0.030 * s["a_normal_z"]
        ref = 1.53 if reference == "nominal" else a_upper_z
        assert abs(cell.w1.position()["z"] - ref) <= 0.05
        assert cell.w1.position()["x"] == 3.0
