"""ONNX export (``twopoint export ... out=<name>.onnx``), the onnxruntime wrappers, int8.

Seeded random nets, scaled so that their outputs vary across a frame (a wrong resize or a wrong
normalisation then shows far above the 1e-4 parity line), saved as Lightning-format checkpoints
with a net config other than the command's defaults (the export must build the net the checkpoint
holds). The frames are JPEGs of a small autolabel-layout run (400x320, not the nets' sizes).
"""

from __future__ import annotations

import hashlib
import json
import os
import subprocess
import sys
from importlib.metadata import version
from pathlib import Path

import cv2
import lightning as L
import numpy as np
import onnx
import pytest
import torch
from omegaconf import OmegaConf

from twopoint.deploy.onnx_models import DetectorOnnx, LaneCostOnnx, read_metadata
from twopoint.errors import TwopointError
from twopoint.models.common.onnx_export import export_onnx, open_session, read_run_frames
from twopoint.models.common.onnx_quantize import quantize_int8
from twopoint.models.common.run import export_format
from twopoint.models.lanecost.data import decode_frame
from twopoint.models.lanecost.model import LaneCostNet
from twopoint.models.lanecost.module import LaneCostModule
from twopoint.models.yolov2.data import BoxDataset, load_run
from twopoint.models.yolov2.module import YoloV2Module, predict

REPO = Path(__file__).resolve().parents[2]
LANE_NET = {"channels": 4, "depth": 3}  # not configs/model/lanecost.yaml's 8 and 5
DET_W, DET_H = 128, 96  # not configs/model/yolov2.yaml's 320x256
FRAME_W, FRAME_H = 400, 320  # 2.5x the lane net input: resizes differ
N_FRAMES = 6


@pytest.fixture(autouse=True, scope="module")
def _one_thread() -> object:
    before = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(before)


def _scene(i: int, rng: np.random.Generator) -> np.ndarray:
    """BGR (320, 400, 3): sky, grass, a grey lane bending with ``i``, a red box, noise."""
    img = np.empty((FRAME_H, FRAME_W, 3), np.float64)
    img[:] = (60, 140, 70)
    img[: FRAME_H // 3] = (220, 170, 120)
    v = np.arange(FRAME_H)[:, None]
    u = np.arange(FRAME_W)[None, :]
    centre = FRAME_W / 2 + (i - N_FRAMES / 2) * 12 * (1 - v / FRAME_H)
    lane = (v > FRAME_H // 3) & (np.abs(u - centre) < 20 + 0.6 * (v - FRAME_H // 3))
    img[lane] = (105, 105, 110)
    x0, y0 = 40 + 30 * i, 100 + 5 * i
    img[y0 : y0 + 40, x0 : x0 + 60] = (30, 30, 170)
    img += rng.normal(0, 10, img.shape)
    return np.clip(img, 0, 255).astype(np.uint8)


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """An autolabel-layout run: frames/<stamp>.jpg, boxes.json (COCO), manifest.json."""
    root = tmp_path_factory.mktemp("onnx_run")
    (root / "frames").mkdir()
    rng = np.random.default_rng(7)
    images = []
    for i in range(N_FRAMES):
        stamp = 1_000_000_000 + 25_000_000 * i
        cv2.imwrite(str(root / "frames" / f"{stamp}.jpg"), _scene(i, rng))
        images.append(
            {"id": i + 1, "file_name": f"frames/{stamp}.jpg", "width": FRAME_W, "height": FRAME_H}
        )
    coco = {"images": images, "annotations": [], "categories": [{"id": 1, "name": "autorally"}]}
    (root / "boxes.json").write_text(json.dumps(coco))
    (root / "manifest.json").write_text(json.dumps({"split": "test"}))
    return root


def _save(module: L.LightningModule, path: Path) -> Path:
    """``module`` as a Lightning-format checkpoint (the keys ``trainer.save_checkpoint`` writes
    that ``load_checkpoint`` reads), weights-only loadable."""
    torch.save(
        {
            "epoch": 0,
            "global_step": 0,
            "pytorch-lightning_version": L.__version__,
            "state_dict": module.state_dict(),
            "hparams_name": "kwargs",
            "hyper_parameters": dict(module.hparams),
        },
        path,
    )
    return path


def _randomise_bn(net: torch.nn.Module, gen: torch.Generator) -> None:
    """Batch-norm statistics and affine terms away from the identity (they fold into the convs)."""
    for m in net.modules():
        if isinstance(m, torch.nn.BatchNorm2d):
            n = m.num_features
            m.running_mean.copy_(torch.randn(n, generator=gen) * 0.1)
            m.running_var.copy_(torch.rand(n, generator=gen) + 0.5)
            m.weight.data.copy_(torch.rand(n, generator=gen) + 0.5)
            m.bias.data.copy_(torch.randn(n, generator=gen) * 0.1)


@pytest.fixture(scope="module")
def lane(tmp_path_factory: pytest.TempPathFactory) -> tuple[LaneCostModule, Path]:
    torch.manual_seed(0)
    m = LaneCostModule(net=LANE_NET).eval()
    gen = torch.Generator().manual_seed(1)
    _randomise_bn(m.net, gen)
    with torch.no_grad():  # gain 3 a layer: a map that follows the frame (std 0.08, unsaturated)
        for c in m.net.modules():
            if isinstance(c, torch.nn.Conv2d | torch.nn.ConvTranspose2d):
                c.weight.mul_(3.0)
    return m, _save(m, tmp_path_factory.mktemp("ckpt") / "lane.ckpt")


@pytest.fixture(scope="module")
def det(tmp_path_factory: pytest.TempPathFactory) -> tuple[YoloV2Module, Path]:
    torch.manual_seed(0)
    m = YoloV2Module("yolov2-tiny-voc", classes=1, width=DET_W, height=DET_H).eval()
    _randomise_bn(m.net, torch.Generator().manual_seed(2))
    with torch.no_grad():  # gain 2 a layer: scores spread over 0.5-0.7 and follow the frame
        for c in m.net.modules():
            if isinstance(c, torch.nn.Conv2d):
                c.weight.mul_(2.0)
    return m, _save(m, tmp_path_factory.mktemp("ckpt") / "det.ckpt")


def _export_cli(tmp: Path, *args: str) -> subprocess.CompletedProcess[str]:
    """``twopoint export <args>`` in a fresh process (this checkout first on the path)."""
    env = {
        **os.environ,
        "PYTHONPATH": os.pathsep.join([str(REPO), os.environ.get("PYTHONPATH", "")]),
    }
    return subprocess.run(
        [sys.executable, "-m", "twopoint.cli", "export", *args],
        capture_output=True,
        text=True,
        cwd=tmp,
        env=env,
        timeout=240,
    )


@pytest.fixture(scope="module")
def lane_onnx(lane: tuple[LaneCostModule, Path], run_dir: Path, tmp_path_factory) -> Path:
    """``twopoint export model=lanecost ckpt=... out=lane.onnx frames=<run> quantize=int8``."""
    out = tmp_path_factory.mktemp("lane_onnx") / "lane.onnx"
    args = [f"ckpt={lane[1]}", f"out={out}", f"frames={run_dir}", "quantize=int8"]
    res = _export_cli(out.parent, "model=lanecost", *args, f"calib={run_dir}", "calib_frames=4")
    assert res.returncode == 0, res.stderr[-3000:]
    assert res.stdout.split() == [str(out), str(out.with_name("lane.int8.onnx"))]
    return out


@pytest.fixture(scope="module")
def det_onnx(det: tuple[YoloV2Module, Path], run_dir: Path, tmp_path_factory) -> Path:
    """``twopoint export model=yolov2 ckpt=... out=det.onnx frames=<run>`` (no size overrides)."""
    out = tmp_path_factory.mktemp("det_onnx") / "det.onnx"
    res = _export_cli(
        out.parent, "model=yolov2", f"ckpt={det[1]}", f"out={out}", f"frames={run_dir}"
    )
    assert res.returncode == 0, res.stderr[-3000:]
    assert res.stdout.split() == [str(out)]
    return out


def _canonical_sha(hp: dict) -> str:
    return hashlib.sha256(
        json.dumps(hp, sort_keys=True, separators=(",", ":")).encode()
    ).hexdigest()


def _head(path: Path) -> str:
    res = subprocess.run(
        ["git", "-C", str(REPO), "rev-parse", "HEAD"], capture_output=True, text=True
    )
    return res.stdout.strip() if res.returncode == 0 else "unknown"


def _check_contract(path: Path, name: str, out: str, out_shape: list, hp: dict) -> dict[str, str]:
    proto = onnx.load(str(path))
    onnx.checker.check_model(proto, full_check=True)
    opset = {o.domain: o.version for o in proto.opset_import}
    assert opset.get("", opset.get("ai.onnx", 0)) >= 17
    (inp,) = proto.graph.input
    (outp,) = proto.graph.output
    assert inp.name == "image" and outp.name == out
    assert inp.type.tensor_type.elem_type == onnx.TensorProto.FLOAT
    dims = [d.dim_param or d.dim_value for d in inp.type.tensor_type.shape.dim]
    assert isinstance(dims[0], str) and dims[0]  # the dynamic batch axis
    odims = [d.dim_param or d.dim_value for d in outp.type.tensor_type.shape.dim]
    assert isinstance(odims[0], str) and odims[1:] == out_shape
    meta = {p.key: p.value for p in proto.metadata_props}
    assert meta["model_name"] == name and meta["version"] == version("twopoint")
    assert meta["git_commit"] == _head(path) and meta["precision"] == "float32"
    assert meta["config_hash"] == _canonical_sha(hp)
    assert 0.0 <= float(meta["parity_max_abs_diff"]) <= 1e-4
    assert meta["parity_frames"] == str(N_FRAMES)  # the run's frames, not the noise fallback
    spec = json.loads(meta["input_spec"])
    assert spec["name"] == "image" and spec["dtype"] == "float32" and spec["colour"] == "RGB"
    assert (
        spec["layout"] == "NCHW" and spec["range"] == [0.0, 1.0] and spec["shape"][1:] == dims[1:]
    )
    assert "resize" in spec
    return meta


def test_lanecost_export_contract_and_parity(
    lane: tuple[LaneCostModule, Path], lane_onnx: Path, run_dir: Path
) -> None:
    module, _ = lane
    _check_contract(lane_onnx, "lanecost", "cost", [1, 128, 160], dict(module.hparams))
    # our own torch reference: the training pipeline's decode_frame -> float / 255 -> the net
    paths = sorted((run_dir / "frames").glob("*.jpg"))
    x = torch.stack(
        [torch.from_numpy(decode_frame(p)).permute(2, 0, 1).float() / 255 for p in paths]
    )
    with torch.no_grad():
        ref = module.net(x).numpy()
    assert ref.std() > 0.05  # the scaled net's map varies: errors cannot hide in a flat 0.5
    got = open_session(lane_onnx).run(None, {"image": x.numpy()})[0]
    assert np.abs(got - ref).max() <= 1e-4


def test_yolov2_export_contract_at_the_checkpoint_size(
    det: tuple[YoloV2Module, Path], det_onnx: Path
) -> None:
    module, _ = det
    meta = _check_contract(
        det_onnx, "yolov2", "region", [30, DET_H // 32, DET_W // 32], dict(module.hparams)
    )
    r = module.net.region
    assert json.loads(meta["region"]) == {
        "anchors": list(r.anchors),
        "num": 5,
        "classes": 1,
        "coords": 4,
        "softmax": 1,
        "width": DET_W,
        "height": DET_H,
    }
    x = torch.rand(3, 3, DET_H, DET_W, generator=torch.Generator().manual_seed(3))
    with torch.no_grad():
        ref = module.net(x).numpy()
    got = open_session(det_onnx).run(None, {"image": x.numpy()})[0]
    assert got.shape == (3, 30, DET_H // 32, DET_W // 32) and np.abs(got - ref).max() <= 1e-4


def test_lane_wrapper_equals_the_torch_pipeline(
    lane: tuple[LaneCostModule, Path], lane_onnx: Path, run_dir: Path
) -> None:
    module, _ = lane
    m = LaneCostOnnx(lane_onnx, threads=1)
    assert m.input_hw == (128, 160) and m.metadata["model_name"] == "lanecost"
    paths = sorted((run_dir / "frames").glob("*.jpg"))
    rgb = [np.ascontiguousarray(cv2.imread(str(p))[..., ::-1]) for p in paths]
    x = torch.stack(
        [torch.from_numpy(decode_frame(p)).permute(2, 0, 1).float() / 255 for p in paths]
    )
    with torch.no_grad():
        ref = module.net(x)[:, 0].numpy()
    one = m.predict(rgb[0])
    assert one.shape == (128, 160) and one.dtype == np.float32
    assert np.abs(one - ref[0]).max() <= 1e-4
    batch = m.predict_batch(rgb)
    assert batch.shape == (N_FRAMES, 128, 160) and np.abs(batch - ref).max() <= 1e-4
    # the check can fail: another resize (bilinear) of the same frame is far off
    wrong = cv2.resize(rgb[0], (160, 128), interpolation=cv2.INTER_LINEAR)
    assert np.abs(m.predict(wrong) - ref[0]).max() > 1e-3


def test_detector_wrapper_equals_module_predict(
    det: tuple[YoloV2Module, Path], det_onnx: Path, run_dir: Path
) -> None:
    module, _ = det
    d = DetectorOnnx(det_onnx, threads=1, conf_thresh=0.15, nms_iou=0.3)
    assert d.input_hw == (DET_H, DET_W) and d.metadata["model_name"] == "yolov2"
    ds = BoxDataset(load_run(run_dir), DET_W, DET_H, augment=None)  # the evaluation's resize
    total = 0
    resize_diffs = []
    for i, fr in enumerate(ds.frames):
        image, target = ds[i]
        rgb = np.ascontiguousarray(cv2.imread(str(fr.path))[..., ::-1])
        x = d.inputs([rgb])
        # the car's numpy resize is the training's torchvision one to within a grey level
        diff = np.abs(x[0] - image.numpy())
        assert diff.max() <= 1 / 255 + 1e-6
        resize_diffs.append(float(diff.mean()))
        (ref,) = predict(module, torch.from_numpy(x), 0.15, 0.3, image_size=target["orig_size"])
        got = d.detect(rgb)
        assert len(got) == len(ref), i
        total += len(got)
        best = d.best(rgb)  # numpy, no NMS: the first of detect's boxes
        assert (best is None) == (not got)
        if got:
            assert best is not None
            assert np.abs(np.subtract(best[0], got[0][0])).max() < 1e-3
            assert abs(best[1] - got[0][1]) < 1e-6
            boxes = np.array([b for b, _ in got])
            scores = np.array([s for _, s in got])
            assert np.all(np.diff(scores) <= 0)  # best first
            assert np.abs(boxes - ref.boxes.numpy()).max() < 1e-2  # pixels of the 400x320 frame
            assert np.abs(scores - ref.scores.numpy()).max() < 1e-5
            assert boxes[:, 2].max() > DET_W  # in the original frame's pixels, not the net's
    assert total >= N_FRAMES  # the comparison is not vacuous
    assert np.mean(resize_diffs) < 0.2 / 255  # most pixels are the same level
    assert len(d.detect_batch([rgb, rgb])) == 2


def test_wrong_or_foreign_onnx_is_refused_in_one_line(
    lane_onnx: Path, det_onnx: Path, tmp_path: Path
) -> None:
    cases = [
        (lambda: LaneCostOnnx(det_onnx), f"{det_onnx}: a yolov2 ONNX model, not lanecost"),
        (lambda: DetectorOnnx(lane_onnx), f"{lane_onnx}: a lanecost ONNX model, not yolov2"),
        (lambda: read_metadata(det_onnx, "lanecost"), f"{det_onnx}: a yolov2 ONNX model"),
    ]
    foreign = tmp_path / "foreign.onnx"
    proto = onnx.load(str(lane_onnx))
    del proto.metadata_props[:]
    onnx.save(proto, str(foreign))
    junk = tmp_path / "junk.onnx"
    junk.write_text("not a model\n")
    cases += [
        (lambda: LaneCostOnnx(foreign), f"{foreign}: not a twopoint ONNX export"),
        (lambda: read_metadata(foreign), f"{foreign}: not a twopoint ONNX export"),
        (lambda: LaneCostOnnx(junk), f"{junk}: not an ONNX model"),
        (lambda: read_metadata(junk), f"{junk}: not an ONNX model"),
        (lambda: DetectorOnnx(tmp_path / "none.onnx"), f"{tmp_path}/none.onnx: no such ONNX file"),
    ]
    for make, msg in cases:
        with pytest.raises(TwopointError) as info:
            make()
        text = str(info.value)
        assert text.startswith(msg) and "\n" not in text, text
    assert read_metadata(lane_onnx, "lanecost")["model_name"] == "lanecost"


def test_parity_failure_raises_and_writes_nothing(tmp_path: Path) -> None:
    class Branchy(LaneCostNet):
        """A data-dependent branch that tracing freezes: ONNX then differs from torch."""

        def forward(self, x: torch.Tensor) -> torch.Tensor:
            y = super().forward(x)
            return y if float(x.mean()) > 0.25 else 1 - y

    torch.manual_seed(0)
    out = tmp_path / "bad.onnx"
    bright = [np.full((128, 160, 3), 200, np.uint8)]  # traced on zeros: the 1 - y branch
    with pytest.raises(TwopointError, match=r"bad.onnx: onnxruntime differs from torch by"):
        export_onnx(Branchy().eval(), out, bright)
    assert not out.exists() and list(tmp_path.iterdir()) == []
    res = export_onnx(LaneCostNet().eval(), out)  # no frames: seeded noise, still checked
    assert res.parity_frames == 4 and res.parity_max_abs_diff <= 1e-4 and out.is_file()


def test_int8_cost_map_stays_close(lane_onnx: Path, run_dir: Path) -> None:
    q = lane_onnx.with_name("lane.int8.onnx")  # written by the CLI with quantize=int8
    meta = read_metadata(q, "lanecost")
    assert meta["precision"] == "int8" and json.loads(meta["quantization"])["format"] == "QDQ"
    assert meta["config_hash"] == read_metadata(lane_onnx)["config_hash"]
    ops = {n.op_type for n in onnx.load(str(q)).graph.node}
    assert {"QuantizeLinear", "DequantizeLinear"} <= ops
    rgb = read_run_frames(run_dir, N_FRAMES)
    fp32 = LaneCostOnnx(lane_onnx).predict_batch(rgb)
    int8 = LaneCostOnnx(q).predict_batch(rgb)
    err = np.abs(int8 - fp32)
    # measured: mean 2.2e-3, max 1.5e-2 on one machine; on another, with other int8 kernels,
    # mean 3.6e-3, 99.9th percentile 3.9e-2, max 5.6e-2 (one pixel); the map's std is 0.08
    q999 = float(np.quantile(err, 0.999))
    assert err.mean() < 6e-3 and q999 < 0.05 and err.max() < 0.1, (err.mean(), q999, err.max())
    assert 0 < float(meta["int8_max_abs_diff"]) <= err.max() + 1e-6  # over 4 of these 6 frames


def test_int8_detector_with_darknet_maxpool(det_onnx: Path, run_dir: Path, tmp_path: Path) -> None:
    """The tiny net's stride-1 maxpool pads with -inf: the quantiser must leave it float."""
    q = tmp_path / "det.int8.onnx"
    meta = quantize_int8(det_onnx, q, run_dir, count=4)
    assert meta["precision"] == "int8" and meta["model_name"] == "yolov2"
    rgb = read_run_frames(run_dir, 2)
    a, b = DetectorOnnx(det_onnx).raw(rgb), DetectorOnnx(q).raw(rgb)
    assert np.isfinite(b).all()
    assert np.abs(a - b).mean() < 0.1 * np.abs(a).mean(), (np.abs(a - b).mean(), np.abs(a).mean())
    with pytest.raises(TwopointError, match="already int8"):
        quantize_int8(q, tmp_path / "again.onnx", run_dir, count=2)


def test_format_from_the_suffix() -> None:
    def fmt(**kw: object) -> str:
        return export_format(OmegaConf.create({"format": None, **kw}))

    assert fmt(out="a/lane.onnx") == "onnx" and fmt(out="car.weights") == "darknet"
    assert fmt(out="x.onnx", format="onnx") == "onnx"
    with pytest.raises(TwopointError, match=r"out=car.weights: an ONNX export is named"):
        fmt(out="car.weights", format="onnx")
    with pytest.raises(TwopointError, match=r"out=x.bin: cannot tell the format"):
        fmt(out="x.bin")
    with pytest.raises(TwopointError, match=r"format=tflite: expected onnx or darknet"):
        fmt(out="x.onnx", format="tflite")


@pytest.mark.parametrize(
    "hw_in,hw_out", [((512, 640), (128, 160)), ((300, 417), (128, 160)), ((96, 120), (128, 160))]
)
def test_the_cars_resize_is_torchvisions_antialiased_one(hw_in, hw_out) -> None:
    from torchvision.transforms.v2 import functional as TF

    from twopoint.models.common.onnx_runtime import antialiased_resize

    rng = np.random.default_rng(7)
    # smooth content plus noise: a plain (not antialiased) bilinear resize is far off on it
    yy, xx = np.mgrid[0 : hw_in[0], 0 : hw_in[1]]
    base = 127 + 100 * np.sin(xx / 7.0)[..., None] * np.cos(yy / 5.0)[..., None]
    img = np.clip(base + rng.normal(0, 20, (*hw_in, 3)), 0, 255).astype(np.uint8)
    ref = TF.resize(torch.from_numpy(img.transpose(2, 0, 1).copy()), list(hw_out), antialias=True)
    ref = ref.numpy().transpose(1, 2, 0).astype(int)
    got = antialiased_resize(img, *hw_out).astype(int)
    assert got.shape == (*hw_out, 3)
    assert np.abs(got - ref).max() <= 1 and np.mean(got != ref) < 0.3
    plain = cv2.resize(img, hw_out[::-1], interpolation=cv2.INTER_LINEAR).astype(int)
    if hw_in[0] > hw_out[0]:  # shrinking: the check can fail
        assert np.abs(plain - ref).max() > 10
