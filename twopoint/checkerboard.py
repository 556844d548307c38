"""A calibration checkerboard: its size and the board frame its corners are given in.

Used by the simulator (drawing it) and by the camera calibration (finding it): both must agree on
the board frame, so it is defined once, here.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from twopoint.autorally import AXLE_HEIGHT_M
from twopoint.errors import TwopointError


@dataclass(frozen=True)
class Board:
    """Inner corners ``cols`` x ``rows`` (OpenCV's pattern size) of squares ``square_m``."""

    cols: int
    rows: int
    square_m: float

    @classmethod
    def parse(cls, text: str, square_m: float) -> Board:
        """``<cols>x<rows>``; one-line errors (a square board's corner order is ambiguous)."""
        try:
            cols, rows = (int(v) for v in str(text).lower().split("x"))
        except ValueError:
            raise TwopointError(
                f"board={text!r}: expected <cols>x<rows> inner corners, e.g. 9x6"
            ) from None
        if cols < 3 or rows < 3 or cols == rows:
            raise TwopointError(f"board={text}: need >= 3 inner corners each way, and cols != rows")
        if not square_m > 0:
            raise TwopointError(f"square_m={square_m}: must be positive")
        return cls(cols, rows, float(square_m))

    def points(self) -> np.ndarray:
        """Inner corners (cols*rows, 3) float32 in the board frame: origin at the pattern's
        centre, x along a row (OpenCV's order, row by row), y down the columns, z into the board."""
        i, j = np.meshgrid(np.arange(self.cols), np.arange(self.rows))
        x = (i.ravel() - 0.5 * (self.cols - 1)) * self.square_m
        y = (j.ravel() - 0.5 * (self.rows - 1)) * self.square_m
        return np.c_[x, y, np.zeros(x.size)].astype(np.float32)

    def outline(self, margin_squares: float = 1.0) -> np.ndarray:
        """The printed board's corners (4, 3) in the board frame: the squares (cols + 1 by
        rows + 1) and a white margin of ``margin_squares`` all round."""
        hw = (0.5 * (self.cols + 1) + margin_squares) * self.square_m
        hh = (0.5 * (self.rows + 1) + margin_squares) * self.square_m
        return np.array([[-hw, -hh, 0.0], [hw, -hh, 0.0], [hw, hh, 0.0], [-hw, hh, 0.0]])


def on_ground(x_m: float, y_m: float, yaw_rad: float) -> np.ndarray:
    """base_T_board (4x4) of a board lying face up on the ground under base_link: its centre at
    (x, y) of base_link's point on the ground, its x axis (the long side) at ``yaw_rad`` from
    base_link's x, its z axis down into the ground."""
    c, s = math.cos(yaw_rad), math.sin(yaw_rad)
    T = np.eye(4)
    T[:3, :3] = np.array([[c, s, 0.0], [s, -c, 0.0], [0.0, 0.0, -1.0]])
    T[:3, 3] = [x_m, y_m, -AXLE_HEIGHT_M]
    return T
