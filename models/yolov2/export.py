"""A trained YOLOv2 back to Darknet: ``<name>.weights`` and, beside it, ``<name>.cfg``.

The cfg is the module's own (re-headed: ``[region] classes`` and the last convolution's
``filters = num·(5 + classes)``, 30 for one class and five anchors; ``width``/``height`` the
training size), so Darknet and darknet_ros load the pair as they are. The weights carry the
module's ``seen`` in a version 0.2.0 header (int64 ``seen``), as Darknet writes them.
"""

from __future__ import annotations

import os
from dataclasses import dataclass, replace
from pathlib import Path

from twopoint.atomic import write_text
from twopoint.errors import TwopointError

from .cfg import _fmt, load_cfg, to_text
from .darknet import Darknet
from .decode import CONF_THRESH
from .module import YoloV2Module
from .weights import WeightsHeader, load_weights, save_weights


@dataclass(frozen=True)
class DarknetExport:
    """What was written: the two paths, the header, and the file size in bytes."""

    weights: Path
    cfg: Path
    header: WeightsHeader
    nbytes: int


def export_darknet(
    model: YoloV2Module | Darknet,
    out: str | os.PathLike[str],
    seen: int | None = None,
    conf_thresh: float = CONF_THRESH,
) -> DarknetExport:
    """Write ``out`` (``<name>.weights``) and ``<name>.cfg`` beside it. ``seen`` defaults to the
    module's counter (0 for a bare net).

    The cfg's ``[region] thresh`` is ``conf_thresh``, the project's score cut (the paper's 0.15):
    readers of the pair (OpenCV's Darknet importer, darknet_ros) take their detection threshold
    from there, and VOC's 0.6 there returned about half the project's detections. Darknet's
    training reads the same key as its no-object IoU limit; the training's value is in a
    comment above the section, to be set back for retraining in Darknet.
    """
    path = Path(out)
    if path.suffix != ".weights":
        raise TwopointError(f"{path}: a Darknet export is named <name>.weights")
    if not 0.0 <= conf_thresh < 1.0:
        raise TwopointError(f"conf_thresh={conf_thresh}: a score cut in [0, 1)")
    net = model.net if isinstance(model, YoloV2Module) else model
    if seen is None:
        seen = int(model.seen) if isinstance(model, YoloV2Module) else 0
    cfg_path = path.with_suffix(".cfg")
    trained = net.region.thresh
    cfg = replace(net.cfg, layers=(*net.cfg.layers[:-1], replace(net.region, thresh=conf_thresh)))
    text = to_text(cfg).replace(
        "[region]\n",
        f"# thresh: the detection score cut; training used thresh={_fmt(trained)} "
        "(the no-object IoU limit)\n[region]\n",
    )
    header = save_weights(net, path, seen=seen)
    write_text(
        cfg_path, f"# exported by twopoint: {net.cfg.name}, {net.region.classes} class(es)\n" + text
    )
    return DarknetExport(path, cfg_path, header, path.stat().st_size)


def load_darknet(
    cfg: str | os.PathLike[str], weights: str | os.PathLike[str] | None = None
) -> tuple[Darknet, WeightsHeader | None]:
    """A net from a ``.cfg`` (name or path) and, optionally, its ``.weights`` (sizes checked)."""
    net = Darknet(load_cfg(str(cfg)))
    header = load_weights(net, weights) if weights is not None else None
    return net, header


__all__ = ["DarknetExport", "export_darknet", "load_darknet"]
