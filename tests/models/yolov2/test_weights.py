"""Darknet .weights: exact sizes from the cfg text, bit-exact round trips, headers, partial, refusal."""

from __future__ import annotations

import struct
from importlib import resources
from pathlib import Path

import numpy as np
import pytest
import torch

from twopoint.errors import TwopointError
from twopoint.models.yolov2.cfg import load_cfg
from twopoint.models.yolov2.darknet import Darknet, build_darknet
from twopoint.models.yolov2.weights import (
    init_from_weights,
    load_weights,
    partial,
    read_header,
    save_weights,
)


def count_from_cfg_text(text: str, cutoff: int | None = None) -> int:
    """Darknet's weight count, from the cfg text alone: per [convolutional], filters biases,
    3·filters more with batch_normalize, filters·channels·size² kernels; channels tracked through
    maxpool (same), route (sum of the sources), reorg (x stride²)."""
    sections: list[dict[str, str]] = []
    for line in text.splitlines():
        line = line.split("#")[0].strip()
        if line.startswith("["):
            sections.append({"type": line.strip("[]")})
        elif "=" in line:
            k, v = line.split("=", 1)
            sections[-1][k.strip()] = v.strip()
    channels = int(sections[0]["channels"])
    out_c: list[int] = []
    total = 0
    for i, s in enumerate(sections[1:]):
        if cutoff is not None and i >= cutoff:
            break
        if s["type"] == "convolutional":
            f, k = int(s["filters"]), int(s["size"])
            total += f + (3 * f if s.get("batch_normalize") == "1" else 0) + f * channels * k * k
            channels = f
        elif s["type"] == "route":
            idx = [int(v) for v in s["layers"].split(",")]
            channels = sum(out_c[i + j] if j < 0 else out_c[j] for j in idx)
        elif s["type"] == "reorg":
            channels *= int(s["stride"]) ** 2
        out_c.append(channels)
    return total


def _cfg_text(name: str) -> str:
    return resources.files("twopoint.models.yolov2").joinpath(f"cfgs/{name}.cfg").read_text()


def _randomise(net: Darknet, seed: int) -> None:
    g = torch.Generator().manual_seed(seed)
    with torch.no_grad():
        for t in list(net.parameters()) + [b for b in net.buffers() if b.is_floating_point()]:
            t.copy_(
                torch.randn(t.shape, generator=g).abs()
                if t.ndim == 1
                else torch.randn(t.shape, generator=g)
            )


def _same_state(a: Darknet, b: Darknet) -> bool:
    sa, sb = a.state_dict(), b.state_dict()
    return sa.keys() == sb.keys() and all(
        torch.equal(sa[k], sb[k]) for k in sa if not k.endswith("num_batches_tracked")
    )


@pytest.mark.parametrize("name", ["yolov2-voc", "yolov2-tiny-voc"])
def test_weights_file_size_and_bit_exact_round_trip(name: str, tmp_path: Path) -> None:
    n_params = count_from_cfg_text(_cfg_text(name))
    assert n_params == {"yolov2-voc": 50_676_061, "yolov2-tiny-voc": 15_867_885}[name]
    net = build_darknet(name)
    _randomise(net, 1)
    path = tmp_path / f"{name}.weights"
    save_weights(net, path, seen=123_456_789_012)
    assert path.stat().st_size == 20 + 4 * n_params
    major, minor, revision, seen = struct.unpack("<iiiq", path.read_bytes()[:20])
    assert (major, minor, revision, seen) == (0, 2, 0, 123_456_789_012)
    back = build_darknet(name)
    header = load_weights(back, path)
    assert header.seen == 123_456_789_012
    assert _same_state(net, back)
    path.unlink()


def test_16_byte_header_file(tmp_path: Path) -> None:
    """major 0, minor 1: an int32 ``seen``, a 16-byte header, then the same floats."""
    text = _cfg_text("yolov2-tiny-voc")
    n_params = count_from_cfg_text(text)
    net = build_darknet("yolov2-tiny-voc")
    _randomise(net, 2)
    path = tmp_path / "old.weights"
    save_weights(net, path, seen=64_000, major=0, minor=1)
    assert path.stat().st_size == 16 + 4 * n_params
    assert struct.unpack("<iiii", path.read_bytes()[:16]) == (0, 1, 0, 64_000)
    header, nhead = read_header(path)
    assert (header.seen, nhead) == (64_000, 16)
    back = build_darknet("yolov2-tiny-voc")
    load_weights(back, path)
    assert _same_state(net, back)
    # the floats after the header are the layers in cfg order: first conv's 16 biases (BN beta)
    first = np.frombuffer(path.read_bytes()[16 : 16 + 64], "<f4")
    assert np.array_equal(first, net.layers[0].bn.bias.detach().numpy())


def test_short_or_long_file_refused_in_one_line(tmp_path: Path) -> None:
    net = build_darknet("yolov2-tiny-voc")
    path = tmp_path / "t.weights"
    save_weights(net, path)
    data = path.read_bytes()
    expected = len(data)
    for bad in (data[:-4], data + b"\0\0\0\0"):
        path.write_bytes(bad)
        with pytest.raises(TwopointError) as exc:
            load_weights(build_darknet("yolov2-tiny-voc"), path)
        msg = str(exc.value)
        assert "\n" not in msg and f"{len(bad)} bytes" in msg and f"needs {expected} bytes" in msg


def test_partial_backbone_like_darknet19_conv23(tmp_path: Path) -> None:
    """The first 23 layers of yolov2-voc (Darknet-19's 18 convolutions up to layer 22): a file of
    just those layers, as Darknet's ``partial`` writes, loads into a full net with cutoff 23."""
    cfg = load_cfg("yolov2-voc", 128, 128)
    net = Darknet(cfg)
    _randomise(net, 3)
    full = tmp_path / "full.weights"
    save_weights(net, full, seen=5)
    conv23 = tmp_path / "darknet19.conv.23"
    partial(cfg, full, conv23, 23)
    full.unlink()
    n23 = count_from_cfg_text(_cfg_text("yolov2-voc"), cutoff=23)
    assert conv23.stat().st_size == 20 + 4 * n23
    fresh = Darknet(cfg)
    before = fresh.layers[23].conv.weight.clone()
    with pytest.raises(TwopointError, match="matches the first 23 layers"):
        load_weights(fresh, conv23)
    assert load_weights(fresh, conv23, cutoff=23).seen == 5
    for i, layer in fresh.conv_layers(23):
        assert torch.equal(layer.conv.weight, net.layers[i].conv.weight)
    assert torch.equal(fresh.layers[23].conv.weight, before)
    assert init_from_weights(fresh, conv23) == "the first 23 layers"


def test_voc_file_initialises_a_one_class_net(tmp_path: Path) -> None:
    voc = build_darknet("yolov2-tiny-voc", 160, 128)
    _randomise(voc, 4)
    path = tmp_path / "voc.weights"
    save_weights(voc, path)
    one = build_darknet("yolov2-tiny-voc", 160, 128, classes=1)
    assert "20 classes" in init_from_weights(one, path)
    last = one.cfg.last_conv_index
    for i, layer in one.conv_layers(last):
        assert torch.equal(layer.conv.weight, voc.layers[i].conv.weight)
    path.write_bytes(path.read_bytes()[:1000])
    with pytest.raises(TwopointError, match="fits neither"):
        init_from_weights(one, path)
