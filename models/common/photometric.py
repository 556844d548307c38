"""Photometric training augmentation against camera corruptions (issue 20; docs/robustness.md).

:class:`Photometric` draws, per training frame, a brightness factor, a contrast factor, Gaussian
noise and a JPEG re-encoding, each applied with probability ``p``, through
``torchvision.transforms.v2.functional`` (``adjust_brightness``, ``adjust_contrast``, ``jpeg``;
the noise is drawn from the frame's own generator, which ``gaussian_noise`` does not take) on the
uint8 (3, H, W) RGB frame, in a camera's order: exposure, sensor noise, compression. Its ranges cover severity 3 of
the evaluation's ladder (``twopoint.models.common.corruptions``) and beyond; the evaluation's
transforms are albumentations', so the net is not scored with the very code it trained on.

Seeded per frame and draw: frame ``index``'s n-th draw comes from a generator seeded by
(``seed``, ``index``, n), so the same command gives the same images whatever the batch order
(as the detector's augmentation, ``twopoint.models.yolov2.data``).
"""

from __future__ import annotations

import zlib
from dataclasses import dataclass, field
from typing import Any

import torch
from torchvision.transforms.v2 import functional as TF

from twopoint.errors import TwopointError


@dataclass
class Photometric:
    """Per-frame photometric jitter (module docstring). Factors multiply the frame (brightness)
    or its distance from its mean grey (contrast); ``noise_std_max`` is a fraction of 255."""

    p: float = 0.5
    brightness: tuple[float, float] = (0.6, 2.0)
    contrast: tuple[float, float] = (0.1, 1.5)
    noise_std_max: float = 0.25
    jpeg_quality: tuple[int, int] = (10, 95)
    seed: int = 0
    _draws: dict[int, int] = field(default_factory=dict, repr=False)

    def __post_init__(self) -> None:
        self.brightness = (float(self.brightness[0]), float(self.brightness[1]))
        self.contrast = (float(self.contrast[0]), float(self.contrast[1]))
        self.jpeg_quality = (int(self.jpeg_quality[0]), int(self.jpeg_quality[1]))
        if not 0.0 <= self.p <= 1.0:
            raise TwopointError(f"data.photometric_p={self.p}: a probability in [0, 1]")
        for name, (lo, hi) in (("brightness", self.brightness), ("contrast", self.contrast)):
            if not 0.0 <= lo <= hi:
                raise TwopointError(f"data.photometric_{name}=[{lo}, {hi}]: need 0 <= lo <= hi")
        q_lo, q_hi = self.jpeg_quality
        if not 1 <= q_lo <= q_hi <= 100:
            raise TwopointError(f"data.photometric_jpeg_quality=[{q_lo}, {q_hi}]: need 1..100")
        if self.noise_std_max < 0:
            raise TwopointError(f"data.photometric_noise_std_max={self.noise_std_max}: >= 0")

    def _generator(self, index: int) -> torch.Generator:
        n = self._draws.get(index, 0)
        self._draws[index] = n + 1
        return torch.Generator().manual_seed(zlib.crc32(f"{self.seed}:{index}:{n}".encode()))

    def __call__(self, rgb: torch.Tensor, index: int) -> torch.Tensor:
        """uint8 (3, H, W) RGB in, uint8 (3, H, W) RGB out."""
        g = self._generator(index)
        u = torch.rand(8, generator=g).tolist()  # 4 coin flips, 4 amounts: a fixed stream
        x = rgb
        if u[0] < self.p:
            x = TF.adjust_brightness(x, _lerp(self.brightness, u[4]))
        if u[1] < self.p:
            x = TF.adjust_contrast(x, _lerp(self.contrast, u[5]))
        if u[2] < self.p and self.noise_std_max > 0:
            f = TF.to_dtype(x, torch.float32, scale=True)
            f = f + torch.randn(f.shape, generator=g) * (self.noise_std_max * u[6])
            x = TF.to_dtype(f.clamp_(0.0, 1.0), torch.uint8, scale=True)
        if u[3] < self.p:
            q = round(_lerp((float(self.jpeg_quality[0]), float(self.jpeg_quality[1])), u[7]))
            x = TF.jpeg(x.contiguous(), q)
        return x


def _lerp(lo_hi: tuple[float, float], u: float) -> float:
    return lo_hi[0] + (lo_hi[1] - lo_hi[0]) * u


def from_config(node: Any, seed: int) -> Photometric | None:
    """A data config's ``photometric`` node (``enabled`` and :class:`Photometric`'s fields) ->
    a :class:`Photometric`, or None when absent or ``enabled`` is false."""
    args = dict(node or {})
    if not args.pop("enabled", False):
        return None
    try:
        return Photometric(seed=seed, **args)
    except TypeError as exc:
        raise TwopointError(f"data.photometric: {exc}") from None
