"""The microscope objective and its point-spread function: diffraction and defocus from one pupil.

The cameras are telecentric, so the PSF is the same all over the field and depends only on a surface's
distance dz from the focal plane. The incoherent intensity PSF of a circular pupil of numerical aperture
NA is |FT(P)|^2 with P the pupil's amplitude times its defocus phase; the angular-spectrum phase
2 pi dz (sqrt(1/lambda^2 - f^2) - 1/lambda) is exact in scalar optics at any NA. In focus that is the Airy
pattern (first zero 0.61 lambda / NA); far out of focus it tends to the geometric pillbox of radius
|dz| tan(asin NA), the circle of confusion. The light is a white LED: the PSF is the mean over a few
wavelengths, which also smooths the monochromatic rings. Illumination is taken as incoherent (a condenser
or ring light filling the objective's aperture): intensities add, so a frame is the radiance map
convolved with this PSF.

Units: um in object space (the telecentric lens images at a fixed magnification, so object-side um and px
are all that matter), px = the camera's pixels, subpx = the supersampled grid's pixels.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache

import numpy as np

_FINE = 3  # the PSF is computed on a grid 3x finer than the subpx grid, then integrated over each subpx
_AIRY_LOBES = 4.0  # the kernel reaches this many Airy first-zero radii beyond the geometric blur radius
MAX_DEFOCUS_UM = 500.0
"""The largest defocus a kernel is made for (an 86 um blur radius at NA 0.17, 25 px): a face further out of
focus shows no edge any measurement could use; the top view blurs it as if at this defocus."""


@dataclass(frozen=True)
class Objective:
    """A telecentric microscope objective on a camera.

    na: object-side numerical aperture. um_per_px: object-side size of one camera pixel.
    wavelengths_um: the wavelengths averaged (equal weights), um. supersample: subpx per px along each axis.
    """

    na: float
    um_per_px: float
    wavelengths_um: tuple[float, ...] = (0.47, 0.53, 0.59, 0.65)
    supersample: int = 4

    def __post_init__(self) -> None:
        if not 0.0 < self.na < 1.0:
            raise ValueError(f"Expected 0 < na < 1, got {self.na}")
        if self.um_per_px <= 0.0 or self.supersample < 1 or not self.wavelengths_um:
            raise ValueError("Expected um_per_px > 0, supersample >= 1 and at least one wavelength")

    @property
    def subpx_um(self) -> float:
        """The supersampled grid's pitch, um."""
        return self.um_per_px / self.supersample

    @property
    def mean_wavelength_um(self) -> float:
        return float(np.mean(self.wavelengths_um))

    def depth_of_field_um(self) -> float:
        """Half the depth of field, um, by the usual microscope formula (total = lambda / NA^2 + e / NA with
        e the object-side pixel: the diffraction term plus the range where the blur stays within a pixel)."""
        return 0.5 * (self.mean_wavelength_um / self.na**2 + self.um_per_px / self.na)

    def blur_radius_um(self, dz_um: float) -> float:
        """Geometric circle of confusion's radius at ``dz_um`` from the focal plane, um."""
        return abs(dz_um) * math.tan(math.asin(self.na))

    def airy_radius_um(self) -> float:
        """Radius of the in-focus Airy disc's first dark ring at the mean wavelength, um."""
        return 0.61 * self.mean_wavelength_um / self.na


C1_OBJECTIVE = Objective(na=0.17, um_per_px=3.5)
"""C1, the top view: 3.5 um/px (SPEC 3). NA 0.17 gives a depth of field of +-20 um by `depth_of_field_um`
(9.7 um of diffraction + 10.3 um of pixel), the SPEC's +-20 um; the Airy radius is 2.0 um (0.6 px): the
lens resolves about what the pixels sample, as such a 1.4x telecentric zoom on a 4.8 um-pixel sensor does."""

SIDE_OBJECTIVE = Objective(na=0.155, um_per_px=2.5)
"""C2 and C3, the front and side views: 2.5 um/px (SPEC 3). NA 0.155 gives +-20 um depth of field by the
same formula (SPEC 3's figure for the cameras); the Airy radius is 2.2 um (0.9 px)."""


def _fine_psf(na: float, wavelength_um: float, pitch_um: float, n: int, dz_um: float) -> np.ndarray:
    """Intensity PSF (n, n) of one wavelength on a grid of ``pitch_um``, centred at index n // 2, sum 1."""
    f = np.fft.fftfreq(n, d=pitch_um)  # cycles/um
    f2 = f[None, :] ** 2 + f[:, None] ** 2
    inv_l2 = 1.0 / wavelength_um**2
    pupil = f2 <= (na / wavelength_um) ** 2
    phase = 2.0 * np.pi * dz_um * (np.sqrt(np.maximum(inv_l2 - f2, 0.0)) - 1.0 / wavelength_um)
    field = np.fft.ifft2(np.where(pupil, np.exp(1j * phase), 0.0))
    intensity = np.fft.fftshift(np.abs(field) ** 2)
    return intensity / intensity.sum()


@lru_cache(maxsize=512)
def _kernel(objective: Objective, dz_key: int) -> np.ndarray:
    dz_um = dz_key / 100.0
    sub = objective.subpx_um
    reach_um = objective.blur_radius_um(dz_um) + _AIRY_LOBES * 0.61 * max(objective.wavelengths_um) / objective.na
    h = max(1, math.ceil(reach_um / sub))  # kernel half width, subpx
    fine = sub / _FINE
    # The FFT grid must hold the PSF twice over (no wrap-around) and sample the defocus phase's slope.
    n = 1 << math.ceil(math.log2(max(64, 4.0 * (h + 1) * _FINE)))
    psf = np.zeros((n, n))
    for wavelength in objective.wavelengths_um:
        psf += _fine_psf(objective.na, wavelength, fine, n, dz_um)
    c, w = n // 2, _FINE * (2 * h + 1)
    lo = c - _FINE * h - (_FINE // 2)
    block = psf[lo:lo + w, lo:lo + w]
    # Integrate over each subpx (3x3 fine samples, the centre one on the subpx's centre).
    kernel = block.reshape(2 * h + 1, _FINE, 2 * h + 1, _FINE).sum(axis=(1, 3))
    out = (kernel / kernel.sum()).astype(np.float32)
    out.setflags(write=False)
    return out


def psf_kernel(objective: Objective, dz_um: float) -> np.ndarray:
    """The PSF of a surface ``dz_um`` from the focal plane on the subpx grid: a (2h+1, 2h+1) float32 kernel,
    centred, summing to 1, each value the PSF integrated over one subpx. Cached per 0.01 um of dz."""
    if not math.isfinite(dz_um) or abs(dz_um) > MAX_DEFOCUS_UM:
        raise ValueError(f"Expected a defocus within +-{MAX_DEFOCUS_UM} um, got {dz_um} um")
    return _kernel(objective, round(dz_um * 100.0))
