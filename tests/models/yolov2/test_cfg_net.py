"""cfg parsing, the nets' output shapes, Darknet's maxpool padding, reorg against reorg_cpu."""

from __future__ import annotations

import pytest
import torch

from twopoint.errors import TwopointError
from twopoint.models.yolov2.cfg import (
    ConvSection,
    MaxpoolSection,
    RegionSection,
    load_cfg,
    parse_cfg,
    to_text,
)
from twopoint.models.yolov2.darknet import MaxPool, build_darknet, reheaded, reorg


def reorg_cpu(
    x: list[float], w: int, h: int, c: int, batch: int, stride: int, forward: int
) -> list[float]:
    """A literal port of Darknet's blas.c reorg_cpu (loops and all)."""
    out = [0.0] * len(x)
    out_c = c // (stride * stride)
    for b in range(batch):
        for k in range(c):
            for j in range(h):
                for i in range(w):
                    in_index = i + w * (j + h * (k + c * b))
                    c2 = k % out_c
                    offset = k // out_c
                    w2 = i * stride + offset % stride
                    h2 = j * stride + offset // stride
                    out_index = w2 + w * stride * (h2 + h * stride * (c2 + out_c * b))
                    if forward:
                        out[out_index] = x[in_index]
                    else:
                        out[in_index] = x[out_index]
    return out


@pytest.mark.parametrize("shape", [(1, 4, 2, 2), (2, 8, 4, 6), (1, 12, 6, 2), (3, 16, 2, 4)])
def test_reorg_equals_darknet_reorg_cpu(shape: tuple[int, int, int, int]) -> None:
    b, c, h, w = shape
    x = torch.randn(shape, generator=torch.Generator().manual_seed(sum(shape)))
    # forward_reorg_layer (reverse=0) calls reorg_cpu(input, l.w, l.h, l.c, batch, stride, 0, output)
    ref = torch.tensor(reorg_cpu(x.flatten().tolist(), w, h, c, b, 2, 0)).view(
        b, 4 * c, h // 2, w // 2
    )
    assert torch.equal(reorg(x, 2), ref)
    assert not torch.equal(torch.nn.functional.pixel_unshuffle(x, 2), ref)


def test_reorg_stride_3() -> None:
    x = torch.randn(1, 18, 3, 6)
    ref = torch.tensor(reorg_cpu(x.flatten().tolist(), 6, 3, 18, 1, 3, 0)).view(1, 162, 1, 2)
    assert torch.equal(reorg(x, 3), ref)


@pytest.mark.parametrize(
    ("name", "size", "grid"),
    [
        ("yolov2-voc", (416, 416), (13, 13)),
        ("yolov2-voc", (320, 256), (8, 10)),
        ("yolov2-tiny-voc", (416, 416), (13, 13)),
        ("yolov2-tiny-voc", (320, 256), (8, 10)),
    ],
)
def test_output_shapes(name: str, size: tuple[int, int], grid: tuple[int, int]) -> None:
    net = build_darknet(name, *size).eval()
    with torch.no_grad():
        y = net(torch.rand(1, 3, size[1], size[0]))
    assert tuple(y.shape) == (1, 125, *grid)
    assert net.output_shape == (125, *grid)


def test_one_class_head_and_backbone_kept() -> None:
    net = build_darknet("yolov2-tiny-voc", 160, 128)
    one = reheaded(net, 1)
    last = one.cfg.last_conv_index
    assert one.cfg.layers[last].filters == 30  # 5 anchors x (5 + 1)
    assert one.cfg.region.classes == 1
    for (i, a), (_, b) in zip(net.conv_layers(last), one.conv_layers(last), strict=True):
        assert torch.equal(a.conv.weight, b.conv.weight), i
    assert one(torch.rand(1, 3, 128, 160)).shape == (1, 30, 4, 5)


def test_parse_fields_and_round_trip() -> None:
    cfg = load_cfg("yolov2-voc")
    assert (cfg.net.width, cfg.net.height, cfg.net.momentum, cfg.net.decay) == (
        416,
        416,
        0.9,
        0.0005,
    )
    assert len(cfg.layers) == 32
    assert isinstance(cfg.layers[25], MaxpoolSection) is False
    assert cfg.layers[25].layers == (-9,)  # the passthrough route
    region = cfg.region
    assert isinstance(region, RegionSection)
    assert region.anchor_pairs[0] == (1.3221, 1.73145) and region.num == 5
    assert (region.thresh, region.object_scale, region.rescore, region.bias_match) == (
        0.6,
        5.0,
        1,
        1,
    )
    tiny = load_cfg("yolov2-tiny-voc")
    pool = tiny.layers[11]
    assert isinstance(pool, MaxpoolSection) and (pool.size, pool.stride, pool.pad_total) == (
        2,
        1,
        1,
    )
    for c in (cfg, tiny, cfg.reheaded(1).with_size(320, 256)):
        assert parse_cfg(to_text(c), name=c.name) == c


def test_size_override_and_errors() -> None:
    cfg = load_cfg("yolov2-tiny-voc", width=416, height=320)
    assert cfg.shapes()[-1] == (125, 10, 13)
    with pytest.raises(TwopointError, match="multiple of 32"):
        load_cfg("yolov2-voc", width=330)
    with pytest.raises(TwopointError, match=r"unsupported section \[shortcut\]"):
        parse_cfg("[net]\nwidth=32\nheight=32\n[shortcut]\nfrom=-3\n")
    with pytest.raises(TwopointError, match="first section must be"):
        parse_cfg("[convolutional]\nfilters=3\n")
    with pytest.raises(TwopointError, match="not a valid int"):
        parse_cfg("[net]\nwidth=abc\n")
    text = "[net]\nwidth=64\nheight=64\n[convolutional]\nfilters=7\nsize=1\nactivation=linear\n[region]\nnum=1\nclasses=3\nanchors=1,1\n"
    with pytest.raises(TwopointError, match="input has 7 channels"):
        parse_cfg(text).shapes()
    assert isinstance(parse_cfg(text).layers[0], ConvSection)


def test_darknet_maxpool_padding() -> None:
    """size 2 stride 1 keeps the size (the last row/column pools with itself); size 2 stride 2 on
    an odd size rounds up, the partial window at the end included (Darknet's padding = size-1)."""
    x = torch.arange(9.0).view(1, 1, 3, 3)
    y = MaxPool(MaxpoolSection(size=2, stride=1))(x)
    assert y.tolist() == [[[[4.0, 5.0, 5.0], [7.0, 8.0, 8.0], [7.0, 8.0, 8.0]]]]
    y = MaxPool(MaxpoolSection(size=2, stride=2))(-x)
    assert y.tolist() == [[[[-0.0, -2.0], [-6.0, -8.0]]]]


def _darknet_sections(text: str) -> list[tuple[str, dict[str, str]]]:
    """The cfg as Darknet's own ``read_cfg`` sees it: ``[section]`` lines, ``key=value`` lines,
    ``#``/``;`` comments skipped."""
    out: list[tuple[str, dict[str, str]]] = []
    for raw in text.splitlines():
        line = raw.strip().replace(" ", "")
        if not line or line[0] in "#;":
            continue
        if line.startswith("["):
            out.append((line.strip("[]"), {}))
        else:
            k, v = line.split("=", 1)
            out[-1][1][k] = v
    return out


def test_exported_cfg_carries_the_recipe_and_the_projects_score_cut(tmp_path) -> None:
    """Darknet's parser defaults decay to 0.0001 (ours 0.0005): an omitted field changed the
    recipe; OpenCV's importer takes its score cut from [region] thresh (VOC's 0.6 kept 8 of 15
    detections at the paper's 0.15)."""
    from twopoint.models.yolov2.export import export_darknet

    net = build_darknet("yolov2-tiny-voc", classes=1, width=128, height=96)
    out = export_darknet(net, tmp_path / "car.weights")
    sections = _darknet_sections(out.cfg.read_text())
    net_opts = dict(sections[0][1])
    assert sections[0][0] == "net"
    for key, value in (("decay", "0.0005"), ("momentum", "0.9"), ("learning_rate", "0.001")):
        assert net_opts.get(key) == value, (key, net_opts)
    name, region = sections[-1]
    assert name == "region" and float(region["thresh"]) == 0.15
    assert "training used thresh=0.6" in out.cfg.read_text()
    for _, opts in sections[1:-1]:
        if "filters" in opts:  # every convolution says its activation and batch norm
            assert "activation" in opts and "batch_normalize" in opts and "pad" in opts
    back = load_cfg(out.cfg)
    assert back.net == net.cfg.net and back.layers[:-1] == net.cfg.layers[:-1]
