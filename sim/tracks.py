"""The simulator's built-in tracks (``paper_oval``, ``tight_peanut``) and ``load_track``.

The geometry itself is :class:`twopoint.track.Track`; a surveyed track is a CSV read with
``Track.from_csv``. Only the simulator and the experiment harness know these shapes: the car-side
stack gets its centerline from a survey.
"""

from __future__ import annotations

import numpy as np

from twopoint.errors import TwopointError
from twopoint.track import Track


def paper_oval(width_m: float = 3.0, outer_diameter_m: float = 30.0, aspect: float = 0.65) -> Track:
    """The paper's track: an ellipse, uniform ``width_m`` surface, max outer diameter 30 m.

    Centerline semi-axes: a = outer_diameter/2 - width/2 (13.5 m), b = aspect * outer/2 - width/2.
    """
    a = outer_diameter_m / 2.0 - width_m / 2.0
    b = aspect * outer_diameter_m / 2.0 - width_m / 2.0
    t = np.linspace(0.0, 2.0 * np.pi, 720, endpoint=False)
    return Track(np.c_[a * np.cos(t), b * np.sin(t)], width_m, name="paper_oval")


def tight_peanut(width_m: float = 3.0) -> Track:
    """A second test track with tighter curves: a peanut with a waist (both turn directions).

    Polar curve r(t) = R (1 + e cos 2t), R = 6.5 m, e = 0.40, stretched 1.2x in x: 53 m long,
    21.8 x 9.3 m; minimum radius of curvature 3.5 m in the left turns (the lobes) and 3.4 m in the
    right turn of the waist (paper_oval: 5.0 m), still within a 1/5 car's reach at 4 m/s on dirt.
    """
    t = np.linspace(0.0, 2.0 * np.pi, 720, endpoint=False)
    r = 6.5 * (1.0 + 0.40 * np.cos(2.0 * t))
    return Track(np.c_[1.2 * r * np.cos(t), r * np.sin(t)], width_m, name="tight_peanut")


BUILTIN_TRACKS = {"paper_oval": paper_oval, "tight_peanut": tight_peanut}


def load_track(spec: str) -> Track:
    """A built-in track by name (``paper_oval``, ``tight_peanut``) or a CSV path."""
    if spec in BUILTIN_TRACKS:
        return BUILTIN_TRACKS[spec]()
    if not spec.lower().endswith(".csv"):
        raise TwopointError(
            f"track={spec}: not a built-in track ({', '.join(BUILTIN_TRACKS)}) nor a .csv path"
        )
    return Track.from_csv(spec)
