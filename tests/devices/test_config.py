import pytest
from pydantic import ValidationError

from devices.sim.config import AxisConfig, GlueConfig, PartsConfig, SimConfig


def test_defaults_are_the_spec() -> None:
    cfg = SimConfig()
    assert cfg.parts.a_outer_radius_mm == 1.5
    assert cfg.parts.b_counterbore_radius_mm == 1.525
    assert cfg.ltmi.offset_mm == (-12.26, 3.17)  # as built, 0.31 mm off its drawing's (-12, 3) (commit 7100136)
    assert cfg.world == "paper"
    assert cfg.c2.beta_deg == (0.92, 0.048, -1.13)
    assert cfg.c3.beta_deg == (0.16, 1.15, 0.95)
    assert cfg.machine.w4_start_mm == (10.0, 10.0, 5.0)
    assert cfg.stains.rate == 0.10


def test_unknown_keys_are_refused() -> None:
    with pytest.raises(ValidationError, match="extra"):
        SimConfig.model_validate({"ltmi": {"offset": (1, 2)}})


def test_frozen() -> None:
    cfg = SimConfig()
    with pytest.raises(ValidationError):
        cfg.glue = GlueConfig()  # type: ignore[misc]


@pytest.mark.parametrize(
    ("model", "data"),
    [
        (AxisConfig, {"min": 1.0, "max": 0.0}),
        (AxisConfig, {"speed_per_s": 0.0}),
        (PartsConfig, {"a_outer_radius_mm": 1.6}),
        (GlueConfig, {"bond_gap_min_um": 30.0}),
        (GlueConfig, {"cure_dose_s": float("nan")}),
        (SimConfig, {"placement": {"a_nominal_lower_center_mm": (3.0, float("inf"), 1.5)}}),
        (SimConfig, {"machine": {"w4_start_mm": (30.0, 10.0, 5.0)}}),
        (SimConfig, {"placement": {"w1_start_z_reference": "guess"}}),
    ],
)
def test_bad_values_are_refused(model: type, data: dict) -> None:
    with pytest.raises(ValidationError):
        model.model_validate(data)


def test_round_trip_through_dict() -> None:
    cfg = SimConfig()
    assert SimConfig.model_validate(cfg.model_dump()) == cfg
