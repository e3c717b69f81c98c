"""The camera's sensor: pixel integration of the optical image, photon shot noise, read noise, gain,
saturation and 8-bit quantisation.

Levels: the optical image arrives as the mean grey level each point would give without noise (the scene's
radiance times the exposure, in 8-bit levels, 255 = the full well). The sensor turns levels into
electrons (`full_well_e` / 255 e- per level), draws the photoelectrons as Poisson, adds Gaussian read noise,
clips at the full well, and converts back with the ADC's gain onto 0..255 with a black level, rounding
to integers and saturating at 0 and 255.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np


@dataclass(frozen=True)
class Sensor:
    """A global-shutter CMOS sensor read out in 8 bits.

    full_well_e: electrons of a full pixel, mapped to level 255 (gain 1). read_noise_e: rms read noise,
    electrons. prnu: rms photo-response non-uniformity (fixed per pixel, share of the signal).
    black_level: the ADC's offset, levels (what a dark pixel reads, before noise).
    """

    full_well_e: float = 10000.0
    read_noise_e: float = 9.0
    prnu: float = 0.01
    black_level: float = 0.0

    def __post_init__(self) -> None:
        if self.full_well_e <= 0.0 or self.read_noise_e < 0.0 or not 0.0 <= self.prnu < 0.5:
            raise ValueError("Expected full_well_e > 0, read_noise_e >= 0 and 0 <= prnu < 0.5")

    @property
    def e_per_level(self) -> float:
        """Electrons per 8-bit level."""
        return self.full_well_e / 255.0

    def noise_sigma_levels(self, level: float) -> float:
        """The rms temporal noise at a mean ``level`` (shot, read, quantisation), levels: what the frames show."""
        e = max(level, 0.0) * self.e_per_level
        return float(np.sqrt((e + self.read_noise_e**2) / self.e_per_level**2 + 1.0 / 12.0))


SENSOR = Sensor()
"""Datasheet figures of a 1280 x 1024, 4.8 um-pixel global-shutter CMOS of machine-vision cameras (the
SPEC's 1280 x 1024 8-bit cameras): a full well of ~10,000 e-, a read noise of ~9 e-, a PRNU of ~1 %.
At A's level 200 the shot noise is then ~2.3 levels, at B's top (90) ~1.5 levels."""


def integrate_pixels(subpx: np.ndarray, supersample: int) -> np.ndarray:
    """Box-average each ``supersample`` x ``supersample`` block of the supersampled image: what a pixel
    with a 100 % fill factor (microlenses) collects. Returns float32 (rows / s, cols / s)."""
    rows, cols = subpx.shape
    if rows % supersample or cols % supersample:
        raise ValueError(f"Expected a shape divisible by {supersample}, got {subpx.shape}")
    if supersample == 1:
        return subpx.astype(np.float32)
    # INTER_AREA at an integer factor is the exact block mean (and ~10x faster than a reshape-mean).
    return cv2.resize(subpx.astype(np.float32), (cols // supersample, rows // supersample),
                      interpolation=cv2.INTER_AREA)


def expose(levels: np.ndarray, rng: np.random.Generator, sensor: Sensor = SENSOR,
           prnu_map: np.ndarray | None = None) -> np.ndarray:
    """The uint8 frame the sensor reads from the noise-free per-pixel ``levels`` (0..255 = 0..full well).

    ``prnu_map`` is the pixels' fixed gain pattern (1 + prnu * N(0, 1), drawn once per camera); None draws
    one from ``rng`` (a fresh camera per frame, which the statistics cannot tell apart).
    """
    e_mean = np.clip(levels.astype(np.float64), 0.0, None) * sensor.e_per_level
    if sensor.prnu > 0.0:
        if prnu_map is None:
            prnu_map = 1.0 + sensor.prnu * rng.standard_normal(levels.shape)
        e_mean = e_mean * prnu_map
    electrons = rng.poisson(e_mean).astype(np.float64)
    if sensor.read_noise_e > 0.0:
        electrons += sensor.read_noise_e * rng.standard_normal(levels.shape)
    electrons = np.minimum(electrons, sensor.full_well_e)  # a full pixel holds no more
    out = np.rint(electrons / sensor.e_per_level + sensor.black_level)
    return np.clip(out, 0, 255).astype(np.uint8)
