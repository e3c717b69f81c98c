"""Validated parameters of the controllers and of the process (Table I of the paper, SPEC.md section 1)."""

from __future__ import annotations

from pydantic import BaseModel, ConfigDict, Field, model_validator

_STRICT = ConfigDict(extra="forbid", frozen=True, allow_inf_nan=False)

MAX_GAIN = 10.0  # an incremental gain above 10 overshoots by an order of magnitude every period
MAX_ATTITUDE_STEP_DEG = 10.0  # W5 tilts B by a few degrees; a larger step per period is no servo step
MAX_ATTITUDE_TOLERANCE_DEG = 1.0  # Table I settles to 0.3 deg; a degree is no alignment
MAX_FOCUS_SAMPLES = 500  # frames of one coarse focus sweep (2 * half range / step): the default takes 13


class ServoParams(BaseModel):
    """One incremental PI/PID servo: gains (dimensionless), control period (s), settle rule."""

    model_config = _STRICT

    kp: float = Field(ge=0.0, le=MAX_GAIN)
    ki: float = Field(ge=1e-6, le=MAX_GAIN)
    kd: float = Field(default=0.0, ge=0.0, le=MAX_GAIN)
    period_s: float = Field(ge=0.01, le=60.0, description="10 ms (faster than any camera frame) to 1 min")
    tolerance: float = Field(
        ge=1e-4, le=100.0,
        description="error bound, in the unit of the servo (deg or um): 0.1 nm or 1e-4 deg to 100 um",
    )
    n_settle: int = Field(default=5, ge=1, le=100, description="n_T: consecutive periods inside tolerance")
    max_periods: int = Field(default=80, ge=1, le=10_000)
    max_step: float = Field(
        ge=1e-4, le=1000.0, description="largest command step per period (deg or um): at most 1 mm"
    )
    feedforward_above: float | None = Field(
        default=None, gt=0.0, le=1000.0,
        description="error (servo unit) above which a period steps straight toward the target through the "
                    "calibrated Jacobian instead of the PI/PID increment (None: the paper's controller only)",
    )
    feedforward_gain: float = Field(default=0.9, gt=0.0, le=1.0, description="share of the error one such step takes")
    settle_mean_tolerance: float | None = Field(
        default=None, gt=0.0, le=100.0,
        description="once settled (n_T periods inside tolerance, the stage held still), the mean error of those "
                    "periods must be inside this too, or one step of that mean is taken and the settling starts "
                    "again: the mean of n_T readings tells an offset from the noise (None: the paper's rule only)",
    )


# Table I of the paper: gains, control periods and the accuracy each controller settles to (0.3 deg, 3 um,
# 2 um), the paper profile's baseline. The optimised profile derives its own tolerances and settle rules from
# the sensors' noise (behaviors.stages_optimised.optimised_control).
def _attitude() -> ServoParams:
    return ServoParams(kp=0.08, ki=0.35, period_s=0.8, tolerance=0.3, max_step=0.5)


def _centre() -> ServoParams:
    return ServoParams(kp=0.05, ki=0.38, period_s=0.9, tolerance=3.0, max_step=40.0)


def _depth() -> ServoParams:
    return ServoParams(kp=0.09, ki=0.29, kd=0.04, period_s=1.1, tolerance=2.0, max_step=20.0)


class ControlParams(BaseModel):
    """Controllers I (attitude, deg), II (centre, um) and III (depth, um) with Table I's gains."""

    model_config = _STRICT

    attitude: ServoParams = Field(default_factory=_attitude)
    centre: ServoParams = Field(default_factory=_centre)
    depth: ServoParams = Field(default_factory=_depth)

    @model_validator(mode="after")
    def _check_attitude_degrees(self) -> ControlParams:
        # The attitude servo's unit is the degree, not the micrometre of the others: tighter bounds.
        a = self.attitude
        if a.max_step > MAX_ATTITUDE_STEP_DEG:
            raise ValueError(f"attitude.max_step: at most {MAX_ATTITUDE_STEP_DEG} deg per period, got {a.max_step}")
        if a.tolerance > MAX_ATTITUDE_TOLERANCE_DEG:
            raise ValueError(f"attitude.tolerance: at most {MAX_ATTITUDE_TOLERANCE_DEG} deg, got {a.tolerance}")
        if a.feedforward_above is not None and a.feedforward_above > MAX_ATTITUDE_STEP_DEG:
            raise ValueError(f"attitude.feedforward_above: at most {MAX_ATTITUDE_STEP_DEG} deg, "
                             f"got {a.feedforward_above}")
        return self


class ProcessParams(BaseModel):
    """Geometry of the parts and the process choices of the tree (mm unless named)."""

    model_config = _STRICT

    # Micro-parts (as the simulator's sim.parts): radii 10 um to 10 mm, thickness and depth 5 um to 1 mm.
    a_inner_radius_mm: float = Field(default=0.5, ge=0.01, le=10.0)
    a_outer_radius_mm: float = Field(default=1.5, ge=0.01, le=10.0)
    a_thickness_mm: float = Field(default=0.030, ge=0.005, le=1.0)
    b_hole_radius_mm: float = Field(default=0.5, ge=0.01, le=10.0)
    b_counterbore_radius_mm: float = Field(default=1.525, ge=0.01, le=10.0)
    b_counterbore_depth_mm: float = Field(default=0.060, ge=0.005, le=1.0)
    glue_gap_um: float = Field(
        default=10.0, ge=0.1, le=100.0,
        description="glue film under A: 0.1 to 100 um, above min_gap_um and inside the counterbore",
    )
    guide_distance_mm: float = Field(default=1.0, gt=0.0, le=10.0, description="d of eqs (1)-(2)")
    depth_guide_distance_mm: float = Field(
        default=0.65, gt=0.0, le=10.0,
        description="distance from the centre of the depth points (P2' on B's floor and on A): the nearer "
                    "the centre, the less a residual tilt between A and B moves the gap there",
    )
    approach_clearance_um: float = Field(
        default=20.0, ge=1.0, le=2000.0,
        description="A's lower surface above B's top surface after coarse z: 1 um to 2 mm",
    )
    min_gap_um: float = Field(
        default=3.0, ge=0.1, le=100.0, description="depth servo never commands a smaller gap"
    )
    a_focus_half_range_mm: float = Field(
        default=0.26, ge=0.005, le=2.0, description="A's height is known to +-0.2 mm from the preparation"
    )
    b_focus_half_range_mm: float = Field(default=0.08, ge=0.005, le=2.0)
    focus_step_mm: float = Field(
        default=0.04, ge=0.001, le=0.5,
        description="coarse sweep step, 1 um to 0.5 mm; the fine one is 1/4 (at most 500 frames a sweep)",
    )
    ltmi_retries: int = Field(default=3, ge=1, le=20)
    ltmi_samples_attitude: int = Field(default=1, ge=1, le=50, description="readings averaged at P1..P3")
    ltmi_samples_depth: int = Field(
        default=5, ge=1, le=50, description="readings averaged on B's floor, at P2' and per depth period"
    )
    ltmi_samples_reference: int = Field(
        default=15, ge=1, le=100,
        description="readings averaged where the optimised profile measures a height once to refer to it later "
                    "(B's floor, the top-surface reference): 0.67 um of noise per reading leaves 0.17 um",
    )
    glue_shrinkage_percent: float = Field(
        default=3.0, ge=0.0, le=20.0,
        description="the glue's linear shrinkage in the cure (datasheet: a few per cent of the film): the "
                    "optimised profile sets the gap that much wider so that it shrinks onto the target",
    )
    servo_retries: int = Field(default=2, ge=1, le=10)
    reacquire_budget: int = Field(default=2, ge=0, le=20, description="re-acquisitions before fallback")
    fallback_min_inlier_share: float = Field(default=0.6, gt=0.0, le=1.0)
    cure_time_s: float = Field(
        default=13.2, ge=0.1, le=600.0,
        description="UV exposure, s at the lamp's rated intensity (0.1 s to 10 min). Derived: the glue's 10 s "
                    "dose with a 5 % margin (10.5 s), over the dimmest lamp its datasheet allows (0.8 of rated, "
                    "+-20 %): 10.5 / 0.8 = 13.1 s, rounded up. The lamp reports time, not the dose received",
    )
    lift_clear_mm: float = Field(
        default=1.0, ge=0.1, le=50.0,
        description="the safe stop's and the release's lift of A: at least 0.1 mm and out of B's counterbore",
    )
    safe_stop_timeout_s: float = Field(
        default=120.0, ge=1.0, le=3600.0,
        description="run time the safe stop waits for the lift; a stage still moving then is stopped and reported",
    )
    # The final inspection (after the release): outside these the part is `rejected`, not `success`.
    accept_center_um: float = Field(default=3.0, gt=0.0, le=100.0, description="largest measured centre error")
    accept_depth_um: float = Field(default=2.0, gt=0.0, le=100.0, description="largest measured depth error")
    accept_attitude_deg: float = Field(default=0.3, gt=0.0, le=10.0, description="largest measured attitude error")
    glue_bond_gap_min_um: float = Field(
        default=2.0, ge=0.0, le=100.0, description="the glue's datasheet: the smallest gap it bonds"
    )
    glue_bond_gap_max_um: float = Field(
        default=25.0, gt=0.0, le=200.0, description="the glue's datasheet: the largest gap it bonds"
    )

    @model_validator(mode="after")
    def _check_geometry(self) -> ProcessParams:
        for name in ("guide_distance_mm", "depth_guide_distance_mm"):
            d_mm = getattr(self, name)
            if not self.a_inner_radius_mm < d_mm < self.a_outer_radius_mm:
                raise ValueError(f"{name} must lie between A's radii "
                                 f"({self.a_inner_radius_mm}, {self.a_outer_radius_mm}), got {d_mm}")
        if self.a_outer_radius_mm >= self.b_counterbore_radius_mm:
            raise ValueError("A's outer radius must be smaller than B's counterbore radius")
        if self.b_hole_radius_mm >= self.b_counterbore_radius_mm:
            raise ValueError(f"b_hole_radius_mm ({self.b_hole_radius_mm}) must be smaller than "
                             f"b_counterbore_radius_mm ({self.b_counterbore_radius_mm})")
        self._check_process()
        return self

    def _check_process(self) -> None:
        if not self.min_gap_um < self.glue_gap_um:
            raise ValueError(f"glue_gap_um ({self.glue_gap_um}) must be larger than min_gap_um ({self.min_gap_um})")
        if not self.glue_bond_gap_min_um <= self.glue_gap_um <= self.glue_bond_gap_max_um:
            raise ValueError(f"glue_gap_um ({self.glue_gap_um}) must lie inside the glue's bonding range "
                             f"[glue_bond_gap_min_um, glue_bond_gap_max_um] = "
                             f"[{self.glue_bond_gap_min_um}, {self.glue_bond_gap_max_um}]")
        if not self.glue_gap_um / 1000.0 < self.b_counterbore_depth_mm:
            raise ValueError(f"glue_gap_um ({self.glue_gap_um}) must put A's lower surface inside B's counterbore "
                             f"(b_counterbore_depth_mm = {self.b_counterbore_depth_mm})")
        if not self.lift_clear_mm > self.b_counterbore_depth_mm:
            raise ValueError(f"lift_clear_mm ({self.lift_clear_mm}) must lift A out of B's counterbore "
                             f"(b_counterbore_depth_mm = {self.b_counterbore_depth_mm})")
        for name, half_range_mm, step_mm in (
            ("a_focus_half_range_mm", self.a_focus_half_range_mm, self.focus_step_mm),
            ("b_focus_half_range_mm", self.b_focus_half_range_mm, self.focus_step_mm / 2),
        ):
            if 2.0 * half_range_mm / step_mm > MAX_FOCUS_SAMPLES:
                raise ValueError(f"{name} / focus_step_mm: a focus sweep of {2.0 * half_range_mm / step_mm:.0f} "
                                 f"frames (at most {MAX_FOCUS_SAMPLES}); take a larger focus_step_mm")
            if half_range_mm < step_mm:
                raise ValueError(f"{name} ({half_range_mm:g}) / focus_step_mm: a focus sweep of fewer than 3 frames "
                                 f"(the half range must be at least the step, {step_mm:g} mm) finds no peak")
