"""The Darknet network as a torch module, built layer by layer from a parsed cfg.

Input: float32 RGB images, (B, 3, H, W), values in [0, 1], H and W the cfg's height and width in
pixels. Output: the raw input of the ``[region]`` layer, (B, num·(5 + classes), H/32, W/32), laid out
as Darknet lays it out: channel ``a·(5 + classes) + k`` is entry ``k`` (tx, ty, tw, th, objectness,
class scores) of anchor ``a``. No activation is applied to it (the loss and the decoder do that).

Layer ``i`` of the cfg is ``Darknet.layers[i]``; Darknet's layer numbers (route offsets, partial
cut-offs) therefore index this list directly.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import nn

from twopoint.errors import TwopointError

from .cfg import (
    ConvSection,
    DarknetCfg,
    MaxpoolSection,
    RegionSection,
    ReorgSection,
    RouteSection,
    load_cfg,
)

#: Darknet's batch norm adds 1e-6 to sqrt(variance); torch adds eps inside the sqrt. 1e-6 keeps the
#: two within 1e-6/sqrt(var) relative of each other for any variance a trained layer holds.
BN_EPS = 1e-6


def reorg(x: torch.Tensor, stride: int = 2) -> torch.Tensor:
    """Darknet's ``[reorg]`` (forward, not reverse): (B, C, H, W) -> (B, C·s², H/s, W/s).

    Darknet calls ``reorg_cpu(input, w, h, c, batch, stride, forward=0, out)``, which reads the
    input's memory as if it were a (C/s², H·s, W·s) tensor and writes, for output channel
    ``k = (dy·s + dx)·(C/s²) + c2`` at (j, i), the input value at channel ``c2``, row ``j·s + dy``,
    column ``i·s + dx`` of THAT view; the result's memory is then read as (C·s², H/s, W/s). It is
    a fixed permutation of the elements, but not ``pixel_unshuffle`` (which would take
    channel ``c·s² + dy·s + dx`` from channel c at (j·s + dy, i·s + dx) of the real input).
    """
    b, c, h, w = x.shape
    s = stride
    if c % (s * s) or h % s or w % s:
        raise TwopointError(f"reorg: input {c}x{h}x{w} is not divisible by stride {s}")
    c2 = c // (s * s)
    v = x.reshape(
        b, c2, h, s, w, s
    )  # the (C/s², H·s, W·s) view, rows split as (j, dy), cols (i, dx)
    return v.permute(0, 3, 5, 1, 2, 4).reshape(b, c * s * s, h // s, w // s)


class Conv(nn.Module):
    """``[convolutional]``: conv (bias only without batch norm), batch norm, leaky 0.1 or linear."""

    def __init__(self, sec: ConvSection, in_channels: int, bn_momentum: float = 0.1) -> None:
        super().__init__()
        if sec.activation not in ("leaky", "linear"):
            raise TwopointError(f"convolutional: activation={sec.activation} is not supported")
        self.sec = sec
        self.conv = nn.Conv2d(
            in_channels,
            sec.filters,
            sec.size,
            sec.stride,
            sec.pad_px,
            groups=sec.groups,
            bias=not sec.batch_normalize,
        )
        self.bn = (
            nn.BatchNorm2d(sec.filters, eps=BN_EPS, momentum=bn_momentum)
            if sec.batch_normalize
            else None
        )

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        x = self.conv(x)
        if self.bn is not None:
            x = self.bn(x)
        if self.sec.activation == "leaky":
            x = F.leaky_relu(x, 0.1)
        return x


class MaxPool(nn.Module):
    """``[maxpool]`` with Darknet's padding: ``pad // 2`` before, the rest of the window after, and
    padded cells never win (−inf); size 2 stride 1 (tiny) keeps the grid size."""

    def __init__(self, sec: MaxpoolSection) -> None:
        super().__init__()
        self.size, self.stride, self.pad = sec.size, sec.stride, sec.pad_total

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        h, w = x.shape[-2:]
        before = self.pad // 2
        out_h = (h + self.pad - self.size) // self.stride + 1
        out_w = (w + self.pad - self.size) // self.stride + 1
        after_h = max(0, (out_h - 1) * self.stride + self.size - h - before)
        after_w = max(0, (out_w - 1) * self.stride + self.size - w - before)
        if before or after_h or after_w:
            x = F.pad(x, (before, after_w, before, after_h), value=float("-inf"))
        return F.max_pool2d(x, self.size, self.stride)[..., :out_h, :out_w]


class Reorg(nn.Module):
    """``[reorg]``: :func:`reorg` with the cfg's stride."""

    def __init__(self, sec: ReorgSection) -> None:
        super().__init__()
        if sec.reverse:
            raise TwopointError("reorg: reverse=1 is not supported")
        self.stride = sec.stride

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return reorg(x, self.stride)


class Route(nn.Module):
    """``[route]``: channel concatenation of earlier layers' outputs (absolute indices)."""

    def __init__(self, sources: tuple[int, ...]) -> None:
        super().__init__()
        self.sources = sources


class Region(nn.Module):
    """``[region]``: identity in the forward pass; holds the head's settings."""

    def __init__(self, sec: RegionSection) -> None:
        super().__init__()
        self.sec = sec

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return x


class Darknet(nn.Module):
    """A Darknet net from ``cfg``: ``layers[i]`` is cfg layer ``i``; see the module docstring for
    the input and output. ``bn_momentum`` is torch's (Darknet's rolling averages use 0.01)."""

    def __init__(self, cfg: DarknetCfg, bn_momentum: float = 0.1) -> None:
        super().__init__()
        self.cfg = cfg
        shapes = cfg.shapes()
        self.region = cfg.region
        layers: list[nn.Module] = []
        c = cfg.net.channels
        for i, sec in enumerate(cfg.layers):
            if isinstance(sec, ConvSection):
                layers.append(Conv(sec, c, bn_momentum))
            elif isinstance(sec, MaxpoolSection):
                layers.append(MaxPool(sec))
            elif isinstance(sec, RouteSection):
                layers.append(Route(sec.absolute(i)))
            elif isinstance(sec, ReorgSection):
                layers.append(Reorg(sec))
            elif isinstance(sec, RegionSection):
                layers.append(Region(sec))
            c = shapes[i][0]
        self.layers = nn.ModuleList(layers)
        self.output_shape = shapes[-1]
        # outputs that a later route reads; every other output is dropped as soon as it is used
        self._keep = {j for m in layers if isinstance(m, Route) for j in m.sources}

    @property
    def width(self) -> int:
        """Input width, pixels."""
        return self.cfg.net.width

    @property
    def height(self) -> int:
        """Input height, pixels."""
        return self.cfg.net.height

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        saved: dict[int, torch.Tensor] = {}
        for i, layer in enumerate(self.layers):
            if isinstance(layer, Route):
                parts = [saved[j] for j in layer.sources]
                x = parts[0] if len(parts) == 1 else torch.cat(parts, dim=1)
            else:
                x = layer(x)
            if i in self._keep:
                saved[i] = x
        return x

    def conv_layers(self, cutoff: int | None = None) -> list[tuple[int, Conv]]:
        """(index, layer) of the convolutions among the first ``cutoff`` layers (all by default),
        in cfg order: the order of their weights in a ``.weights`` file."""
        n = len(self.layers) if cutoff is None else cutoff
        return [(i, m) for i, m in enumerate(self.layers) if i < n and isinstance(m, Conv)]


def build_darknet(
    cfg: str | DarknetCfg,
    width: int | None = None,
    height: int | None = None,
    classes: int | None = None,
    bn_momentum: float = 0.1,
) -> Darknet:
    """A net from a cfg name, path or parsed cfg, at ``width`` x ``height`` pixels (multiples of 32)
    and re-headed to ``classes`` when given (randomly initialised; load weights separately)."""
    c = load_cfg(cfg) if isinstance(cfg, str) else cfg
    if width is not None or height is not None:
        c = c.with_size(width or c.net.width, height or c.net.height)
    if classes is not None and classes != c.region.classes:
        c = c.reheaded(classes)
    return Darknet(c, bn_momentum)


def reheaded(net: Darknet, classes: int) -> Darknet:
    """A copy of ``net`` whose last convolution is new (filters = num·(5 + classes), Darknet's
    default init) and whose every other layer carries ``net``'s weights and batch-norm statistics."""
    new = Darknet(net.cfg.reheaded(classes))
    new.train(net.training)
    last = net.cfg.last_conv_index
    own = net.state_dict()
    state = {k: v for k, v in own.items() if not k.startswith(f"layers.{last}.")}
    missing, unexpected = new.load_state_dict(state, strict=False)
    assert not unexpected and all(k.startswith(f"layers.{last}.") for k in missing)
    return new


def one_class(cfg: str | DarknetCfg = "yolov2-voc", width: int = 416, height: int = 416) -> Darknet:
    """The AutoRally car detector: ``cfg`` at ``width`` x ``height``, re-headed to one class
    (classes=1, last conv filters = 5·6 = 30 for five anchors)."""
    return build_darknet(cfg, width, height, classes=1)


def with_size(net: Darknet, width: int, height: int) -> Darknet:
    """The same weights at another input size (the grid is H/32 x W/32; anchors are in cells)."""
    new = Darknet(net.cfg.with_size(width, height))
    new.train(net.training)
    new.load_state_dict(net.state_dict())
    return new


__all__ = [
    "BN_EPS",
    "Darknet",
    "build_darknet",
    "one_class",
    "reheaded",
    "reorg",
    "with_size",
]
