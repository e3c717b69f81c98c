"""Configuration of the simulated cell: every physical constant of the machine and of a trial.

The MACHINE (stage axis errors, LTMI offset, camera rotations, speeds) is fixed by this config; a trial's
seed draws only what changes between assemblies (part poses, B's offset, stains, LTMI bias, noise).
Units are in the field names (mm, um, deg, s, px, levels = 8-bit grey levels). Stage axes are in the
axis's own unit: mm for x, y, z and deg for theta_*.
"""

from __future__ import annotations

import math
from typing import Annotated, Any, Literal

from pydantic import BaseModel, ConfigDict, Field, model_validator

from devices.sim.error_budget import ERROR_SOURCES, MAX_SEVERITY, ErrorBudget, ErrorSource

_STRICT = ConfigDict(extra="forbid", frozen=True, allow_inf_nan=False)

Level = Annotated[float, Field(ge=0.0, le=255.0)]
"""An 8-bit grey level."""

SmallAngleDeg = Annotated[float, Field(ge=-10.0, le=10.0)]
"""A small fixed machine angle (axis misalignment, camera rotation), deg."""

CoordMm = Annotated[float, Field(ge=-1000.0, le=1000.0)]
"""A position in a cell's frame or a soft limit, mm (deg for a rotary axis): within +-1000 (a micro-assembly
cell's stages travel tens of mm; the bound keeps every sum of positions and every travel time finite)."""

Direction = Annotated[float, Field(ge=-1.0, le=1.0)]
"""A component of a direction vector (normalised where it is used)."""

ShiftUm = Annotated[float, Field(ge=0.0, le=1000.0)]
"""A small displacement, um: at most 1 mm (the parts are a few mm wide)."""

ShakePx = Annotated[float, Field(ge=0.0, le=100.0)]
"""An image offset of a shaken frame, px: at most 100."""

OnW1Mm = Annotated[float, Field(ge=-100.0, le=100.0)]
"""An offset between two devices mounted on W1, mm: within +-100."""

StainCount = Annotated[int, Field(ge=0, le=50)]
"""A number of stains on A: at most 50 (each one is painted on every C1 frame)."""

StainDiameterUm = Annotated[float, Field(ge=0.0, le=1000.0)]
"""A stain's diameter, um: at most 1 mm (A's ring is 1 mm wide)."""

MIN_IMAGE_PX, MAX_IMAGE_PX = 16, 8192
ImagePx = Annotated[int, Field(ge=MIN_IMAGE_PX, le=MAX_IMAGE_PX)]
"""One dimension of a camera image, px: from 16 (the smallest the perception works on) to 8192."""

MAX_PIVOT_DISTANCE_MM = 10.0
"""How far W5's rotation centre may lie from B's nominal floor centre."""

MAX_FRAME_PX = 4 * 1024 * 1280
"""The most pixels a simulated frame may have: 4x the default 1.3 Mpx (a 5 Mpx machine-vision camera).
Every frame is rendered and searched whole, so a larger one only makes each exposure seconds slower."""


def _check_frame_size(shape: tuple[int, int], what: str) -> None:
    rows, cols = shape
    if rows * cols > MAX_FRAME_PX:
        raise ValueError(f"{what}.shape {rows} x {cols} is {rows * cols / 1e6:.1f} Mpx; at most "
                         f"{MAX_FRAME_PX / 1e6:.1f} Mpx (4x the default 1024 x 1280) is simulated")


def _ordered_pair(lo: float, hi: float, what: str) -> None:
    if not lo <= hi:
        raise ValueError(f"Expected {what} as (min, max) with min <= max, got ({lo!r}, {hi!r})")


class AxisConfig(BaseModel):
    """One stage axis; all values in the axis's unit (mm for x, y, z; deg for theta_*)."""

    model_config = _STRICT

    speed_per_s: float = Field(
        default=1.0, ge=1e-3, le=100.0,
        description="travel speed, unit/s: 1 um/s (a piezo creep) to 100 mm/s (a fast linear stage); a move's "
                    "duration is distance / speed, so the lower bound keeps it finite",
    )
    resolution: float = Field(
        default=1e-4, ge=1e-7, le=0.1,
        description="command quantum, unit: 0.1 nm (a piezo) to 0.1 mm; targets are divided by it",
    )
    repeatability_sigma: float = Field(
        default=3e-4, ge=0.0, le=0.1, description="Gaussian landing error per completed move, unit"
    )
    min: CoordMm = Field(default=-20.0, description="soft limit, unit (within +-1000)")
    max: CoordMm = Field(default=20.0, description="soft limit, unit (within +-1000)")

    @model_validator(mode="after")
    def _check_limits(self) -> AxisConfig:
        if not self.min < self.max:
            raise ValueError(f"Expected soft limits min < max, got min={self.min!r}, max={self.max!r}")
        return self


def _lin(lo: float, hi: float) -> AxisConfig:
    return AxisConfig(min=lo, max=hi)


def _rot(lo: float, hi: float) -> AxisConfig:
    return AxisConfig(resolution=1e-3, repeatability_sigma=5e-4, min=lo, max=hi)


class XyzStageConfig(BaseModel):
    """A linear x, y, z stage (W1, W4): speeds, resolution, repeatability and soft limits in mm."""

    model_config = _STRICT

    x: AxisConfig = Field(default_factory=lambda: _lin(-20.0, 20.0))
    y: AxisConfig = Field(default_factory=lambda: _lin(-20.0, 20.0))
    z: AxisConfig = Field(default_factory=lambda: _lin(-5.0, 10.0))

    def axes(self) -> dict[str, AxisConfig]:
        """The axes by name, in command order."""
        return {"x": self.x, "y": self.y, "z": self.z}


def _w4_stage() -> XyzStageConfig:
    return XyzStageConfig(x=_lin(0.0, 25.0), y=_lin(0.0, 25.0), z=_lin(0.0, 25.0))


class W5StageConfig(BaseModel):
    """B's stage W5: three rotary axes (deg) and z (mm)."""

    model_config = _STRICT

    theta_x: AxisConfig = Field(default_factory=lambda: _rot(-5.0, 5.0))
    theta_y: AxisConfig = Field(default_factory=lambda: _rot(-5.0, 5.0))
    theta_z: AxisConfig = Field(default_factory=lambda: _rot(-5.0, 5.0))
    z: AxisConfig = Field(default_factory=lambda: _lin(-5.0, 5.0))

    def axes(self) -> dict[str, AxisConfig]:
        """The axes by name, in command order."""
        return {"theta_x": self.theta_x, "theta_y": self.theta_y, "theta_z": self.theta_z, "z": self.z}


class PartsConfig(BaseModel):
    """Dimensions of ring A and groupware B, mm."""

    model_config = _STRICT

    # Micro-parts: radii from 10 um to 10 mm, thicknesses and depths from 5 um to 1 mm.
    a_inner_radius_mm: float = Field(default=0.500, ge=0.01, le=10.0)
    a_outer_radius_mm: float = Field(default=1.500, ge=0.01, le=10.0)
    a_thickness_mm: float = Field(default=0.030, ge=0.005, le=1.0)
    b_hole_radius_mm: float = Field(default=0.500, ge=0.01, le=10.0)
    b_counterbore_radius_mm: float = Field(default=1.525, ge=0.01, le=10.0)
    b_counterbore_depth_mm: float = Field(default=0.060, ge=0.005, le=1.0)
    b_outer_radius_mm: float = Field(default=4.0, ge=0.01, le=20.0)
    sucker_outer_radius_mm: float = Field(
        default=0.9, ge=0.01, le=10.0,
        description="outer radius of the vacuum sucker's tube that holds A by its upper face, coaxial with A "
                    "(stated assumption: a tube sealing on A's ring between its inner 0.5 and outer 1.5 mm "
                    "radii, thin-walled); the front and side views see it as a dark column rising from A",
    )

    @model_validator(mode="after")
    def _check_nesting(self) -> PartsConfig:
        if not self.a_inner_radius_mm < self.a_outer_radius_mm < self.b_counterbore_radius_mm:
            raise ValueError(
                "Expected a_inner_radius_mm < a_outer_radius_mm < b_counterbore_radius_mm, got "
                f"{self.a_inner_radius_mm}, {self.a_outer_radius_mm}, {self.b_counterbore_radius_mm}"
            )
        if not self.sucker_outer_radius_mm < self.a_outer_radius_mm:
            raise ValueError(
                "Expected sucker_outer_radius_mm < a_outer_radius_mm (the sucker sits on A's upper face), got "
                f"{self.sucker_outer_radius_mm}, {self.a_outer_radius_mm}"
            )
        if not self.b_hole_radius_mm < self.b_counterbore_radius_mm < self.b_outer_radius_mm:
            raise ValueError(
                "Expected b_hole_radius_mm < b_counterbore_radius_mm < b_outer_radius_mm, got "
                f"{self.b_hole_radius_mm}, {self.b_counterbore_radius_mm}, {self.b_outer_radius_mm}"
            )
        return self


class PlacementConfig(BaseModel):
    """Where a trial puts the parts (nominal values and the ranges of the seeded draws)."""

    model_config = _STRICT

    a_nominal_lower_center_mm: tuple[CoordMm, CoordMm, CoordMm] = (3.0, 2.0, 1.5)
    a_offset_max_mm: float = Field(default=0.2, ge=0.0, le=2.0, description="uniform +- per axis")
    a_tilt_max_deg: float = Field(default=1.5, ge=0.0, le=5.0, description="uniform +- about x and y")
    b_nominal_floor_center_mm: tuple[CoordMm, CoordMm, CoordMm] = (0.0, 0.0, 0.0)
    b_offset_xy_max_mm: float = Field(default=0.2, ge=0.0, le=2.0, description="uniform +- in x and y")
    b_offset_z_max_mm: float = Field(default=0.02, ge=0.0, le=1.0, description="uniform +- in z")
    b_tilt_max_deg: float = Field(default=2.0, ge=0.0, le=5.0, description="uniform +- about x and y")
    w1_start_z_jitter_mm: float = Field(
        default=0.05, ge=0.0, le=1.0, description="W1 starts this far (uniform +-) off its reference z"
    )
    w1_start_z_reference: Literal["nominal", "a_true"] = "nominal"
    """W1's start z before the jitter: A's NOMINAL upper surface (then A's own +-0.2 mm offset adds to
    the defocus), or A's TRUE upper-surface centre (an operator who pre-focused roughly)."""


class StainConfig(BaseModel):
    """Dark blobs on A's upper surface: the random ones of some trials and the forced `stain` fault."""

    model_config = _STRICT

    rate: float = Field(default=0.10, ge=0.0, le=1.0, description="share of trials with stains")
    count: tuple[StainCount, StainCount] = (1, 3)
    """(min, max) stains of a trial with stains, each 0..50."""
    diameter_um: tuple[StainDiameterUm, StainDiameterUm] = (20.0, 100.0)
    fault_count: tuple[StainCount, StainCount] = (3, 6)
    fault_diameter_um: tuple[StainDiameterUm, StainDiameterUm] = (60.0, 150.0)
    fault_rim_spread_um: float = Field(
        default=40.0, ge=0.0, le=500.0, description="forced stains lie within +- this of A's inner rim"
    )
    level: Level = 50.0
    edge_softness: float = Field(default=0.25, ge=0.0, le=1.0, description="soft edge width / radius")

    @model_validator(mode="after")
    def _check_ranges(self) -> StainConfig:
        for name in ("count", "diameter_um", "fault_count", "fault_diameter_um"):
            lo, hi = getattr(self, name)
            _ordered_pair(lo, hi, name)
            if lo < 0:
                raise ValueError(f"Expected a non-negative {name}, got {(lo, hi)!r}")
        return self


class MachineConfig(BaseModel):
    """Fixed geometric errors of the machine (not drawn per trial)."""

    model_config = _STRICT

    w4_start_mm: tuple[CoordMm, CoordMm, CoordMm] = (10.0, 10.0, 5.0)
    w4_axes_rotation_deg: tuple[SmallAngleDeg, SmallAngleDeg, SmallAngleDeg] = (0.03, 0.03, 0.5)
    """W4's axes against W1's: rotation about x, y, z (applied z after y after x)."""

    w5_pivot_mm: tuple[CoordMm, CoordMm, CoordMm] = (0.0, 0.0, -0.5)
    """W5's rotation centre at W5 zero, world mm (0.5 mm below B's nominal counterbore floor)."""

    # W5's joint axes, world directions at W5 zero. theta_x tilts B in the x-z plane (what the front view
    # C2 sees, phi_x) and theta_y in the y-z plane (side view C3, phi_y), signed so that J1 ~ +I as in the
    # paper ("theta_x and theta_y substantially parallel to y_C3 and x_C2").
    # Each a direction: components in [-1, 1], length at least 0.1 (normalised where used).
    w5_theta_x_axis: tuple[Direction, Direction, Direction] = (0.0, -1.0, 0.0)
    w5_theta_y_axis: tuple[Direction, Direction, Direction] = (1.0, 0.0, 0.0)
    w5_theta_z_axis: tuple[Direction, Direction, Direction] = (0.0, 0.0, 1.0)
    w5_z_axis: tuple[Direction, Direction, Direction] = (0.0, 0.0, 1.0)
    # Small rotations (about world x, y, z, deg) of each nominal W5 axis: why J1 is close to, not exactly, I.
    w5_theta_x_axis_error_deg: tuple[SmallAngleDeg, SmallAngleDeg, SmallAngleDeg] = (0.0, 0.0, 0.4)
    w5_theta_y_axis_error_deg: tuple[SmallAngleDeg, SmallAngleDeg, SmallAngleDeg] = (0.0, 0.3, -0.3)
    w5_theta_z_axis_error_deg: tuple[SmallAngleDeg, SmallAngleDeg, SmallAngleDeg] = (0.2, 0.0, 0.0)
    w5_z_axis_error_deg: tuple[SmallAngleDeg, SmallAngleDeg, SmallAngleDeg] = (0.05, -0.05, 0.0)

    collision_tilt_deg: float = Field(default=0.2, ge=0.0, le=5.0, description="A's tilt per collision")
    interlock_z_clearance_mm: float = Field(
        default=0.2, ge=0.0, le=5.0, description="W4 z refused below B's top + this while not centred"
    )
    interlock_xy_tolerance_mm: float = Field(default=0.1, ge=0.0, le=5.0)
    interlock_step_zone_mm: float = Field(
        default=0.015, ge=0.0, le=5.0,
        description="within this gap above B's counterbore floor, W4 lowers A by at most interlock_max_step_mm "
                    "per command",
    )
    interlock_max_step_mm: float = Field(
        default=0.010, ge=1e-4, le=5.0,
        description="largest W4 step per command (one servo period; at least 0.1 um) near contact: lowering A "
                    "within the zone, "
                    "and x-y travel while A is inside B's counterbore",
    )
    stage_timeout_extra_s: float = Field(default=5.0, gt=0.0, le=600.0, description="stage-timeout fault")

    @model_validator(mode="after")
    def _check_axes(self) -> MachineConfig:
        for name in ("w5_theta_x_axis", "w5_theta_y_axis", "w5_theta_z_axis", "w5_z_axis"):
            if sum(c * c for c in getattr(self, name)) < 0.01:
                raise ValueError(f"Expected a direction of length at least 0.1 for {name}, got "
                                 f"{getattr(self, name)!r}")
        return self


class TopCameraConfig(BaseModel):
    """Top view C1 (on W1): telecentric, looking down, focal plane at world z = W1.z."""

    model_config = _STRICT

    shape: tuple[ImagePx, ImagePx] = (1024, 1280)
    """(rows, cols), each 16..8192 px."""
    um_per_px: float = Field(
        default=3.5, ge=0.05, le=100.0, description="0.05 um/px is beyond any optical microscope's resolution"
    )
    frame_time_s: float = Field(default=0.05, ge=1e-4, le=10.0, description="10 kHz to 0.1 Hz")
    noise_sigma_levels: float = Field(default=5.0, ge=0.0, le=50.0)
    depth_of_field_um: float = Field(
        default=20.0, ge=0.5, le=1000.0, description="the defocus blur grows with (dz / DOF)^2 inside it"
    )
    sigma_in_focus_px: float = Field(default=0.5, ge=0.05, le=10.0)
    sigma_at_dof_px: float = Field(default=1.5, gt=0.0, le=20.0, description="blur at the edge of the DOF")
    blur_px_per_um: float = Field(default=0.08, ge=0.0, le=10.0, description="blur growth beyond the DOF")
    sigma_max_px: float = Field(default=25.0, gt=0.0, le=100.0)
    illumination_gradient: float = Field(default=0.08, ge=0.0, le=0.5, description="+- share, fixed")
    background_level: Level = 30.0
    b_top_level: Level = 90.0
    b_floor_level: Level = 130.0
    b_hole_level: Level = 15.0
    a_level: Level = 200.0

    @model_validator(mode="after")
    def _check(self) -> TopCameraConfig:
        if not self.sigma_in_focus_px <= self.sigma_at_dof_px <= self.sigma_max_px:
            raise ValueError("Expected sigma_in_focus_px <= sigma_at_dof_px <= sigma_max_px")
        return self


class SideCameraConfig(BaseModel):
    """Front (C2) or side (C3) view: fixed, telecentric, back-lit silhouette of B."""

    model_config = _STRICT

    shape: tuple[ImagePx, ImagePx] = (1024, 1280)
    """(rows, cols), each 16..8192 px."""
    um_per_px: float = Field(
        default=2.5, ge=0.05, le=100.0, description="0.05 um/px is beyond any optical microscope's resolution"
    )
    frame_time_s: float = Field(default=0.05, ge=1e-4, le=10.0, description="10 kHz to 0.1 Hz")
    noise_sigma_levels: float = Field(default=5.0, ge=0.0, le=50.0)
    blur_sigma_px: float = Field(default=1.0, ge=0.05, le=20.0)
    illumination_gradient: float = Field(default=0.03, ge=0.0, le=0.5)
    beta_deg: tuple[SmallAngleDeg, SmallAngleDeg, SmallAngleDeg] = (0.92, 0.048, -1.13)
    """(beta_x, beta_y, beta_z): true rotation against W1, R = Rz(bz) Ry(by) Rx(bx)."""
    background_level: Level = 200.0
    body_level: Level = 40.0
    """Grey level of an opaque silhouette (B, A, the sucker) on the back-light, before light and illumination."""
    focus_stage: AxisConfig = Field(
        default_factory=lambda: AxisConfig(min=-10.0, max=10.0),
        description="the 1-DOF stage (W2 under C2, W3 under C3) that moves the camera along its optic axis, "
                    "mm: its position is the focal plane's depth from the views' mid-plane through B's nominal "
                    "centre (+ away from the camera); 1 mm/s as the SPEC's W2/W3, within +-10 mm",
    )


class DisturbanceConfig(BaseModel):
    """Light and vibration between frames, and the sizes of the light-change / vibration faults."""

    model_config = _STRICT

    light_jitter: float = Field(default=0.02, ge=0.0, le=0.5, description="per frame, uniform +- share")
    vibration_sigma_px: float = Field(default=0.05, ge=0.0, le=10.0, description="per frame offset sigma")
    light_change_step: float = Field(default=-0.15, ge=-0.9, le=1.0, description="light-change fault")
    vibration_fault_px: tuple[ShakePx, ShakePx] = (1.0, 2.0)
    """(min, max) image offset of a shaken frame, px, each 0..100."""
    vibration_fault_duration_s: float = Field(
        default=20.0, gt=0.0, le=7200.0, description="at most a run's longest time limit"
    )
    vibration_fault_share: float = Field(
        default=0.5, ge=0.0, le=1.0, description="share of frames shaken while the fault lasts"
    )

    @model_validator(mode="after")
    def _check(self) -> DisturbanceConfig:
        _ordered_pair(*self.vibration_fault_px, "vibration_fault_px")
        return self


class LtmiConfig(BaseModel):
    """The laser triangulation sensor on W1."""

    model_config = _STRICT

    offset_mm: tuple[OnW1Mm, OnW1Mm] = (-12.26, 3.17)
    """True (dx, dy) of the laser spot from C1's optic axis, world mm (within +-100: both are on W1).

    As built, not as drawn: the mount's drawing says (-12.0, 3.0) (SPEC section 3: "about (-12.0, 3.0)"),
    and the brackets, clamps and the lens's optic axis against its barrel leave a mounting error of a few
    tenths of a mm (stated assumption), here 0.31 mm. The controller knows only the drawing
    (cell.design_values) and calibrates the rest (the paper's preparation 1, (delta_x, delta_y))."""
    reading_time_s: float = Field(default=0.2, ge=1e-4, le=10.0, description="10 kHz to 0.1 Hz")
    noise_sigma_um: float = Field(default=0.3, ge=0.0, le=100.0)
    bias_max_um: float = Field(default=0.5, ge=0.0, le=100.0, description="per trial, uniform +-")
    range_mm: float = Field(default=0.5, gt=0.0, le=10.0, description="|height| beyond: out_of_range")


class GlueConfig(BaseModel):
    """UV glue between A's lower surface and B's counterbore floor, and the vacuum release."""

    model_config = _STRICT

    target_gap_um: float = Field(
        default=10.0, gt=0.0, le=100.0, description="the glue's design gap (truth's depth error is against it)"
    )
    bond_gap_min_um: float = Field(default=2.0, ge=0.0, le=100.0)
    bond_gap_max_um: float = Field(default=25.0, gt=0.0, le=200.0)
    cure_dose_s: float = Field(
        default=10.0, ge=0.1, le=600.0, description="exposure at nominal intensity, 0.1 s to 10 min"
    )
    uv_intensity: float = Field(
        default=1.0, ge=0.01, le=10.0,
        description="relative to nominal, 1 % to 10x; the cure takes cure_dose_s / uv_intensity (at most 60,000 s)",
    )
    release_shift_um: tuple[ShiftUm, ShiftUm] = (5.0, 20.0)
    """How far A moves when the vacuum lets go of uncured glue (uniform, random direction), each 0..1000 um."""

    @model_validator(mode="after")
    def _check(self) -> GlueConfig:
        _ordered_pair(self.bond_gap_min_um, self.bond_gap_max_um, "bond gap range")
        _ordered_pair(*self.release_shift_um, "release_shift_um")
        if not self.bond_gap_min_um <= self.target_gap_um <= self.bond_gap_max_um:
            raise ValueError(f"Expected target_gap_um within the bond gap range [bond_gap_min_um, bond_gap_max_um] = "
                             f"[{self.bond_gap_min_um}, {self.bond_gap_max_um}], got {self.target_gap_um}")
        return self


class BallSceneConfig(BaseModel):
    """The calibration ball of the telecentric calibration (paper section V.A): a metal ball on a slim tube
    mounted on W1, seen by C2 and C3 as a back-lit dark disc. Shown only while the scene is switched on
    (`SimCell.enable_ball_scene`); B is taken off the views meanwhile.

    The ball's centre is W1's true position plus `mount_offset_mm`. The default offset puts it at B's
    nominal top-surface centre (0, 0, 0.06), the middle of the common field of C2 and C3, when W1 is at
    its nominal start over A, (3.0, 2.0, 1.53). The controller knows that only roughly: the offset is
    absorbed by the calibration's translation (p_x, p_y).
    """

    model_config = _STRICT

    radius_mm: float = Field(default=0.15, ge=0.01, le=1.0)
    mount_offset_mm: tuple[CoordMm, CoordMm, CoordMm] = (-3.0, -2.0, -1.47)
    """Ball centre minus W1's position, world mm."""
    level: Level = 40.0
    """Grey level of the silhouette (before light and illumination), on the side cameras' background."""


class SimConfig(BaseModel):
    """The whole simulated cell. Defaults are SPEC.md section 3 (benchmarks and acceptance use them)."""

    model_config = _STRICT

    parts: PartsConfig = Field(default_factory=PartsConfig)
    placement: PlacementConfig = Field(default_factory=PlacementConfig)
    stains: StainConfig = Field(default_factory=StainConfig)
    machine: MachineConfig = Field(default_factory=MachineConfig)
    w1: XyzStageConfig = Field(default_factory=XyzStageConfig)
    w4: XyzStageConfig = Field(default_factory=_w4_stage)
    w5: W5StageConfig = Field(default_factory=W5StageConfig)
    c1: TopCameraConfig = Field(default_factory=TopCameraConfig)
    c2: SideCameraConfig = Field(default_factory=SideCameraConfig)
    c3: SideCameraConfig = Field(default_factory=lambda: SideCameraConfig(beta_deg=(0.16, 1.15, 0.95)))
    disturbances: DisturbanceConfig = Field(default_factory=DisturbanceConfig)
    ltmi: LtmiConfig = Field(default_factory=LtmiConfig)
    glue: GlueConfig = Field(default_factory=GlueConfig)
    ball: BallSceneConfig = Field(default_factory=BallSceneConfig)
    world: Literal["paper", "ideal"] = Field(
        default="paper",
        description="paper: the paper's error budget on (the tables of [sim.errors]); ideal: exact parts and "
                    "edges, a quiet LTMI, rigid stages (to isolate the controller)",
    )
    severity: float = Field(
        default=1.0, ge=0.0, le=MAX_SEVERITY,
        description="every error source's magnitudes times this (paper world only): robustness as a curve",
    )
    error_sources: tuple[ErrorSource, ...] = Field(
        default=ERROR_SOURCES, description="the paper world's sources switched on (cell budget: one at a time)"
    )
    errors: ErrorBudget = Field(default_factory=ErrorBudget)

    def source_scale(self, source: ErrorSource) -> float:
        """How strongly `source` acts: 0 in the ideal world or when it is switched off, else the severity."""
        if self.world == "ideal" or source not in self.error_sources:
            return 0.0
        return self.severity

    def error_table(self, source: ErrorSource) -> Any:
        """`source`'s table with its magnitudes scaled by `source_scale` (all zero when it is off)."""
        return getattr(self.errors, source).scaled(self.source_scale(source))

    @model_validator(mode="after")
    def _check_starts_within_limits(self) -> SimConfig:
        for name in ("c1", "c2", "c3"):
            _check_frame_size(getattr(self, name).shape, name)
        w4 = self.w4.axes()
        for axis, value in zip("xyz", self.machine.w4_start_mm, strict=True):
            if not w4[axis].min <= value <= w4[axis].max:
                raise ValueError(f"machine.w4_start_mm: {axis} = {value} is outside W4's soft limits "
                                 f"[{w4[axis].min}, {w4[axis].max}]")
        w1 = self.w1.axes()
        a = self.placement.a_nominal_lower_center_mm
        for axis, value in (("x", a[0]), ("y", a[1]), ("z", a[2] + self.parts.a_thickness_mm)):
            if not w1[axis].min <= value <= w1[axis].max:
                raise ValueError(f"placement.a_nominal_lower_center_mm: W1 must start over A, but {axis} = "
                                 f"{value} is outside W1's soft limits [{w1[axis].min}, {w1[axis].max}]")
        b = self.placement.b_nominal_floor_center_mm
        for axis, value in (("x", b[0]), ("y", b[1]), ("z", b[2] + self.parts.b_counterbore_depth_mm)):
            if not w1[axis].min <= value <= w1[axis].max:
                raise ValueError(f"placement.b_nominal_floor_center_mm: the top view on W1 must reach B, but "
                                 f"{axis} = {value} is outside W1's soft limits [{w1[axis].min}, {w1[axis].max}]")
        self._check_a_starts_above_b()
        self._check_w4_reaches_b()
        self._check_pivot_under_b()
        return self

    def _check_a_starts_above_b(self) -> None:
        """Whatever a seed draws, A's lowest point starts above B's highest: a trial never begins in contact."""
        place, parts = self.placement, self.parts
        a_lowest = (place.a_nominal_lower_center_mm[2] - place.a_offset_max_mm
                    - parts.a_outer_radius_mm * math.sin(math.radians(place.a_tilt_max_deg)))
        b_highest = (place.b_nominal_floor_center_mm[2] + place.b_offset_z_max_mm + parts.b_counterbore_depth_mm
                     + parts.b_outer_radius_mm * math.sin(math.radians(place.b_tilt_max_deg)))
        if not a_lowest > b_highest:
            raise ValueError(
                f"placement: A may start at z {a_lowest:.3f} mm (its nominal z less a_offset_max_mm and its tilt), "
                f"not above B's highest point {b_highest:.3f} mm (floor, offset, counterbore depth, tilt): "
                "a trial could begin with A in contact with B")

    def _check_pivot_under_b(self) -> None:
        """W5 turns B about a centre near B (a goniometer's, under the part): within MAX_PIVOT_DISTANCE_MM of
        B's nominal floor centre. Far off, each degree would swing B by millimetres, out of every view."""
        pivot, b = self.machine.w5_pivot_mm, self.placement.b_nominal_floor_center_mm
        distance = math.dist(pivot, b)
        if distance > MAX_PIVOT_DISTANCE_MM:
            raise ValueError(f"machine.w5_pivot_mm: {distance:.1f} mm from B's nominal floor centre; at most "
                             f"{MAX_PIVOT_DISTANCE_MM:g} mm (W5 turns B about a centre under it)")

    def _check_w4_reaches_b(self) -> None:
        """W4 must be able to carry A from its start to B's floor within its soft limits (a_offset_max and
        b_offset_xy_max either way)."""
        place, w4 = self.placement, self.w4.axes()
        slack = (place.a_offset_max_mm + place.b_offset_xy_max_mm, place.a_offset_max_mm + place.b_offset_xy_max_mm,
                 place.a_offset_max_mm + place.b_offset_z_max_mm)
        for i, axis in enumerate("xyz"):
            travel = place.b_nominal_floor_center_mm[i] - place.a_nominal_lower_center_mm[i]
            target = self.machine.w4_start_mm[i] + travel
            lo, hi = target - slack[i], target + slack[i]
            if not (w4[axis].min <= lo and hi <= w4[axis].max):
                raise ValueError(f"placement: W4 must carry A from its start to B, to {axis} = {lo:.3f}..{hi:.3f} mm, "
                                 f"outside W4's soft limits [{w4[axis].min}, {w4[axis].max}]")
