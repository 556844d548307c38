"""Issue 20's corruption robustness: the ladder of corruptions (albumentations), the photometric
training jitter, and ``twopoint eval corruptions=[...]`` on tiny trained checkpoints."""

from __future__ import annotations

import json
from pathlib import Path

import cv2
import numpy as np
import pytest
import torch
from cli_helpers import error_line, twopoint
from eval_helpers import composed, scored, trained_ckpt

from twopoint.errors import TwopointError
from twopoint.models.common.corruptions import CORRUPTIONS, SEVERITIES, Corruption, check
from twopoint.models.common.photometric import Photometric
from twopoint.models.lanecost.data import LaneCostDataModule

pytestmark = pytest.mark.usefixtures("one_torch_thread")


@pytest.fixture(scope="module")
def frame() -> np.ndarray:
    """A simulator frame at the lane net's 160x128 (paper_oval, a leading car), as uint8 RGB."""
    from twopoint.autorally import AXLE_HEIGHT_M
    from twopoint.camera import CameraModel
    from twopoint.sim.lighting import Lighting
    from twopoint.sim.render import CameraRenderer
    from twopoint.sim.tracks import load_track

    def pose(x: float, y: float, yaw: float) -> np.ndarray:
        T = np.eye(4)
        T[:2, :2] = [[np.cos(yaw), -np.sin(yaw)], [np.sin(yaw), np.cos(yaw)]]
        T[:3, 3] = (x, y, AXLE_HEIGHT_M)
        return T

    track = load_track("paper_oval")
    r = CameraRenderer(track, CameraModel.autorally(160, 128), Lighting(), seed=1, texture_ppm=20.0)
    s = 10.0
    p, q = track.position(s), track.position(s + 2.5)
    ego = pose(p[0], p[1], float(track.heading(s)))
    lead = pose(q[0], q[1], float(track.heading(s + 2.5)))
    bgr = r.render(ego, [lead], np.random.default_rng(0))
    return np.ascontiguousarray(bgr[..., ::-1])


def mad(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.abs(a.astype(np.int16) - b.astype(np.int16)).mean())


@pytest.mark.parametrize("name", CORRUPTIONS)
def test_each_corruption_changes_the_frame_more_with_severity(frame: np.ndarray, name: str) -> None:
    changes = [mad(Corruption(name, s)(frame, 3), frame) for s in SEVERITIES]
    assert changes[0] > 0.5, changes
    assert all(b > a for a, b in zip(changes, changes[1:], strict=False)), changes
    out = Corruption(name, 5)(frame, 3)
    assert out.dtype == np.uint8 and out.shape == frame.shape


@pytest.mark.parametrize("name", CORRUPTIONS)
def test_same_seed_same_pixels(frame: np.ndarray, name: str) -> None:
    a = Corruption(name, 3, seed=7)(frame, 11)
    np.testing.assert_array_equal(a, Corruption(name, 3, seed=7)(frame, 11))
    np.testing.assert_array_equal(a, Corruption(name, 3, seed=7)(frame.copy(), 11))
    if name in ("gaussian_noise", "motion_blur", "fog"):  # the random ones
        assert mad(a, Corruption(name, 3, seed=8)(frame, 11)) > 0.1
        assert mad(a, Corruption(name, 3, seed=7)(frame, 12)) > 0.1


def test_colour_order_is_rgb(frame: np.ndarray) -> None:
    """Brightness works in HSV (RGB in): a red patch stays red; JPEG goes through OpenCV as BGR,
    so it equals OpenCV's own round trip of the BGR frame."""
    red = np.zeros((32, 32, 3), np.uint8)
    red[..., 0] = 150
    out = Corruption("brightness", 3)(red, 0)
    assert out[..., 0].mean() > 150 + 0.25 * 255 and out[..., 1:].max() == 0
    bgr = np.ascontiguousarray(frame[..., ::-1])
    _, enc = cv2.imencode(".jpg", bgr, (cv2.IMWRITE_JPEG_QUALITY, 15))
    np.testing.assert_array_equal(
        Corruption("jpeg", 3)(frame, 0), cv2.imdecode(enc, cv2.IMREAD_COLOR)[..., ::-1]
    )


def test_bad_names_and_severities_are_refused() -> None:
    from omegaconf import OmegaConf

    from twopoint.models.common.robustness import plan

    assert plan(OmegaConf.create({"corruptions": "fog", "severities": 3})) == (["fog"], [3])
    assert plan(OmegaConf.create({})) == ([], [])
    with pytest.raises(TwopointError, match="named twice"):
        plan(OmegaConf.create({"corruptions": ["fog", "fog"], "severities": [3]}))
    with pytest.raises(TwopointError, match="'fogg' is not a corruption.*did you mean fog"):
        check(["fogg"], [3])
    with pytest.raises(TwopointError, match="severities: 6 is not a severity"):
        check(["fog"], [6])
    with pytest.raises(TwopointError, match="severities: empty"):
        check(["fog"], [])


def test_photometric_is_seeded_and_off_by_default(lanecost_runs: Path) -> None:
    u8 = torch.from_numpy(np.random.default_rng(0).integers(0, 256, (3, 128, 160), np.uint8))
    a = Photometric(p=1.0, seed=3)(u8, 5)
    assert a.dtype == torch.uint8 and a.shape == u8.shape and not torch.equal(a, u8)
    assert torch.equal(a, Photometric(p=1.0, seed=3)(u8, 5))  # a fresh one: the same first draw
    ph = Photometric(p=1.0, seed=3)
    assert not torch.equal(ph(u8, 5), ph(u8, 5))  # the next draw of the same frame differs
    assert torch.equal(Photometric(p=0.0)(u8, 5), u8)

    plain = LaneCostDataModule(dirs=[str(lanecost_runs)])
    plain.setup("fit")
    x = plain.datasets["train"][2]["image"]
    ref = torch.from_numpy(plain.datasets["train"].frames[2]).permute(2, 0, 1).float() / 255.0
    assert torch.equal(x, ref)
    jit = LaneCostDataModule(dirs=[str(lanecost_runs)], photometric={"enabled": True, "p": 1.0})
    jit.setup("fit")
    assert not torch.equal(jit.datasets["train"][2]["image"], x)
    assert torch.equal(jit.datasets["val"][2]["image"], plain.datasets["val"][2]["image"])
    with pytest.raises(TwopointError, match="data.photometric: .*unexpected keyword"):
        LaneCostDataModule(dirs=[str(lanecost_runs)], photometric={"enabled": True, "pp": 1})
    # as `twopoint train` builds it: off by default, on with data.photometric.enabled=true
    from hydra.utils import instantiate

    cfg = composed("train", lanecost_runs, Path("unused"))
    assert instantiate(cfg.data).photometric is None
    cfg = composed("train", lanecost_runs, Path("unused"), "data.photometric.enabled=true")
    ph = instantiate(cfg.data).photometric
    assert (
        isinstance(ph, Photometric) and ph.brightness == (0.6, 2.0) and ph.jpeg_quality == (10, 95)
    )


# ----- twopoint eval corruptions=[...] ------------------------------------------------------------
LANE = [
    "model.net.channels=4",
    "model.net.depth=3",
    "model.optimizer.lr=0.01",
    "data.batch_size=4",
    "data.eval_batch_size=8",
    "trainer.num_sanity_val_steps=0",
    "+trainer.enable_progress_bar=false",
    "+trainer.enable_model_summary=false",
]


def test_lanecost_eval_under_corruptions(lanecost_runs: Path, tmp_path: Path) -> None:
    ckpt = trained_ckpt(lanecost_runs, tmp_path / "train", 60, LANE)
    plain = scored(lanecost_runs, tmp_path / "plain", ckpt, LANE)
    none = scored(lanecost_runs, tmp_path / "none", ckpt, LANE, "corruptions=[]")
    assert none["metrics"] == plain["metrics"]  # corruptions=[]: eval unchanged
    assert not (tmp_path / "none" / "robustness.json").exists()
    res = scored(
        lanecost_runs,
        tmp_path / "rob",
        ckpt,
        LANE,
        "corruptions=[gaussian_noise,brightness]",
        "severities=[1,3,5]",
    )
    assert res["metrics"] == plain["metrics"]
    rob = json.loads((tmp_path / "rob" / "robustness.json").read_text())
    assert rob["clean"] == plain["metrics"] and rob["severities"] == [1, 3, 5]
    assert set(rob["corruptions"]) == {"gaussian_noise", "brightness"}
    noise = rob["corruptions"]["gaussian_noise"]
    assert set(noise) == {"1", "3", "5"}
    assert noise["5"]["score"] < noise["1"]["score"] and noise["5"]["score"] < rob["clean"]["score"]
    assert rob["parameters"]["gaussian_noise"]["3"]["std_range"] == [0.18, 0.18]
    assert (tmp_path / "rob" / "robustness.png").stat().st_size > 10_000
    table = res["robustness_table"].splitlines()
    assert table[2].startswith("clean") and table[3].split()[:2] == ["gaussian_noise", "3"]
    # the clean loader is clean again after the corruptions
    again = scored(lanecost_runs, tmp_path / "again", ckpt, LANE)
    assert again["metrics"] == plain["metrics"]


def test_a_bad_corruption_is_one_line_exit_2(tmp_path: Path) -> None:
    res = twopoint(
        tmp_path,
        "eval",
        "ckpt=missing.ckpt",
        "data.dirs=[x]",
        "corruptions=[brightness,fogg]",
        f"out={tmp_path / 'ev'}",
    )
    line = error_line(res, "eval")
    assert "corruptions: 'fogg' is not a corruption" in line and "did you mean fog?" in line
    assert res.returncode == 2 and "Traceback" not in res.stderr
    assert not (tmp_path / "ev").exists()
