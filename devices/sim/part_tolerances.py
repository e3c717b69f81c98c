"""The parts as made: sizes off their nominal values by machining tolerances, A's bow, the faces' roughness.

The error source `parts` (devices.sim.error_budget.PartTolerances). The cell knows only the nominal sizes
([process], and sim.parts as drawn); the world is built from the sizes drawn here. Heights of a face are
its plane (the part's frame) plus `AsMadeParts.surface_offset_um`: A's spherical bow on its upper face and
a smooth random roughness on every face, both fixed to the part.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from devices.sim.config import PartsConfig
from devices.sim.error_budget import PartTolerances
from devices.sim.geometry import rot_x, rot_y

ROUGHNESS_WAVES = 16
"""Plane waves summed per face for its roughness: enough for a random-looking surface, cheap to evaluate."""
ROUGHNESS_WAVELENGTH_UM = (20.0, 200.0)
"""(min, max) wavelength of the roughness's waves: the scale of a lapped or fine-turned finish, um."""
FACES = ("a_upper", "b_floor", "b_top")
"""The faces the LTMI can touch (the names of World's surfaces)."""


@dataclass(frozen=True)
class Roughness:
    """A smooth random height field: the sum of plane waves, in um, over a face's local x-y in mm."""

    wave_per_mm: np.ndarray  # (k, 2) wave vectors, rad per mm
    phase_rad: np.ndarray  # (k,)
    amplitude_um: float  # per wave: sqrt(2 / k) * sigma gives an rms of sigma

    def height_um(self, local_xy_mm: np.ndarray) -> np.ndarray:
        """Height (um) at local points (n, 2) mm."""
        if self.amplitude_um == 0.0:
            return np.zeros(len(local_xy_mm))
        phase = np.asarray(local_xy_mm, dtype=float) @ self.wave_per_mm.T + self.phase_rad
        out: np.ndarray = self.amplitude_um * np.cos(phase).sum(axis=1)
        return out


def _roughness(rng: np.random.Generator, sigma_um: float) -> Roughness:
    lo, hi = ROUGHNESS_WAVELENGTH_UM
    wavelength_mm = rng.uniform(lo, hi, ROUGHNESS_WAVES) / 1000.0
    direction = rng.uniform(0.0, 2.0 * math.pi, ROUGHNESS_WAVES)
    k = 2.0 * math.pi / wavelength_mm
    waves = np.stack([k * np.cos(direction), k * np.sin(direction)], axis=1)
    phase = rng.uniform(0.0, 2.0 * math.pi, ROUGHNESS_WAVES)
    return Roughness(waves, phase, sigma_um * math.sqrt(2.0 / ROUGHNESS_WAVES))


_FLAT = Roughness(np.zeros((0, 2)), np.zeros(0), 0.0)


@dataclass(frozen=True)
class AsMadeParts:
    """One trial's parts as made (truth).

    Attributes:
        parts: the true sizes (the same fields as sim.parts), mm.
        a_bow_um: A's bow, the height of its faces' centre above the plane of their outer rim (um; > 0 a dome).
        seat_rotation: the extra tilt of A on the sucker in this grasp (3, 3), applied after the placement's.
        roughness: each face's roughness (FACES).
    """

    parts: PartsConfig
    a_bow_um: float = 0.0
    seat_rotation: np.ndarray = field(default_factory=lambda: np.eye(3))
    roughness: dict[str, Roughness] = field(default_factory=dict)

    def surface_offset_um(self, surface: str, local_xy_mm: np.ndarray) -> np.ndarray:
        """Height (um) of face `surface` above its plane at local points (n, 2) mm: bow and roughness."""
        xy = np.asarray(local_xy_mm, dtype=float).reshape(-1, 2)
        out = self.roughness.get(surface, _FLAT).height_um(xy)
        if surface == "a_upper" and self.a_bow_um != 0.0:
            r2 = (xy[:, 0] ** 2 + xy[:, 1] ** 2) / self.parts.a_outer_radius_mm**2
            out = out + self.a_bow_um * (1.0 - r2)
        return out

    @property
    def a_thickness_um(self) -> float:
        """A's true thickness, um."""
        return self.parts.a_thickness_mm * 1000.0


def nominal_parts(parts: PartsConfig) -> AsMadeParts:
    """The parts exactly as drawn (the ideal world)."""
    return AsMadeParts(parts)


def draw_parts(nominal: PartsConfig, tolerances: PartTolerances, rng: np.random.Generator,
               scale: float) -> AsMadeParts:
    """One trial's parts from their nominal sizes and the (already scaled) tolerances; `scale` 0: nominal.

    Radii keep their order (A inside B's counterbore): a radius that would cross another is clamped 1 um
    short of it (only at severities far beyond the paper's tolerances)."""
    if scale == 0.0:
        return nominal_parts(nominal)
    t = tolerances

    def off_mm(tol_um: float) -> float:
        return float(rng.uniform(-tol_um, tol_um)) / 1000.0

    a_in = nominal.a_inner_radius_mm + off_mm(t.a_radius_um)
    a_out = nominal.a_outer_radius_mm + off_mm(t.a_radius_um)
    hole = nominal.b_hole_radius_mm + off_mm(t.b_radius_um)
    bore = nominal.b_counterbore_radius_mm + off_mm(t.b_radius_um)
    thickness = max(0.005, nominal.a_thickness_mm + off_mm(t.a_thickness_um))
    depth = max(0.005, nominal.b_counterbore_depth_mm + off_mm(t.b_depth_um))
    bow_um = float(rng.uniform(-t.a_bow_um, t.a_bow_um))
    sx, sy = rng.uniform(-t.seat_tilt_deg, t.seat_tilt_deg, size=2)
    roughness = {face: _roughness(rng, t.roughness_sigma_um) for face in FACES}
    gap_mm = 0.001
    a_out = min(a_out, bore - gap_mm)
    a_in = min(a_in, a_out - gap_mm)
    hole = min(hole, bore - gap_mm)
    parts = nominal.model_copy(update={
        "a_inner_radius_mm": a_in, "a_outer_radius_mm": a_out, "a_thickness_mm": thickness,
        "b_hole_radius_mm": hole, "b_counterbore_radius_mm": bore, "b_counterbore_depth_mm": depth,
    })
    return AsMadeParts(parts, bow_um, rot_y(float(sy)) @ rot_x(float(sx)), roughness)
