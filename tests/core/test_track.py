"""Track geometry: construction, CSV round trip, queries, and rejection of bad tracks."""

from pathlib import Path

import numpy as np
import pytest

from twopoint.errors import TwopointError
from twopoint.sim.tracks import load_track, paper_oval
from twopoint.track import Track


def _circle(r: float = 10.0, n: int = 200, cw: bool = False) -> np.ndarray:
    t = np.linspace(0, 2 * np.pi, n, endpoint=False)
    if cw:
        t = -t
    return np.c_[r * np.cos(t), r * np.sin(t)]


def test_paper_oval_dimensions() -> None:
    tr = paper_oval()
    left, right = tr.boundaries()
    outer = right.max(axis=0) - right.min(axis=0)
    assert outer.max() == pytest.approx(30.0, abs=0.02)  # max outer diameter
    assert np.allclose(tr.width_m, 3.0)
    assert tr.spacing_m == pytest.approx(0.05, rel=0.01)
    # every centerline point projects onto itself with zero offset
    pr = tr.project(tr.xy_m[::37])
    assert np.abs(pr.lateral_m).max() < 1e-9


def test_circle_queries_are_exact() -> None:
    tr = Track(_circle(10.0), 3.0, name="circle")
    assert tr.length_m == pytest.approx(2 * np.pi * 10.0, rel=1e-4)
    pts = np.array([[9.0, 0.0], [0.0, 11.2], [-10.0, 0.0], [0.0, -8.4]])
    pr = tr.project(pts)
    np.testing.assert_allclose(pr.lateral_m, [1.0, -1.2, 0.0, 1.6], atol=1e-3)  # left = inside
    assert list(tr.inside(pts)) == [True, True, True, False]
    np.testing.assert_allclose(tr.curvature(tr.s_m[::50]), 0.1, rtol=1e-3)
    # heading at (10, 0) points north for a CCW circle
    assert tr.heading(0.0) == pytest.approx(np.pi / 2, abs=1e-3)
    p = tr.offset_point(0.0, 1.0)
    np.testing.assert_allclose(p, [9.0, 0.0], atol=1e-3)


def test_clockwise_input_is_made_ccw() -> None:
    tr = Track(_circle(10.0, cw=True), 3.0)
    assert tr.lateral_offset(np.array([[9.0, 0.0]]))[0] == pytest.approx(1.0, abs=1e-3)


def test_csv_round_trip(tmp_path: Path) -> None:
    tr = paper_oval()
    path = tmp_path / "oval.csv"
    tr.to_csv(path)
    back = load_track(str(path))
    assert back.length_m == pytest.approx(tr.length_m, rel=1e-4)
    assert np.abs(tr.project(back.xy_m).lateral_m).max() < 1e-3


def _write(tmp_path: Path, text: str) -> str:
    p = tmp_path / "t.csv"
    p.write_text(text)
    return str(p)


@pytest.mark.parametrize(
    ("text", "needle"),
    [
        ("x,y\n0,0\n", "header"),
        ("x_m,y_m\n0,0\n1,a\n", "not a number"),
        ("x_m,y_m\n0,0\n1,0\n", "degenerate"),
        ("x_m,y_m\n" + "".join(f"{x},{0.01 * x * x}\n" for x in range(0, 30)), "open"),
        ("x_m,y_m\n0,0\n4,4\n4,0\n0,4\n", "self-intersecting"),
        ("x_m,y_m,width_m\n0,0,3\n4,0,3\n4,4,-1\n0,4,3\n", "width_m"),
    ],
)
def test_bad_track_csv_is_rejected(tmp_path: Path, text: str, needle: str) -> None:
    with pytest.raises(TwopointError, match=needle):
        Track.from_csv(_write(tmp_path, text))


def test_missing_csv_and_unknown_name(tmp_path: Path) -> None:
    with pytest.raises(TwopointError, match="not found"):
        load_track(str(tmp_path / "nope.csv"))
    with pytest.raises(TwopointError, match="built-in"):
        load_track("monza")
