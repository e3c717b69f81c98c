"""The paper world's error budget: one config table per error source, on top of the ideal world.

`[sim] world = "paper"` (the default) switches every source on; `world = "ideal"` is the cell without them
(exact parts and edges, a quiet LTMI, rigid stages: useful to isolate the controller). `[sim] severity = K`
scales every source's magnitudes by K (0 turns them off, 2 doubles them), `[sim] error_sources` keeps only
the named sources on (what `cell budget` does, one source at a time). Each source draws its per-trial values
from a random stream of its own, so switching one source on or off never changes the others' draws.

Every magnitude says where it comes from: the paper (Li et al., 3-D microassembly, the sentence), a figure
typical of the datasheet of such a device, or a stated assumption. The fields listed in a table's `SCALED`
are magnitudes (multiplied by the severity); the others are thresholds or shapes and stay as they are.
Units are in the names (um, mm, deg, s, min, Hz, levels = 8-bit grey levels).
"""

from __future__ import annotations

from typing import Annotated, Any, ClassVar, Literal, get_args

from pydantic import BaseModel, ConfigDict, Field, model_validator

_STRICT = ConfigDict(extra="forbid", frozen=True, allow_inf_nan=False)

ErrorSource = Literal["ltmi", "side_views", "parts", "motion", "vibration", "glue", "imaging"]
ERROR_SOURCES: tuple[ErrorSource, ...] = get_args(ErrorSource)
"""The paper world's error sources, in the order `cell budget` reports them."""

MAX_SEVERITY = 5.0
"""The largest severity: five times the paper's budget is already a cell no controller should be asked to run."""

Um = Annotated[float, Field(ge=0.0, le=100.0)]
"""A small error magnitude, um (at most 0.1 mm: the parts are 30 um thick)."""

Share = Annotated[float, Field(ge=0.0, le=1.0)]
Hz = Annotated[float, Field(ge=0.01, le=1000.0)]
"""A vibration frequency, Hz: 0.01 Hz (a slow sway) to 1 kHz (structural modes of a table and its stages)."""
DecayS = Annotated[float, Field(ge=0.001, le=60.0)]
"""A decay time constant, s: 1 ms to a minute."""


def _ordered(pair: tuple[float, float], what: str) -> None:
    if not pair[0] <= pair[1]:
        raise ValueError(f"Expected {what} as (min, max) with min <= max, got {pair!r}")


def _scale_value(value: Any, k: float) -> Any:
    if isinstance(value, tuple):
        return tuple(v * k for v in value)
    return value * k


class _Source(BaseModel):
    """An error source's table: `scaled(k)` multiplies the magnitudes named in `SCALED` by k."""

    model_config = _STRICT
    SCALED: ClassVar[tuple[str, ...]] = ()

    def scaled(self, k: float) -> Any:
        """A copy with every magnitude multiplied by `k` (k >= 0; thresholds and shapes kept)."""
        if k == 1.0:
            return self
        return self.model_copy(update={name: _scale_value(getattr(self, name), k) for name in self.SCALED})


class LtmiErrors(_Source):
    """The laser triangulation sensor's errors beyond the ideal world's noise and per-trial bias.

    The paper (section V.A) states the LTMI's accuracy as about 1 um. Typical datasheet figures of such
    sensors (a 10 mm-range laser displacement sensor with a sub-um resolution): a spot of 20-30 um, a
    linearity/material error of a few tenths of a um that depends on the surface's finish and tilt, a drift
    of a few tenths of a um per minute while the head warms.
    """

    SCALED: ClassVar[tuple[str, ...]] = (
        "noise_sigma_um", "surface_bias_max_um", "tilt_error_um_per_deg", "spot_diameter_um", "drift_um_per_min",
    )

    noise_sigma_um: float = Field(
        default=0.6, ge=0.0, le=100.0,
        description="noise per reading, added in quadrature to sim.ltmi.noise_sigma_um (0.3): ~0.67 um in all, "
                    "the paper's ~1 um accuracy with the systematic terms",
    )
    surface_bias_max_um: float = Field(
        default=0.5, ge=0.0, le=100.0,
        description="systematic error of each surface (A's upper, B's top, B's floor: material and finish), "
                    "drawn per trial uniform +-; it does not cancel in a height difference between surfaces",
    )
    tilt_error_um_per_deg: float = Field(
        default=0.2, ge=0.0, le=100.0,
        description="systematic error per degree of the surface's tilt against the laser axis (sign per trial)",
    )
    spot_diameter_um: float = Field(
        default=30.0, ge=0.0, le=500.0,
        description="the laser spot's diameter; the reading averages the heights under it",
    )
    drift_um_per_min: float = Field(
        default=0.2, ge=0.0, le=100.0, description="slow linear drift of the reading, drawn per trial uniform +-"
    )
    min_valid_share: Share = Field(
        default=0.7,
        description="a reading drops out (reason 'edge') when less than this share of the spot lies on the "
                    "surface under its centre (an edge, the hole, or a dark stain inside the spot)",
    )
    stain_dropout_contrast: Share = Field(
        default=0.5,
        description="a stain darker than this contrast (1 - its level / the surface's) returns too little "
                    "light: no reading; a lighter one is read with its share of the spot biased",
    )


class SideViewErrors(_Source):
    """B's machined edge as the front (C2) and side (C3) views see it.

    The paper (section V.B): B's attitude from the side views is accurate to about 0.2 deg, and calibration
    errors of the rotation matrices dominate (Fig. 7: within +-0.25 deg). Stated assumption for the edge: a
    turned part's top rim with a small chamfer, burrs of a few um and a roughness of about 1 um (a fine-turned
    Ra of ~0.4 um), seen by a telecentric lens whose depth of field is about +-1 mm.
    """

    SCALED: ClassVar[tuple[str, ...]] = (
        "chamfer_um", "burr_height_um", "roughness_sigma_um", "blur_px_per_mm",
    )

    chamfer_um: tuple[Um, Um] = (5.0, 15.0)
    """(min, max) width of the 45-degree chamfer on B's top rim, drawn per trial, um."""
    burr_height_um: float = Field(default=3.0, ge=0.0, le=100.0, description="the tallest burr on B's rim")
    burrs_per_mm: float = Field(default=1.0, ge=0.0, le=100.0, description="burrs per mm of B's rim")
    burr_length_um: tuple[Um, Um] = (20.0, 80.0)
    """(min, max) length along the rim of one burr, um."""
    roughness_sigma_um: float = Field(default=0.8, ge=0.0, le=100.0, description="rim height roughness")
    roughness_correlation_um: float = Field(
        default=15.0, ge=0.1, le=1000.0, description="its correlation length (at least 0.1 um, far below a pixel)"
    )
    focus: Literal["edge", "mid_plane"] = Field(
        default="edge",
        description="where the side lenses focus: 'edge', on the rim point that forms B's edge at the field's "
                    "centre (the paper's W2 and W3 move the front and side views 'independently for auto "
                    "focus'; B is 8 mm wide, so that point lies ~4 mm from B's mid-plane and changes sides when "
                    "B's tilt toward the camera changes sign); 'mid_plane', fixed on B's mid-plane (no autofocus)",
    )
    depth_of_field_mm: float = Field(
        default=1.0, ge=0.001, le=100.0, description="half depth of field of the side lenses about their focal plane"
    )
    blur_px_per_mm: float = Field(
        default=4.0, ge=0.0, le=100.0, description="growth of the edge's blur sigma per mm beyond the depth of field"
    )

    @model_validator(mode="after")
    def _check(self) -> SideViewErrors:
        _ordered(self.chamfer_um, "chamfer_um")
        _ordered(self.burr_length_um, "burr_length_um")
        return self


class PartTolerances(_Source):
    """The parts as made, drawn per trial: the cell knows only their nominal sizes ([process]).

    Stated assumption: machining and lapping tolerances of such micro-parts (a 30 um slice lapped to
    +-2 um, a counterbore turned to +-2 um); the sucker's end surface (the paper's note on the sucker) seats
    each grasped A slightly differently.
    """

    SCALED: ClassVar[tuple[str, ...]] = (
        "a_thickness_um", "a_bow_um", "a_radius_um", "b_depth_um", "b_radius_um", "seat_tilt_deg",
        "roughness_sigma_um",
    )

    a_thickness_um: float = Field(default=2.0, ge=0.0, le=100.0, description="A's thickness, uniform +-")
    a_bow_um: float = Field(
        default=1.0, ge=0.0, le=100.0, description="A's bow across its outer diameter (spherical), uniform +-"
    )
    a_radius_um: float = Field(default=2.0, ge=0.0, le=100.0, description="A's inner and outer radii, uniform +-")
    b_depth_um: float = Field(default=2.0, ge=0.0, le=100.0, description="B's counterbore depth, uniform +-")
    b_radius_um: float = Field(default=2.0, ge=0.0, le=100.0, description="B's hole and counterbore radii, +-")
    seat_tilt_deg: float = Field(
        default=0.05, ge=0.0, le=5.0, description="extra tilt of A on the sucker per grasp, uniform +- per axis"
    )
    roughness_sigma_um: float = Field(
        default=0.1, ge=0.0, le=2.0,
        description="height roughness of A's and B's flat faces (lapped, turned): at most 2 um rms, a rough-turned "
                    "face (a rougher one is not a face a 10 um glue gap can be set on)",
    )


class MotionErrors(_Source):
    """The stages as real precision stages move: acceleration, settling, backlash, crosstalk, drift.

    Typical datasheet figures of stepper- or DC-motor-driven micro-positioning stages with 0.1 um resolution
    (e.g. 1 mm/s, 0.3 um repeatability as the paper's): acceleration of a few mm/s^2, a landing that rings
    for a fraction of a second before the controller reports on target, a backlash of about a micrometre,
    straightness and crosstalk of about a micrometre per millimetre travelled, and a thermal drift of a few
    tenths of a micrometre per minute between W4 and W1 (no enclosure).
    """

    SCALED: ClassVar[tuple[str, ...]] = (
        "ring_um", "backlash_um", "crosstalk_um_per_mm", "drift_um_per_min",
    )

    acceleration_mm_s2: float = Field(
        default=2.0, ge=0.01, le=10000.0,
        description="acceleration and deceleration of every axis (deg/s^2 for a rotary one): not an error, a "
                    "property of the stage, not scaled",
    )
    ring_um: float = Field(
        default=0.5, ge=0.0, le=100.0, description="amplitude of the landing's ring (deg/1000 for a rotary axis)"
    )
    ring_hz: float = Field(default=20.0, ge=0.1, le=1000.0, description="the ring's frequency")
    ring_decay_s: float = Field(default=0.08, ge=0.001, le=10.0, description="its decay time constant")
    on_target_window_um: float = Field(
        default=0.1, ge=0.001, le=100.0, description="the controller reports on target once the ring is within this"
    )
    backlash_um: float = Field(
        default=1.0, ge=0.0, le=100.0, description="lost motion on a reversal, per linear axis, drawn per trial 0..max"
    )
    crosstalk_um_per_mm: float = Field(
        default=1.0, ge=0.0, le=100.0,
        description="uncommanded motion of each axis per mm travelled by another (straightness), per trial +-",
    )
    drift_um_per_min: float = Field(
        default=0.2, ge=0.0, le=100.0, description="thermal drift of W4 against W1, per axis, per trial uniform +-"
    )


class VibrationErrors(_Source):
    """Relative motion of A (on W4), B (on W5) and the cameras, steady and in bursts.

    The paper names environmental vibration as a potential cause of failure. Stated assumption: a table
    without active isolation in a building: a steady sub-micrometre motion at 10-60 Hz, and bursts (a door,
    a footstep, a nearby machine) of up to about a micrometre that die out within a second or two.
    """

    SCALED: ClassVar[tuple[str, ...]] = ("steady_um", "burst_um")

    steady_um: float = Field(default=0.15, ge=0.0, le=100.0, description="steady amplitude per body (rms)")
    steady_hz: tuple[Hz, Hz] = (10.0, 60.0)
    """(min, max) frequency of the steady motion's components, Hz."""
    burst_per_min: float = Field(default=1.0, ge=0.0, le=600.0, description="mean rate of bursts")
    burst_um: tuple[Um, Um] = (0.3, 1.0)
    """(min, max) peak amplitude of a burst, um."""
    burst_decay_s: tuple[DecayS, DecayS] = (0.5, 2.0)
    """(min, max) decay time constant of a burst, s."""
    burst_hz: tuple[Hz, Hz] = (5.0, 20.0)
    """(min, max) frequency of a burst's motion, Hz."""

    @model_validator(mode="after")
    def _check(self) -> VibrationErrors:
        for name in ("steady_hz", "burst_um", "burst_decay_s", "burst_hz"):
            _ordered(getattr(self, name), name)
        return self


class GlueErrors(_Source):
    """The UV glue as it cures and the sucker as it lets go.

    Stated assumption, from typical UV-adhesive datasheets: a linear shrinkage of a few per cent of the
    glue gap during the cure, a lamp whose intensity varies by +-20 % between trials (ageing, warm-up), so
    the cure takes the dose over the intensity; a small lateral shift when the vacuum lets the bonded A go.
    """

    SCALED: ClassVar[tuple[str, ...]] = ("shrinkage_percent", "intensity_spread", "release_shift_um")

    shrinkage_percent: tuple[Annotated[float, Field(ge=0.0, le=50.0)], Annotated[float, Field(ge=0.0, le=50.0)]] = (
        2.0, 4.0)
    """(min, max) linear shrinkage of the glue gap during the cure, drawn per trial, %."""
    intensity_spread: float = Field(
        default=0.2, ge=0.0, le=0.9, description="the lamp's intensity per trial: nominal times 1 +- this (uniform)"
    )
    release_shift_um: tuple[Um, Um] = (0.1, 0.5)
    """(min, max) lateral shift of the bonded A when the vacuum lets go, um, in a random direction."""

    @model_validator(mode="after")
    def _check(self) -> GlueErrors:
        _ordered(self.shrinkage_percent, "shrinkage_percent")
        _ordered(self.release_shift_um, "release_shift_um")
        return self


class ImagingErrors(_Source):
    """The top view's scene as a microscope sees real parts: texture, uneven and drifting light, stains.

    The paper: stains on A's surface from the vacuum sucker caused its 3 failures; light changes are named
    as a cause. Stated assumption: lapped and turned metal and silicon surfaces show a reflectance texture of
    a few per cent at 5-20 um; a ring light is uneven by ~10 % and drifts by a few per cent per minute.
    """

    SCALED: ClassVar[tuple[str, ...]] = ("texture_contrast", "illumination_unevenness", "light_drift_per_min")

    texture_contrast: float = Field(
        default=0.06, ge=0.0, le=0.5, description="rms reflectance variation of A's and B's faces (share)"
    )
    texture_scale_um: float = Field(
        default=10.0, ge=0.1, le=1000.0, description="the texture's correlation length (at least 0.1 um)"
    )
    illumination_unevenness: float = Field(
        default=0.05, ge=0.0, le=0.5, description="extra uneven light (share), drawn in its shape per trial"
    )
    light_drift_per_min: float = Field(
        default=0.03, ge=0.0, le=0.5, description="slow drift of the light level, per trial uniform +- (share/min)"
    )
    stain_level: tuple[Annotated[float, Field(ge=0.0, le=255.0)], Annotated[float, Field(ge=0.0, le=255.0)]] = (
        40.0, 160.0)
    """(min, max) grey level of each stain (varying contrast on A's level 200), drawn per stain."""

    @model_validator(mode="after")
    def _check(self) -> ImagingErrors:
        _ordered(self.stain_level, "stain_level")
        return self


class ErrorBudget(BaseModel):
    """The tables of the paper world's error sources ([sim.errors.<source>])."""

    model_config = _STRICT

    ltmi: LtmiErrors = Field(default_factory=LtmiErrors)
    side_views: SideViewErrors = Field(default_factory=SideViewErrors)
    parts: PartTolerances = Field(default_factory=PartTolerances)
    motion: MotionErrors = Field(default_factory=MotionErrors)
    vibration: VibrationErrors = Field(default_factory=VibrationErrors)
    glue: GlueErrors = Field(default_factory=GlueErrors)
    imaging: ImagingErrors = Field(default_factory=ImagingErrors)
