"""The parts as made (error source `parts`): sizes within their tolerances, A's bow, the faces' roughness."""

from __future__ import annotations

import numpy as np

from devices.clock import SimClock
from devices.sim.cell import SimCell
from devices.sim.config import SimConfig
from devices.sim.error_budget import PartTolerances
from devices.sim.part_tolerances import draw_parts

NOMINAL = SimConfig().parts


def test_parts_off_are_exactly_nominal_and_draw_nothing() -> None:
    rng = np.random.default_rng(1)
    state = rng.bit_generator.state
    made = draw_parts(NOMINAL, PartTolerances(), rng, 0.0)
    assert made.parts == NOMINAL
    assert made.a_bow_um == 0.0
    assert np.array_equal(made.seat_rotation, np.eye(3))
    assert rng.bit_generator.state == state
    assert np.all(made.surface_offset_um("a_upper", np.array([[0.3, 0.4]])) == 0.0)


def test_sizes_stay_within_their_tolerances_over_many_trials() -> None:
    tol = PartTolerances()
    thickness_um, depth_um = [], []
    for seed in range(200):
        made = draw_parts(NOMINAL, tol, np.random.default_rng(seed), 1.0)
        thickness_um.append((made.parts.a_thickness_mm - NOMINAL.a_thickness_mm) * 1000.0)
        depth_um.append((made.parts.b_counterbore_depth_mm - NOMINAL.b_counterbore_depth_mm) * 1000.0)
        assert abs(made.a_bow_um) <= tol.a_bow_um
        assert abs(made.parts.a_outer_radius_mm - NOMINAL.a_outer_radius_mm) * 1000.0 <= tol.a_radius_um + 1e-9
    assert max(map(abs, thickness_um)) <= tol.a_thickness_um + 1e-9
    assert max(map(abs, depth_um)) <= tol.b_depth_um + 1e-9
    # Spread over the whole tolerance, not a constant: some parts thicker and some thinner by over 1.5 um.
    assert min(thickness_um) < -1.5
    assert max(thickness_um) > 1.5


def test_a_bow_raises_the_centre_of_a_face_above_its_rim_and_roughness_has_its_rms() -> None:
    tol = PartTolerances(roughness_sigma_um=0.0)
    made = draw_parts(NOMINAL, tol, np.random.default_rng(3), 1.0)
    r_out = made.parts.a_outer_radius_mm
    centre, rim = made.surface_offset_um("a_upper", np.array([[0.0, 0.0], [r_out, 0.0]]))
    assert abs(centre - made.a_bow_um) < 1e-12
    assert abs(rim) < 1e-12
    rough = draw_parts(NOMINAL, PartTolerances(a_bow_um=0.0, roughness_sigma_um=0.5), np.random.default_rng(4), 1.0)
    xy = np.random.default_rng(5).uniform(-1.5, 1.5, size=(4000, 2))
    heights = rough.surface_offset_um("b_floor", xy)
    assert 0.35 < float(np.std(heights)) < 0.65
    # Fixed to the part: the same point reads the same height every time.
    assert np.array_equal(heights, rough.surface_offset_um("b_floor", xy))


def test_a_thicker_part_sits_higher_in_the_world_the_cell_cannot_know() -> None:
    ideal = SimCell(SimConfig(world="ideal"), 2, SimClock())
    paper = SimCell(SimConfig(error_sources=("parts",)), 2, SimClock())
    extra_um = paper.as_made.a_thickness_um - ideal.as_made.a_thickness_um
    assert extra_um != 0.0
    assert paper.nominal == ideal.nominal  # the operator's preparation: the nominal sizes
    # A's upper face is higher by the extra thickness (and the seat's tilt, negligible here).
    up_ideal = ideal.world.surfaces()[0]
    up_paper = paper.world.surfaces()[0]
    z_ideal = (up_ideal[1].origin_mm + up_ideal[2].height_mm * up_ideal[1].normal)[2]
    z_paper = (up_paper[1].origin_mm + up_paper[2].height_mm * up_paper[1].normal)[2]
    assert abs((z_paper - z_ideal) * 1000.0 - extra_um) < 0.01
