"""The paper world's LTMI spot model (devices.sim.ltmi_model) on a synthetic scene of level annuli."""

from collections.abc import Callable

import numpy as np
import pytest

from devices.sim.error_budget import LtmiErrors
from devices.sim.geometry import Annulus, Pose, rot_x
from devices.sim.ltmi_model import SPOT_POINTS, LtmiErrorModel, SpotReading, spot_pattern, spot_reading
from devices.sim.trial import Stain

SPOT_UM = 30.0
MIN_SHARE = 0.7
DARK = 0.5
LEVEL = Pose(np.zeros(3), np.eye(3))


class Scene:
    """An upper ring (z 0.06 mm, r 1..2 mm) around a floor (z 0, r 0.5..1 mm): a step at r = 1 mm, a hole inside."""

    def __init__(self, offset_um: Callable[[str, np.ndarray], np.ndarray] | None = None,
                 pose: Pose = LEVEL) -> None:
        self._offset = offset_um
        self._pose = pose

    def surfaces(self) -> list[tuple[str, Pose, Annulus]]:
        return [("a_upper", self._pose, Annulus("a_upper", 0.06, 1.0, 2.0)),
                ("b_floor", LEVEL, Annulus("b_floor", 0.0, 0.5, 1.0))]

    def surface_offset_um(self, surface: str, local_xy_mm: np.ndarray) -> np.ndarray:
        if self._offset is None:
            return np.zeros(len(local_xy_mm))
        return self._offset(surface, local_xy_mm)


def read(scene: Scene, x_mm: float, stains: tuple[Stain, ...] = (), contrasts: tuple[float, ...] = ()):
    return spot_reading(scene, (x_mm, 0.0), SPOT_UM, stains, contrasts, MIN_SHARE, DARK)


def test_the_pattern_fills_the_disc_symmetrically() -> None:
    p = spot_pattern()
    r = np.hypot(p[:, 0], p[:, 1])
    assert p.shape == (SPOT_POINTS, 2)
    assert r.max() <= 1.0
    assert np.abs(p.mean(axis=0)).max() < 1e-12  # point-symmetric: a tilted plane reads its centre height
    assert len(np.unique(np.round(p, 9), axis=0)) == SPOT_POINTS


def test_a_spot_inside_a_flat_face_reads_its_height() -> None:
    reading = read(Scene(), 1.5)
    assert (reading.reason, reading.surface) == ("", "a_upper")
    assert reading.z_mm == pytest.approx(0.06, abs=1e-12)
    assert reading.true_z_mm == pytest.approx(0.06, abs=1e-12)


def test_a_spot_over_a_step_is_pulled_towards_the_lower_face_then_drops_out() -> None:
    # 8 um inside the step: a sixth of the spot falls on the floor, 60 um below.
    near = read(Scene(), 1.008)
    assert near.reason == ""
    assert 0.06 - 0.06 * (1 - MIN_SHARE) < near.z_mm < 0.06 - 1e-4
    assert near.true_z_mm == pytest.approx(0.06)
    # On the step itself half the spot is on the floor: too little light from the face under the centre.
    assert read(Scene(), 1.0005).reason == "edge"


@pytest.mark.parametrize(("x_mm", "reason"), [(0.2, "no_surface"), (3.0, "no_surface"), (0.502, "edge")])
def test_no_reading_over_the_hole_off_the_part_or_at_the_hole_edge(x_mm: float, reason: str) -> None:
    assert read(Scene(), x_mm).reason == reason


def test_a_dark_stain_under_the_centre_drops_the_reading_a_light_one_does_not() -> None:
    stain = (Stain(1.5, 0.0, 0.05),)
    assert read(Scene(), 1.5, stain, (1.0,)).reason == "stain"
    light = read(Scene(), 1.5, stain, (0.3,))
    assert light.reason == ""
    assert light.z_mm == pytest.approx(0.06, abs=1e-12)


def test_a_dark_stain_at_the_spot_edge_only_takes_away_its_light() -> None:
    # A stain covering the spot's +x side (not its centre): its points return no light.
    stain = (Stain(1.5 + 0.015 + 0.040, 0.0, 0.048),)
    assert read(Scene(), 1.5, stain, (1.0,)).reason == ""
    big = (Stain(1.5 + 0.003 + 0.5, 0.0, 0.5),)  # covers everything beyond 3 um right of the centre
    assert read(Scene(), 1.5, big, (1.0,)).reason == "edge"
    assert read(Scene(), 1.5, big, (0.4,)).reason == ""  # a lighter one still returns enough light
    # Near the step, a light loss on the upper side weighs the floor's points more.
    plain = read(Scene(), 1.008)
    shaded = read(Scene(), 1.008, (Stain(1.008 + 0.5 + 0.004, 0.0, 0.5),), (0.4,))
    assert plain.reason == shaded.reason == ""
    assert shaded.z_mm < plain.z_mm


def test_the_faces_shape_is_read_and_is_the_truth() -> None:
    bump = Scene(lambda surface, xy: np.full(len(xy), 0.8 if surface == "a_upper" else 0.0))
    reading = read(bump, 1.5)
    assert reading.z_mm == pytest.approx(0.06 + 0.0008, abs=1e-12)
    assert reading.true_z_mm == pytest.approx(0.06 + 0.0008, abs=1e-12)


def height_mm(reading: SpotReading) -> float:
    assert reading.z_mm is not None, reading.reason
    return reading.z_mm


def quiet_model(**errors: float) -> LtmiErrorModel:
    table = LtmiErrors(noise_sigma_um=0.0, surface_bias_max_um=0.0, tilt_error_um_per_deg=0.0, drift_um_per_min=0.0,
                       spot_diameter_um=SPOT_UM).model_copy(update=errors)
    return LtmiErrorModel(table, np.random.default_rng(5))


def test_surface_biases_do_not_cancel_in_a_height_difference() -> None:
    model = quiet_model(surface_bias_max_um=0.5)
    upper = model.read(Scene(), (1.5, 0.0), (), (), 0.0, 0.0)
    floor = model.read(Scene(), (0.75, 0.0), (), (), 0.0, 0.0)
    error_um = ((height_mm(upper) - height_mm(floor)) - (upper.true_z_mm - floor.true_z_mm)) * 1000.0
    bias = model.draws.surface_bias_um
    assert error_um == pytest.approx(bias["a_upper"] - bias["b_floor"], abs=1e-9)
    assert abs(error_um) > 1e-3
    assert all(abs(b) <= 0.5 for b in bias.values())


def test_the_tilt_error_grows_with_the_face_tilt() -> None:
    model = quiet_model(tilt_error_um_per_deg=0.2)
    tilted = model.read(Scene(pose=Pose(np.zeros(3), rot_x(1.0))), (1.5, 0.0), (), (), 0.0, 0.0)
    level = model.read(Scene(), (1.5, 0.0), (), (), 0.0, 0.0)
    assert (height_mm(tilted) - tilted.true_z_mm) * 1000.0 == pytest.approx(0.2 * model.draws.tilt_sign, abs=1e-6)
    assert (height_mm(level) - level.true_z_mm) * 1000.0 == pytest.approx(0.0, abs=1e-9)


def test_the_drift_is_linear_in_run_time() -> None:
    model = quiet_model(drift_um_per_min=0.2)
    at_0 = model.read(Scene(), (1.5, 0.0), (), (), 0.0, 0.0)
    at_120 = model.read(Scene(), (1.5, 0.0), (), (), 120.0, 0.0)
    assert (height_mm(at_120) - height_mm(at_0)) * 1000.0 == pytest.approx(2.0 * model.draws.drift_um_per_min, abs=1e-9)
    assert 0.0 < abs(model.draws.drift_um_per_min) <= 0.2
