"""Training: the full net's loss falls in a few real steps; Lightning fit + val metrics with the tiny
net; the seen counter; checkpoint reload; Darknet export and its round trip."""

from __future__ import annotations

import functools
from pathlib import Path

import cv2
import lightning as L
import pytest
import torch

from twopoint.errors import TwopointError
from twopoint.models.yolov2.cfg import load_cfg
from twopoint.models.yolov2.data import BoxDataModule, collate, truths_normalised
from twopoint.models.yolov2.export import export_darknet, load_darknet
from twopoint.models.yolov2.module import YoloV2Module, evaluate_loader, load_checkpoint
from twopoint.models.yolov2.viz import detections_png
from twopoint.models.yolov2.weights import expected_bytes


def test_full_net_loss_falls(box_runs: Path) -> None:
    """yolov2-voc (Darknet-19, passthrough, 5 anchors), one class, at 128x96: four SGD steps on
    one batch of four frames (one without the car) lower the region loss."""
    torch.manual_seed(0)
    dm = BoxDataModule([str(box_runs)], 128, 96, batch_size=4, augment=False)
    ds = dm.dataset("train")
    images, targets = collate([ds[i] for i in range(4)])
    m = YoloV2Module("yolov2-voc", classes=1, width=128, height=96, optimizer="sgd", lr=3e-5)
    opt = m.configure_optimizers()
    boxes = truths_normalised(targets, 128, 96)
    labels = [t["labels"] for t in targets]
    losses = []
    m.train()
    for _ in range(4):
        m.seen += len(images)
        r = m.loss_fn(m(images), boxes, labels, int(m.seen))
        opt.zero_grad()
        r.total.backward()
        opt.step()
        losses.append(r.total.item())
    assert r.count == 3
    assert losses[-1] < 0.9 * losses[0], losses


@pytest.fixture(scope="module")
def trained(
    box_runs: Path, tmp_path_factory: pytest.TempPathFactory
) -> tuple[YoloV2Module, L.Trainer]:
    torch.manual_seed(0)
    dm = BoxDataModule([str(box_runs)], 160, 128, batch_size=4, seed=0)
    module = YoloV2Module(
        "yolov2-tiny-voc", classes=1, width=160, height=128, optimizer="adam", lr=1e-3, decay=5e-4
    )
    trainer = L.Trainer(
        max_epochs=2,
        accelerator="cpu",
        logger=False,
        enable_checkpointing=False,
        enable_progress_bar=False,
        enable_model_summary=False,
        default_root_dir=str(tmp_path_factory.mktemp("lightning")),
    )
    trainer.fit(module, datamodule=dm)
    return module, trainer


def test_fit_logs_val_metrics_and_counts_seen(trained: tuple[YoloV2Module, L.Trainer]) -> None:
    module, trainer = trained
    for k in ("val/iou", "val/recall", "val/precision", "val/ap50", "train/loss"):
        assert k in trainer.callback_metrics, k
    assert int(module.seen) == 2 * 9  # two epochs of the nine train frames
    assert (
        module.last_detection_metrics is not None and module.last_detection_metrics.truths == 4
    )  # run_b: 4 cars


def test_checkpoint_round_trip(trained: tuple[YoloV2Module, L.Trainer], tmp_path: Path) -> None:
    module, trainer = trained
    path = tmp_path / "m.ckpt"
    trainer.save_checkpoint(path)
    back = load_checkpoint(str(path))
    assert int(back.seen) == int(module.seen)
    x = torch.rand(2, 3, 128, 160)
    module.eval()
    assert torch.equal(back.eval()(x), module(x))
    with pytest.raises(TwopointError, match="cannot load"):
        load_checkpoint(str(tmp_path / "missing.ckpt"))


def test_export_darknet_round_trip(trained: tuple[YoloV2Module, L.Trainer], tmp_path: Path) -> None:
    module, _ = trained
    out = export_darknet(module, tmp_path / "car.weights")
    assert out.cfg == tmp_path / "car.cfg" and out.header.seen == int(module.seen)
    cfg = load_cfg(out.cfg)
    last = cfg.layers[cfg.last_conv_index]
    assert cfg.region.classes == 1 and last.filters == 30
    assert (cfg.net.width, cfg.net.height) == (160, 128)
    assert out.nbytes == expected_bytes(cfg) == (tmp_path / "car.weights").stat().st_size
    net, header = load_darknet(out.cfg, out.weights)
    assert header is not None and header.seen == int(module.seen)
    x = torch.rand(2, 3, 128, 160, generator=torch.Generator().manual_seed(0))
    module.eval()
    net.eval()
    with torch.no_grad():
        assert torch.equal(net(x), module(x))
    with pytest.raises(TwopointError, match="<name>.weights"):
        export_darknet(module, tmp_path / "car.bin")


def test_evaluate_loader_table_and_png(
    trained: tuple[YoloV2Module, L.Trainer], box_runs: Path, tmp_path: Path
) -> None:
    module, _ = trained
    dm = BoxDataModule([str(box_runs)], 160, 128, batch_size=4)
    metrics, rows = evaluate_loader(module, dm.loader("test"))
    assert metrics.images == 3 == len(rows) and metrics.truths == 2
    assert metrics.conf_thresh == 0.15
    # recall and precision recounted from the rows by an independent greedy match (torchvision's
    # box_iou, best score first, one detection per truth, IoU above the TP limit, scores above the cut)
    from torchvision.ops import box_iou

    tps = n_det = 0
    for _, d, truths in rows:
        keep = d.scores > 0.15
        boxes = d.boxes[keep][torch.argsort(d.scores[keep], descending=True)]
        n_det += len(boxes)
        free = torch.ones(len(truths), dtype=torch.bool)
        for b in boxes:
            if not free.any():
                break
            iou = box_iou(b[None], truths)[0].masked_fill(~free, -1.0)
            j = int(iou.argmax())
            if iou[j] > metrics.iou_tp:
                free[j] = False
                tps += 1
    assert metrics.true_positives == tps and metrics.detections == n_det
    assert metrics.recall == pytest.approx(tps / 2)
    assert f"| recall | {metrics.recall:.3f} |" in metrics.table()
    metrics, rows = evaluate_loader(module, dm.loader("all"))
    assert metrics.images == 18 and metrics.truths == 12
    png = detections_png(rows, tmp_path / "dets.png", max_frames=6, columns=3, tile_width=160)
    img = cv2.imread(str(png))
    assert img.shape == (2 * 128, 3 * 160, 3)


def test_test_step_scheduler_and_options(
    trained: tuple[YoloV2Module, L.Trainer], box_runs: Path
) -> None:
    module, trainer = trained
    dm = BoxDataModule([str(box_runs)], 160, 128, batch_size=4)
    (res,) = trainer.test(module, datamodule=dm, verbose=False)
    assert {"test/iou", "test/recall", "test/precision", "test/ap50"} <= set(res)
    sched = functools.partial(torch.optim.lr_scheduler.StepLR, step_size=10, gamma=0.5)
    m = YoloV2Module("yolov2-tiny-voc", width=64, height=64, scheduler=sched)
    conf = m.configure_optimizers()
    assert isinstance(conf["lr_scheduler"]["scheduler"], torch.optim.lr_scheduler.StepLR)
    m = YoloV2Module("yolov2-tiny-voc", width=64, height=64, burn_in=100, lr=1e-3)
    conf = m.configure_optimizers()
    assert conf["optimizer"].param_groups[0]["lr"] == pytest.approx(1e-3 * (1 / 100) ** 4)
    with pytest.raises(TwopointError, match="either burn_in or a scheduler"):
        YoloV2Module("yolov2-tiny-voc", width=64, height=64, burn_in=10, scheduler=sched)
    with pytest.raises(TwopointError, match="sgd or adam"):
        YoloV2Module("yolov2-tiny-voc", optimizer="rmsprop")
