"""The paper world's LTMI: a finite spot over the parts' surfaces, per-surface and tilt systematics, noise, drift.

A laser triangulation sensor images its spot onto a position detector and reports the height of the centroid
of the light that came back. The spot is a disc of `spot_diameter_um` (sampled with a fixed pattern of
SPOT_POINTS points); each point returns light from the topmost surface under it, weighted by that surface's
reflectance there (a stain returns less light: its contrast, 0 = like the surface, 1 = black). The reading
is the weighted mean height of the points that returned light, plus a systematic error of the surface under
the spot's centre (its material and finish, and its tilt against the laser axis), a slow drift and noise.
All draws of this model come from its own random stream (SimCell.error_rng["ltmi"]).

Heights are world z in mm (the caller subtracts W1's z); errors are in um.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Protocol

import numpy as np

from devices.sim.error_budget import LtmiErrors
from devices.sim.geometry import Annulus, Pose
from devices.sim.trial import Stain

SPOT_POINTS = 37
"""Points sampling the spot's disc (a hexagonal patch of 3 rings): a 30 um spot's share on a face is
resolved to ~3 %."""

A_UPPER = "a_upper"
"""The surface the stains are on (A's upper face)."""


def spot_pattern() -> np.ndarray:
    """SPOT_POINTS points (n, 2) on a hexagonal lattice about the unit disc's centre: each stands for an equal
    area (the lattice's spacing makes their areas add up to the disc's), and the pattern is point-symmetric,
    so a tilted plane's mean height under it is its height at the centre."""
    spacing = math.sqrt(math.pi / (SPOT_POINTS * math.sqrt(3.0) / 2.0))
    grid_a, grid_b = np.meshgrid(np.arange(-3, 4), np.arange(-3, 4))
    a, b = grid_a.ravel(), grid_b.ravel()
    keep = np.abs(a + b) <= 3  # axial coordinates within 3 rings of the centre
    x = (a[keep] + 0.5 * b[keep]) * spacing
    y = b[keep] * (math.sqrt(3.0) / 2.0) * spacing
    return np.stack([x, y], axis=1)


_UNIT_SPOT = spot_pattern()


class SurfaceScene(Protocol):
    """What the LTMI sees of the world: the surfaces' planes and their shape (World's contract)."""

    def surfaces(self) -> Sequence[tuple[str, Pose, Annulus]]: ...

    def surface_offset_um(self, surface: str, local_xy_mm: np.ndarray) -> np.ndarray: ...


@dataclass(frozen=True)
class SurfaceHits:
    """The topmost surface under each of m vertical lines.

    Attributes:
        z_mm: (m,) world z of the topmost surface (plane plus shape), -inf where there is none.
        surface: (m,) index into the scene's surfaces of the topmost one, -1 where there is none.
        local_xy_mm: (S, m, 2) every line's point in each surface's local frame.
    """

    z_mm: np.ndarray
    surface: np.ndarray
    local_xy_mm: np.ndarray


def topmost_hits(scene: SurfaceScene, xy_mm: np.ndarray) -> tuple[list[tuple[str, Pose, Annulus]], SurfaceHits]:
    """The topmost surface of `scene` on vertical lines at world points `xy_mm` (m, 2): one numpy evaluation
    per surface. A surface's shape (`surface_offset_um`, along its normal) is added to its plane's height."""
    surfaces = list(scene.surfaces())
    m = len(xy_mm)
    z_all = np.full((len(surfaces), m), -np.inf)
    local_all = np.zeros((len(surfaces), m, 2))
    for s, (name, pose, annulus) in enumerate(surfaces):
        n = pose.normal
        if abs(n[2]) < 1e-9:
            continue
        centre = pose.origin_mm + annulus.height_mm * n
        z = centre[2] - (n[0] * (xy_mm[:, 0] - centre[0]) + n[1] * (xy_mm[:, 1] - centre[1])) / n[2]
        local = pose.to_local(np.column_stack([xy_mm, z]))
        r = np.hypot(local[:, 0], local[:, 1])
        inside = (r >= annulus.r_in_mm) & (r <= annulus.r_out_mm)
        # The shape is a height along the normal, added vertically: within 0.1 % on faces tilted by 2 deg.
        shape_mm = np.asarray(scene.surface_offset_um(name, local[:, :2]), dtype=float) / 1000.0
        z_all[s] = np.where(inside, z + shape_mm, -np.inf)
        local_all[s] = local[:, :2]
    top = np.argmax(z_all, axis=0)
    z_top = z_all[top, np.arange(m)]
    surface = np.where(np.isfinite(z_top), top, -1)
    return surfaces, SurfaceHits(z_top, surface, local_all)


def stain_contrast_at(stains: Sequence[Stain], contrasts: Sequence[float], local_xy_mm: np.ndarray) -> np.ndarray:
    """The contrast (0..1) of the darkest stain covering each of A's local points (m, 2) mm; 0 off the stains."""
    if not stains:
        return np.zeros(len(local_xy_mm))
    centres = np.array([(s.x_mm, s.y_mm) for s in stains])
    radii = np.array([s.radius_mm for s in stains])
    d = np.hypot(local_xy_mm[:, None, 0] - centres[None, :, 0], local_xy_mm[:, None, 1] - centres[None, :, 1])
    covered = d <= radii[None, :]
    return np.max(np.where(covered, np.asarray(contrasts, dtype=float)[None, :], 0.0), axis=1)


@dataclass(frozen=True)
class SpotReading:
    """One reading of the finite spot: the measured height (mm, world z; None with a reason when it drops
    out), the surface under the spot's centre, that surface's true height at the centre (mm, plane plus
    shape) and its tilt against the laser axis (deg)."""

    z_mm: float | None
    reason: str
    surface: str
    true_z_mm: float
    tilt_deg: float


def spot_reading(scene: SurfaceScene, centre_xy_mm: tuple[float, float], diameter_um: float,
                 stains: Sequence[Stain], contrasts: Sequence[float], min_valid_share: float,
                 stain_dropout_contrast: float) -> SpotReading:
    """What a finite spot centred at world (x, y) mm reads, before the sensor's own errors.

    The reading drops out with "no_surface" (no surface under the centre), "stain" (a stain of contrast
    >= `stain_dropout_contrast` under the centre) or "edge" (less than `min_valid_share` of the spot lies on
    the surface under its centre, off such dark stains). Otherwise it is the mean height under the spot,
    each point weighted by the light it returns (1 - the stain's contrast): points on another surface bias
    it (the centroid of the returned light).
    """
    centre = np.asarray(centre_xy_mm, dtype=float)
    points = np.vstack([centre, centre + _UNIT_SPOT * (diameter_um / 2000.0)])  # row 0: the centre itself
    surfaces, hits = topmost_hits(scene, points)
    under = int(hits.surface[0])
    if under < 0:
        return SpotReading(None, "no_surface", "", math.nan, math.nan)
    name, pose, _ = surfaces[under]
    true_z_mm, tilt = float(hits.z_mm[0]), tilt_deg(pose.normal)
    contrast = np.zeros(len(points))
    if stains:
        for s, (surface_name, _, _) in enumerate(surfaces):
            if surface_name == A_UPPER:
                on_a = hits.surface == s
                contrast[on_a] = stain_contrast_at(stains, contrasts, hits.local_xy_mm[s][on_a])
    if name == A_UPPER and contrast[0] >= stain_dropout_contrast:
        return SpotReading(None, "stain", name, true_z_mm, tilt)
    spot = slice(1, None)
    # A dark stain's points return too little light to count; a lighter one's count, with less weight.
    on_face = (hits.surface[spot] == under) & (contrast[spot] < stain_dropout_contrast)
    share = float(np.count_nonzero(on_face)) / len(on_face)
    light = np.where(hits.surface[spot] >= 0, 1.0 - contrast[spot], 0.0)
    if share < min_valid_share:
        return SpotReading(None, "edge", name, true_z_mm, tilt)
    returned = light > 0.0
    z_mm = float(np.sum(light[returned] * hits.z_mm[spot][returned]) / np.sum(light[returned]))
    return SpotReading(z_mm, "", name, true_z_mm, tilt)


def tilt_deg(normal: np.ndarray) -> float:
    """Angle (deg) between a surface's unit normal and the laser axis (world z)."""
    return math.degrees(math.atan2(math.hypot(normal[0], normal[1]), abs(normal[2])))


@dataclass(frozen=True)
class LtmiTrialDraws:
    """The LTMI's per-trial errors: each surface's systematic error (um), the sign of the tilt error, and the
    drift rate (um/min)."""

    surface_bias_um: dict[str, float]
    tilt_sign: float
    drift_um_per_min: float

    @classmethod
    def draw(cls, table: LtmiErrors, rng: np.random.Generator, surface_names: Sequence[str]) -> LtmiTrialDraws:
        """Draw a trial's values from `rng` in a fixed order (surfaces in the given order, sign, drift)."""
        bias = {name: float(rng.uniform(-table.surface_bias_max_um, table.surface_bias_max_um))
                for name in surface_names}
        sign = 1.0 if rng.random() < 0.5 else -1.0
        drift = float(rng.uniform(-table.drift_um_per_min, table.drift_um_per_min))
        return cls(bias, sign, drift)


LTMI_SURFACES = ("a_upper", "b_floor", "b_top")
"""The surfaces the LTMI reads, each with a systematic error of its own (drawn in this order)."""


class LtmiErrorModel:
    """The paper world's LTMI errors for one trial (SimLtmi applies them when the `ltmi` source is on).

    Args:
        table: the source's table, magnitudes already scaled (SimConfig.error_table("ltmi")).
        rng: the source's own stream (SimCell.error_rng["ltmi"]): the per-trial draws now, the noise later.
        surface_names: the surfaces with a systematic error each (others have none).
    """

    def __init__(self, table: LtmiErrors, rng: np.random.Generator,
                 surface_names: Sequence[str] = LTMI_SURFACES) -> None:
        self.table, self._rng = table, rng
        self.draws = LtmiTrialDraws.draw(table, rng, surface_names)

    def draw_noise_um(self) -> float:
        """This reading's extra noise (um): drawn for every reading, so the stream does not depend on outcomes."""
        return float(self._rng.normal(0.0, self.table.noise_sigma_um))

    def read(self, scene: SurfaceScene, centre_xy_mm: tuple[float, float], stains: Sequence[Stain],
             contrasts: Sequence[float], run_time_s: float, offset_um: float) -> SpotReading:
        """The spot's reading with the sensor's errors (world z mm; the true height at the centre unchanged).

        `offset_um` is the rest of the reading's error (the ideal world's noise and bias, and `draw_noise_um`'s
        noise); `run_time_s` the time since the trial began (the drift grows linearly with it)."""
        t = self.table
        spot = spot_reading(scene, centre_xy_mm, t.spot_diameter_um, stains, contrasts, t.min_valid_share,
                            t.stain_dropout_contrast)
        if spot.z_mm is None:
            return spot
        error_um = (self.draws.surface_bias_um.get(spot.surface, 0.0)
                    + self.draws.tilt_sign * t.tilt_error_um_per_deg * spot.tilt_deg
                    + self.draws.drift_um_per_min * run_time_s / 60.0
                    + offset_um)
        return SpotReading(spot.z_mm + error_um / 1000.0, "", spot.surface, spot.true_z_mm, spot.tilt_deg)


def paper_ltmi_errors(table: LtmiErrors, scale: float, rng: np.random.Generator) -> LtmiErrorModel | None:
    """The trial's LTMI error model, or None when the source is off (`scale` 0: the ideal world's LTMI, which
    then draws nothing from `rng`)."""
    return LtmiErrorModel(table, rng) if scale > 0.0 else None
