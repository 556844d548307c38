"""Scene lighting of one simulated run: exposure, colour temperature, sky, sun direction.

A :class:`Lighting` is fixed for a run and baked into the renderer's textures when the renderer is
built, so it costs nothing per frame. :meth:`Lighting.random` draws a different look per run (bright
or dull, warm or cool, clear or overcast) so that models trained on the frames see varied light.
Colours are BGR in [0, 255] (OpenCV order); directions are in the world ENU frame.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

NOMINAL_TEMPERATURE_K = 6500.0


def tint_from_temperature(temperature_k: float) -> tuple[float, float, float]:
    """Per-channel (B, G, R) gain of white light at ``temperature_k`` relative to 6500 K.

    A smooth approximation of the blackbody white point in the visible band: warmer light (lower K)
    raises red and lowers blue; the green gain is kept at 1 so overall brightness stays with ``gain``.
    """
    ratio = NOMINAL_TEMPERATURE_K / float(temperature_k)
    red = ratio**0.3
    blue = ratio**-0.4
    return (float(blue), 1.0, float(red))


@dataclass(frozen=True)
class Lighting:
    """Light of one run (shadow-free).

    gain: overall exposure multiplier of every rendered colour (1 = nominal sensor exposure).
    temperature_k: colour temperature of the illuminant; ``tint_bgr`` is derived from it.
    sky_zenith_bgr, sky_horizon_bgr: sky colours at the top of the sky and at the horizon.
    cloud_cover: fraction of the sky covered by clouds, 0 (clear) .. 1 (overcast).
    sun_azimuth_rad: sun direction, ENU, counter-clockwise from east.
    sun_elevation_rad: sun height above the horizon.
    ambient: share of light that is diffuse (sky); the rest is direct sun (shades the car's faces).
    """

    gain: float = 1.0
    temperature_k: float = NOMINAL_TEMPERATURE_K
    sky_zenith_bgr: tuple[float, float, float] = (205.0, 145.0, 95.0)
    sky_horizon_bgr: tuple[float, float, float] = (235.0, 215.0, 200.0)
    cloud_cover: float = 0.3
    sun_azimuth_rad: float = 2.4
    sun_elevation_rad: float = 0.9
    ambient: float = 0.45

    @property
    def tint_bgr(self) -> tuple[float, float, float]:
        """Per-channel gain of the illuminant colour (B, G, R)."""
        return tint_from_temperature(self.temperature_k)

    @property
    def channel_gain(self) -> np.ndarray:
        """Total per-channel (B, G, R) gain: exposure times illuminant tint, shape (3,)."""
        return self.gain * np.asarray(self.tint_bgr, dtype=np.float32)

    @property
    def sun_direction_world(self) -> np.ndarray:
        """Unit vector from the scene towards the sun, world ENU, shape (3,)."""
        ce = np.cos(self.sun_elevation_rad)
        return np.array(
            [
                ce * np.cos(self.sun_azimuth_rad),
                ce * np.sin(self.sun_azimuth_rad),
                np.sin(self.sun_elevation_rad),
            ]
        )

    @classmethod
    def random(cls, rng: np.random.Generator) -> Lighting:
        """A random plausible daylight look: exposure 0.7-1.25, 4500-8000 K, clear to overcast."""
        cloud = float(rng.uniform(0.0, 0.9))
        clear_zenith = np.array([210.0, 150.0, 90.0]) + rng.normal(0.0, 10.0, 3)
        grey = float(rng.uniform(170.0, 215.0))
        zenith = (1.0 - cloud) * clear_zenith + cloud * np.array([grey, grey, grey - 5.0])
        horizon = np.array([240.0, 222.0, 205.0]) + rng.normal(0.0, 6.0, 3)
        return cls(
            gain=float(rng.uniform(0.7, 1.25)),
            temperature_k=float(rng.uniform(4500.0, 8000.0)),
            sky_zenith_bgr=tuple(float(c) for c in np.clip(zenith, 0.0, 255.0)),
            sky_horizon_bgr=tuple(float(c) for c in np.clip(horizon, 0.0, 255.0)),
            cloud_cover=cloud,
            sun_azimuth_rad=float(rng.uniform(0.0, 2.0 * np.pi)),
            sun_elevation_rad=float(np.deg2rad(rng.uniform(20.0, 70.0))),
            ambient=float(0.35 + 0.5 * cloud),
        )
