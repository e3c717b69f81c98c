"""A second, physically based image model of the cell's cameras, written apart from devices/sim/render.py.

It exists so that perception is tested against frames it was not tuned on: a reflectance map of the scene
sampled on a supersampled grid, each surface blurred by the wave-optics point-spread function of its own
defocus (diffraction and defocus together, polychromatic), the surfaces composited in occlusion order,
the pixels integrated, and a sensor's photon shot noise, read noise, gain, saturation and 8-bit
quantisation. Not wired into the SimCell: `render_top_view` and `render_side_view` take a scene with its
truth and return a uint8 frame.

Modules: `psf` (the objective and its PSF), `surfaces` (coverage, texture and stain maps), `sensor`
(pixel integration and noise), `top_view` (C1: A's ring over B's faces), `side_view` (C2/C3: B's back-lit
silhouette).
"""

from devices.sim.optics.psf import C1_OBJECTIVE, SIDE_OBJECTIVE, Objective, psf_kernel
from devices.sim.optics.sensor import SENSOR, Sensor, expose
from devices.sim.optics.side_view import SideScene, render_side_view, side_radiance
from devices.sim.optics.top_view import PartA, PartB, Stain, TopScene, render_top_view, top_radiance

__all__ = [
    "C1_OBJECTIVE",
    "SENSOR",
    "SIDE_OBJECTIVE",
    "Objective",
    "PartA",
    "PartB",
    "Sensor",
    "SideScene",
    "Stain",
    "TopScene",
    "expose",
    "psf_kernel",
    "render_side_view",
    "render_top_view",
    "side_radiance",
    "top_radiance",
]
