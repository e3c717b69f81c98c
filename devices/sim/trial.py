"""What a trial's seed draws (part poses, B's offset, W1's start height, LTMI bias, stains), and the
nominal preparation facts an operator knows without seeing truth.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from devices.sim.config import SimConfig
from devices.sim.geometry import rot_x, rot_y


@dataclass(frozen=True)
class Stain:
    """A dark blob on A's upper surface, in A's local frame (mm from A's centre)."""

    x_mm: float
    y_mm: float
    radius_mm: float


@dataclass(frozen=True)
class Trial:
    """The seeded, per-assembly state at time 0 (truth: never shown to the controller)."""

    a_lower_center_mm: np.ndarray  # (3,) world, with W4 at its start position
    a_rotation: np.ndarray  # (3, 3) A's attitude on the sucker
    b_floor_center_mm: np.ndarray  # (3,) world, with W5 at zero
    b_rotation: np.ndarray  # (3, 3) B's attitude in its gripper
    w1_start_z_mm: float
    ltmi_bias_um: float
    stains: tuple[Stain, ...]


@dataclass(frozen=True)
class Preparation:
    """Facts the operator knows after preparing a trial (nominal, not truth). World mm, W axes in mm/deg."""

    a_center_xy_mm: tuple[float, float]
    a_upper_z_mm: float
    b_center_xy_mm: tuple[float, float]
    b_floor_z_mm: float
    b_top_z_mm: float
    w1_start: dict[str, float]
    w4_start: dict[str, float]
    w5_start: dict[str, float]

    @property
    def a_top_z_mm(self) -> float:
        """Alias of `a_upper_z_mm` (A's upper surface is its top)."""
        return self.a_upper_z_mm


def _tilt(rng: np.random.Generator, max_deg: float) -> np.ndarray:
    tx, ty = rng.uniform(-max_deg, max_deg, size=2)
    return rot_y(float(ty)) @ rot_x(float(tx))


def _ring_stains(
    rng: np.random.Generator, count: int, diameter_um: tuple[float, float], r_lo_mm: float, r_hi_mm: float
) -> tuple[Stain, ...]:
    out = []
    for _ in range(count):
        # Uniform over the annulus area: r^2 uniform.
        r = math.sqrt(rng.uniform(r_lo_mm**2, r_hi_mm**2))
        phi = rng.uniform(0.0, 2.0 * math.pi)
        d_um = rng.uniform(*diameter_um)
        out.append(Stain(r * math.cos(phi), r * math.sin(phi), d_um / 2000.0))
    return tuple(out)


def draw_trial(cfg: SimConfig, rng: np.random.Generator, stain_rng: np.random.Generator,
               force_stains: bool = False) -> Trial:
    """Draw one trial. The draws happen in a fixed order so that the same seed gives the same trial;
    the forced stains (the `stain` fault) come from their own generator, so the poses do not change.
    """
    p, s, parts = cfg.placement, cfg.stains, cfg.parts
    b_offset = np.array([
        *rng.uniform(-p.b_offset_xy_max_mm, p.b_offset_xy_max_mm, size=2),
        rng.uniform(-p.b_offset_z_max_mm, p.b_offset_z_max_mm),
    ])
    b_rotation = _tilt(rng, p.b_tilt_max_deg)
    a_offset = rng.uniform(-p.a_offset_max_mm, p.a_offset_max_mm, size=3)
    a_rotation = _tilt(rng, p.a_tilt_max_deg)
    a_lower = np.asarray(p.a_nominal_lower_center_mm, dtype=float) + a_offset
    if p.w1_start_z_reference == "nominal":
        w1_reference_z = p.a_nominal_lower_center_mm[2] + parts.a_thickness_mm
    else:
        w1_reference_z = float(a_lower[2] + parts.a_thickness_mm * a_rotation[2, 2])
    w1_z = w1_reference_z + float(rng.uniform(-p.w1_start_z_jitter_mm, p.w1_start_z_jitter_mm))
    bias_um = float(rng.uniform(-cfg.ltmi.bias_max_um, cfg.ltmi.bias_max_um))
    has_stains = bool(rng.random() < s.rate)
    count = int(rng.integers(s.count[0], s.count[1] + 1))
    stains = _ring_stains(rng, count, s.diameter_um, parts.a_inner_radius_mm, parts.a_outer_radius_mm)
    if not has_stains:
        stains = ()
    if force_stains:
        count = int(stain_rng.integers(s.fault_count[0], s.fault_count[1] + 1))
        spread_mm = s.fault_rim_spread_um / 1000.0
        r_in = parts.a_inner_radius_mm
        stains = _ring_stains(stain_rng, count, s.fault_diameter_um, r_in - spread_mm, r_in + spread_mm)
    return Trial(
        a_lower_center_mm=a_lower,
        a_rotation=a_rotation,
        b_floor_center_mm=np.asarray(p.b_nominal_floor_center_mm, dtype=float) + b_offset,
        b_rotation=b_rotation,
        w1_start_z_mm=w1_z,
        ltmi_bias_um=bias_um,
        stains=stains,
    )


def preparation(cfg: SimConfig, trial: Trial) -> Preparation:
    """The nominal facts of a trial's preparation (what the operator set up, not where things truly are)."""
    p, parts = cfg.placement, cfg.parts
    a = p.a_nominal_lower_center_mm
    b = p.b_nominal_floor_center_mm
    w4 = cfg.machine.w4_start_mm
    return Preparation(
        a_center_xy_mm=(a[0], a[1]),
        a_upper_z_mm=a[2] + parts.a_thickness_mm,
        b_center_xy_mm=(b[0], b[1]),
        b_floor_z_mm=b[2],
        b_top_z_mm=b[2] + parts.b_counterbore_depth_mm,
        w1_start={"x": a[0], "y": a[1], "z": trial.w1_start_z_mm},
        w4_start={"x": w4[0], "y": w4[1], "z": w4[2]},
        w5_start={"theta_x": 0.0, "theta_y": 0.0, "theta_z": 0.0, "z": 0.0},
    )
