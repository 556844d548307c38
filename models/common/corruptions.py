"""The standard image corruptions at five severities, as albumentations transforms (issue 20).

Seven corruptions of Hendrycks & Dietterich's ImageNet-C (ICLR 2019), each at severities 1..5 with
the fixed parameters of :data:`LADDER` (docs/robustness.md has the table and where each differs
from ImageNet-C's own code). The transforms are albumentations' (a maintained implementation, not
a hand-written one); albumentations is imported only when a corruption is first applied, so the
car side (``deploy``, ``control``) never loads it (an import-linter contract in pyproject.toml).

Input: a uint8 (H, W, 3) **RGB** frame, as both data modules hold their frames (the lane net's
cache and the detector's ``read_rgb`` both flip OpenCV's BGR). Brightness works in HSV and so needs
RGB; JPEG goes through OpenCV's encoder, which takes BGR, so the frame is flipped around it.

Deterministic: frame ``index`` of a corruption is drawn from a generator seeded by
(``seed``, the corruption, ``index``), set on the albumentations ``Compose`` before each frame
(``Compose.set_random_seed``), so a frame's pixels do not depend on the batch, the worker or the
order the frames are read in, and a frame gets the same draw at every severity.
"""

from __future__ import annotations

import difflib
from dataclasses import dataclass
from functools import lru_cache
from typing import Any

import numpy as np

from twopoint.errors import TwopointError

SEVERITIES = (1, 2, 3, 4, 5)

# Per corruption, the parameter of each severity 1..5 (docs/robustness.md: the ImageNet-C values
# and the mapping onto albumentations' arguments).
LADDER: dict[str, tuple[Any, ...]] = {
    # HSV value + c (fraction of 255): ImageNet-C's brightness, exactly (HueSaturationValue)
    "brightness": (0.1, 0.2, 0.3, 0.4, 0.5),
    # (x - mean) * c + mean: ImageNet-C's contrast (RandomBrightnessContrast: alpha c, beta (1-c) mean)
    "contrast": (0.4, 0.3, 0.2, 0.1, 0.05),
    # (disc radius px, alias blur sigma): ImageNet-C's defocus blur (albumentations' Defocus is its port)
    "defocus_blur": ((3, 0.1), (4, 0.5), (6, 0.5), (8, 0.5), (10, 0.5)),
    # line kernel length px: 2 sigma + 1 of ImageNet-C's Wand sigmas 3, 5, 8, 12, 15 (same spread)
    "motion_blur": (7, 11, 17, 25, 31),
    # std of additive per-pixel, per-channel noise, fraction of 255: ImageNet-C's
    "gaussian_noise": (0.08, 0.12, 0.18, 0.26, 0.38),
    # JPEG quality: ImageNet-C's
    "jpeg": (25, 18, 15, 10, 7),
    # RandomFog fog_coef (albumentations' own fog; ImageNet-C's plasma fog is not in albumentations)
    "fog": (0.3, 0.45, 0.6, 0.75, 0.9),
}
CORRUPTIONS = tuple(LADDER)
MOTION_ANGLE_DEG = (135.0, 225.0)  # ImageNet-C: -45..45 deg; the same lines for a centred kernel
FOG_ALPHA = 0.08  # RandomFog's default opacity of a fog particle


def check(names: list[str] | tuple[str, ...], severities: list[int] | tuple[int, ...]) -> None:
    """TwopointError (one line, naming the key) for an unknown corruption or severity."""
    for n in names:
        if n not in LADDER:
            close = difflib.get_close_matches(str(n), CORRUPTIONS, n=1)
            hint = f"; did you mean {close[0]}?" if close else ""
            raise TwopointError(
                f"corruptions: {n!r} is not a corruption (expected some of "
                f"{', '.join(CORRUPTIONS)}){hint}"
            )
    if names and not severities:
        raise TwopointError("severities: empty; expected some of 1, 2, 3, 4, 5")
    for s in severities:
        if isinstance(s, bool) or not isinstance(s, int) or s not in SEVERITIES:
            raise TwopointError(f"severities: {s!r} is not a severity (expected 1, 2, 3, 4 or 5)")


def parameters(name: str, severity: int) -> dict[str, Any]:
    """The albumentations transform and its arguments for ``name`` at ``severity``."""
    check([name], [severity])
    v = LADDER[name][severity - 1]
    if name == "brightness":
        shift = float(v) * 255.0
        return {
            "transform": "HueSaturationValue",
            "hue_shift_limit": (0, 0),
            "sat_shift_limit": (0, 0),
            "val_shift_limit": (shift, shift),
        }
    if name == "contrast":
        c = float(v)
        return {
            "transform": "RandomBrightnessContrast",
            "contrast_limit": (c - 1.0, c - 1.0),
            "brightness_limit": (1.0 - c, 1.0 - c),
            "brightness_by_max": False,
        }
    if name == "defocus_blur":
        r, a = v
        return {"transform": "Defocus", "radius": (r, r), "alias_blur": (a, a)}
    if name == "motion_blur":
        return {
            "transform": "MotionBlur",
            "blur_limit": (v, v),
            "angle_range": MOTION_ANGLE_DEG,
            "direction_range": (0.0, 0.0),
            "allow_shifted": False,
        }
    if name == "gaussian_noise":
        return {
            "transform": "GaussNoise",
            "std_range": (float(v), float(v)),
            "mean_range": (0.0, 0.0),
            "per_channel": True,
        }
    if name == "jpeg":
        return {
            "transform": "ImageCompression",
            "compression_type": "jpeg",
            "quality_range": (v, v),
        }
    return {
        "transform": "RandomFog",
        "fog_coef_range": (float(v), float(v)),
        "alpha_coef": FOG_ALPHA,
    }


@lru_cache(maxsize=64)
def _compose(name: str, severity: int) -> Any:
    """The albumentations ``Compose`` of one corruption (built once per process)."""
    import albumentations as A

    kw = dict(parameters(name, severity))
    cls = getattr(A, kw.pop("transform"))
    return A.Compose([cls(p=1.0, **kw)], seed=0)


@dataclass(frozen=True)
class Corruption:
    """``name`` at ``severity``; ``corruption(frame, index)`` -> the corrupted frame (module
    docstring: RGB uint8 in and out, seeded per frame). Picklable (DataLoader workers)."""

    name: str
    severity: int
    seed: int = 0

    def __post_init__(self) -> None:
        check([self.name], [self.severity])

    @property
    def key(self) -> str:
        return f"{self.name}/{self.severity}"

    def frame_seed(self, index: int) -> int:
        """The seed of frame ``index``: from (seed, corruption, index), not the severity, so a
        frame gets the same draw (noise pattern, blur angle, fog particles) at every severity and
        only the strength grows."""
        ss = np.random.SeedSequence([self.seed, CORRUPTIONS.index(self.name), int(index)])
        return int(ss.generate_state(1)[0])

    def __call__(self, rgb: np.ndarray, index: int = 0) -> np.ndarray:
        if rgb.dtype != np.uint8 or rgb.ndim != 3 or rgb.shape[2] != 3:
            raise TwopointError(
                f"a corruption takes uint8 (H, W, 3) RGB, not {rgb.dtype} {rgb.shape}"
            )
        t = _compose(self.name, self.severity)
        t.set_random_seed(self.frame_seed(index))
        if self.name == "jpeg":  # OpenCV's encoder reads BGR: its luma and chroma are then right
            bgr = np.ascontiguousarray(rgb[..., ::-1])
            return np.ascontiguousarray(t(image=bgr)["image"][..., ::-1])
        return np.ascontiguousarray(t(image=np.ascontiguousarray(rgb))["image"])


def mean_abs_change(rgb: np.ndarray, corruption: Corruption, index: int = 0) -> float:
    """Mean |corrupted - clean| over every pixel and channel, in grey levels (0-255)."""
    out = corruption(rgb, index)
    return float(np.abs(out.astype(np.int16) - rgb.astype(np.int16)).mean())
