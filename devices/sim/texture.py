"""A rough face's reflectance texture as the top view C1 sees it: fixed to its part, blurred by defocus.

Model: the face's reflectance is 1 + f, with f a stationary Gaussian random field of rms `contrast` whose
autocorrelation falls as exp(-r^2 / L^2) (L = the correlation length, um: where it falls to 1/e). Such an f
is white noise filtered by a Gaussian of sigma L / 2. The camera sees it through its pixel (a box: variance
1/12 px^2) and the face's defocus blur (sigma s px), so the frame shows the SAME white noise filtered by
S = sqrt((L/2)^2 + 1/12 + s^2) px, scaled so that the unblurred face has rms `contrast`: in focus fine,
out of focus smoother and fainter (rms about contrast * (L/2) / S): the same surface at every focus.

The white noise is drawn once per trial, as its spectrum on a periodic tile of TILE_PX x TILE_PX px at C1's
pixel scale (3.6 mm at 3.5 um/px: larger than A's ring and B's counterbore, so neither shows a repeat; B's
top, 8 mm across, repeats every 3.6 mm). The finest level (the face in focus) is that spectrum times the
Gaussian's transfer function, transformed back; the levels near focus are it blurred further (a Gaussian
after a Gaussian); those further out are transformed back on the coarsest grid the blur allows and
interpolated up to full resolution. S is quantised to a quarter octave up to S = 4 px (the texture's rms
and correlation within +-9 % of the exact blur), to half an octave beyond (+-19 %, where the texture's rms
is under 2 %); a level is computed when first seen, KEPT_LEVELS of them kept.

Placement: the tile is anchored at the part's centre as projected into the frame, rounded to the pixel:
the texture moves with its part to within half a pixel (1.75 um, under the 10 um correlation length); the
parts' tilts (<= 2 deg) would foreshorten it by < 0.1 % and are not modelled.
"""

from __future__ import annotations

import math
from collections import OrderedDict

import cv2
import numpy as np

TILE_PX = 1024
LEVELS_PER_OCTAVE = 4
COARSE_FROM_OCTAVES = 2.0  # from S = 4 px on, levels are half an octave apart
MIN_SAMPLES_PER_SIGMA = 1.5  # a level is computed on a grid coarser by d while S / d stays above this
KEPT_LEVELS = 12  # full-resolution blur levels kept per part (4 MB each)
_PAD = 2  # wrap-padding (coarse samples) before interpolating up, so that the tile stays periodic


def texture_sigma_px(correlation_um: float, um_per_px: float) -> float:
    """Sigma (px) of the Gaussian that filters white noise into a field of correlation length L (1/e)."""
    return correlation_um / 2.0 / um_per_px


class SurfaceTexture:
    """One part's texture: `tile(blur_sigma_px)` is its (TILE_PX, TILE_PX) float32 reflectance 1 + f.

    Args:
        rng: this part's own stream (the spectrum is drawn from it at the first frame that needs it).
        contrast: rms of f on the face itself (share).
        correlation_um: L, the correlation length (um).
        um_per_px: C1's pixel scale.
    """

    def __init__(self, rng: np.random.Generator, contrast: float, correlation_um: float, um_per_px: float) -> None:
        self._rng, self.contrast = rng, contrast
        self._sigma_px = texture_sigma_px(correlation_um, um_per_px)
        self._spectrum: np.ndarray | None = None
        self._base: np.ndarray | None = None  # the finest level, from which the other fine ones are blurred
        self._levels: OrderedDict[int, np.ndarray] = OrderedDict()

    def level(self, blur_sigma_px: float) -> int:
        """The quantised blur level of a face seen with defocus `blur_sigma_px`."""
        octaves = math.log2(math.sqrt(self._sigma_px**2 + 1.0 / 12.0 + blur_sigma_px**2))
        if octaves < COARSE_FROM_OCTAVES:
            return round(LEVELS_PER_OCTAVE * octaves)
        # Far out of focus (the texture's rms under ~2 %): every other level, S within +-19 %.
        return 2 * round(LEVELS_PER_OCTAVE * octaves / 2)

    def rms(self, blur_sigma_px: float) -> float:
        """The texture's rms (share) as seen with defocus `blur_sigma_px`, at its quantised level."""
        return self.contrast * self._sigma_px / 2.0 ** (self.level(blur_sigma_px) / LEVELS_PER_OCTAVE)

    def tile(self, blur_sigma_px: float) -> np.ndarray:
        """The reflectance tile (read-only) as seen with defocus `blur_sigma_px` (px)."""
        q = self.level(blur_sigma_px)
        tile = self._levels.get(q)
        if tile is None:
            tile = self._make(q)
            self._levels[q] = tile
            if len(self._levels) > KEPT_LEVELS:
                self._levels.popitem(last=False)
        else:
            self._levels.move_to_end(q)
        return tile

    def _white_spectrum(self) -> np.ndarray:
        """rfft2 of unit white noise on the tile, drawn directly in the Fourier domain (complex normals)."""
        if self._spectrum is None:
            n = TILE_PX
            # Real and imaginary parts drawn side by side, read as complex64 (no temporaries).
            parts = self._rng.standard_normal((n, n // 2 + 1, 2), dtype=np.float32)
            parts *= np.float32(n / math.sqrt(2.0))  # E|W|^2 = n^2: irfft2 (it divides by n^2) gives unit variance
            self._spectrum = parts.view(np.complex64)[..., 0]
        return self._spectrum

    def _decimation(self, total_sigma_px: float) -> int:
        d = 1
        while total_sigma_px / (2 * d) >= MIN_SAMPLES_PER_SIGMA and TILE_PX // (2 * d) >= 32:
            d *= 2
        return d

    def _make(self, q: int) -> np.ndarray:
        total = 2.0 ** (q / LEVELS_PER_OCTAVE)
        if self._decimation(total) > 1:
            tile = self._filtered(total)
        else:
            # Fine levels: the finest one (the face in focus) blurred further, cheaper than a full-size
            # transform; a Gaussian after a Gaussian is the Gaussian of the summed variances.
            base_q = self.level(0.0)
            if self._base is None:
                self._base = self._filtered(2.0 ** (base_q / LEVELS_PER_OCTAVE))
            extra = math.sqrt(max(0.0, total**2 - 4.0 ** (base_q / LEVELS_PER_OCTAVE)))
            tile = self._base if extra < 0.05 else _wrap_blur(self._base, extra)
        tile.setflags(write=False)
        return tile

    def _filtered(self, total_sigma_px: float) -> np.ndarray:
        """1 + f at blur `total_sigma_px`: the spectrum times the Gaussian's transfer, on the coarsest grid it
        allows, interpolated up to the full tile."""
        n = TILE_PX
        d = self._decimation(total_sigma_px)
        m = n // d
        w = self._white_spectrum()
        block = w if m == n else np.concatenate([w[: m // 2, : m // 2 + 1], w[n - m // 2 :, : m // 2 + 1]], axis=0)
        ky = np.fft.fftfreq(m) / d  # cycles per full-resolution px
        kx = np.fft.rfftfreq(m) / d
        # The transfer function and the phase are separable in ky and kx. The coarse sample j stands for
        # full-resolution px j*d + (d-1)/2 (where cv2.resize puts it): a shift by that half-cell.
        shift = (d - 1) / 2.0
        # White noise filtered by a unit-sum Gaussian of sigma sg has variance 1 / (4 pi sg^2): scale the
        # unblurred face (sg = sigma of the texture) to rms `contrast`; m^2 / n^2 for the smaller transform.
        gain = self.contrast * 2.0 * math.sqrt(math.pi) * self._sigma_px * (m * m) / (n * n)
        a = -2.0 * math.pi**2 * total_sigma_px**2
        gy = (np.exp(a * ky**2 + 2j * math.pi * shift * ky) * gain).astype(np.complex64)
        gx = np.exp(a * kx**2 + 2j * math.pi * shift * kx).astype(np.complex64)
        field: np.ndarray = np.fft.irfft2(block * gy[:, None] * gx[None, :], s=(m, m)).astype(np.float32, copy=False)
        field += np.float32(1.0)  # the reflectance 1 + f (interpolation and blur keep the constant)
        if d > 1:
            padded = cv2.copyMakeBorder(field, _PAD, _PAD, _PAD, _PAD, cv2.BORDER_WRAP)
            size = (m + 2 * _PAD) * d
            field = cv2.resize(padded, (size, size), interpolation=cv2.INTER_CUBIC)[
                _PAD * d : _PAD * d + n, _PAD * d : _PAD * d + n]
        return field


def _wrap_blur(field: np.ndarray, sigma_px: float) -> np.ndarray:
    """A periodic field blurred by a Gaussian of `sigma_px`, periodic still (wrap-padded, then cropped)."""
    pad = math.ceil(3.0 * sigma_px)  # the kernel to 3 sigma: 0.3 % of its weight left out
    padded = cv2.copyMakeBorder(field, pad, pad, pad, pad, cv2.BORDER_WRAP)
    blurred = cv2.GaussianBlur(padded, (2 * pad + 1, 2 * pad + 1), sigma_px, borderType=cv2.BORDER_REFLECT)
    out: np.ndarray = blurred[pad:-pad, pad:-pad]
    return out


class PlacedTexture:
    """A texture tile placed in a frame: the reflectance at frame pixel (u, v) is
    tile[(v - v0 + n/2) mod n, (u - u0 + n/2) mod n], (u0, v0) the part's anchor in the frame rounded to the
    pixel. The tile's centre sits on the part's, so a face within n/2 of it (A's ring, B's counterbore) is
    read as views; a larger one (B's top) in the rectangles the tile's period cuts it into."""

    def __init__(self, tile: np.ndarray, anchor_px: tuple[float, float]) -> None:
        self._tile = tile
        n_r, n_c = tile.shape
        self._r0 = (n_r // 2 - round(anchor_px[1])) % n_r  # tile row of frame row 0
        self._c0 = (n_c // 2 - round(anchor_px[0])) % n_c

    def _pieces(self, r0: int, r1: int, c0: int, c1: int) -> list[tuple[int, int, int, int, np.ndarray]]:
        """(r0, r1, c0, c1, view) rectangles covering frame rows [r0, r1) x columns [c0, c1), none wrapping."""
        n_r, n_c = self._tile.shape
        out = []
        v = r0
        while v < r1:
            r = (v + self._r0) % n_r
            h = min(n_r - r, r1 - v)
            u = c0
            while u < c1:
                c = (u + self._c0) % n_c
                w = min(n_c - c, c1 - u)
                out.append((v, v + h, u, u + w, self._tile[r : r + h, c : c + w]))
                u += w
            v += h
        return out

    def block(self, r0: int, r1: int, c0: int, c1: int) -> np.ndarray:
        """The reflectance over frame rows [r0, r1) and columns [c0, c1) (a view unless it wraps; do not
        write)."""
        pieces = self._pieces(r0, r1, c0, c1)
        if len(pieces) == 1:
            return pieces[0][4]
        out = np.empty((r1 - r0, c1 - c0), dtype=self._tile.dtype)
        for a, b, lo, hi, view in pieces:
            out[a - r0 : b - r0, lo - c0 : hi - c0] = view
        return out

    def fill(self, img: np.ndarray, r0: int, r1: int, c0: int, c1: int, level: np.float32) -> None:
        """img[r0:r1, c0:c1] = level * the reflectance there (no copy of the tile, even where it wraps)."""
        for a, b, lo, hi, view in self._pieces(r0, r1, c0, c1):
            cv2.multiply(view, float(level), dst=img[a:b, lo:hi])  # in place; as fast as a plain fill
