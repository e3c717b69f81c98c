"""The LTMI's laser spot as a camera sees it: a small bright Gaussian on the surface it lights.

The spot is where the laser truly is (W1's true position plus the LTMI's true offset), on the topmost surface
under its centre. C1 draws it when it falls inside its field (devices.sim.views.TopView). In this cell's
geometry it never does: the LTMI sits ~12.7 mm from C1's optic axis on W1 (sim.ltmi.offset_mm) and C1's
field is 4.5 x 3.6 mm, so a rigidly mounted spot stays ~3,600 px outside every frame. That is why the paper
calibrates the offset and guides the LTMI with the top view (behaviors.ltmi_guide), not by seeing the spot.
"""

from __future__ import annotations

from dataclasses import dataclass

PEAK_LEVEL_ON_A = 500.0
"""Grey levels at the centre of a focused spot on A's upper face (stated assumption: a laser spot of a
triangulation sensor saturates an 8-bit microscope camera set for the ring light's scene); on another face it
scales with that face's brightness against A's (its reflectance), and a defocused spot spreads the same light
over a wider Gaussian (its peak falls with the variance)."""


@dataclass(frozen=True)
class LaserSpot:
    """The laser's spot now (truth, for the renderer only).

    Attributes:
        x_mm, y_mm: world position of its centre, mm.
        z_mm: world z of the surface it lights at its centre, mm.
        surface: that surface's name ("a_upper", "b_floor", "b_top").
        diameter_um: the spot's 1/e^2 diameter, um (a Gaussian of sigma = diameter / 4).
    """

    x_mm: float
    y_mm: float
    z_mm: float
    surface: str
    diameter_um: float
