"""Darknet ``.weights`` files: read, write, partial loading.

Layout (little-endian, as Darknet's ``save_weights_upto`` writes it on x86):

- header: int32 ``major``, ``minor``, ``revision``; then ``seen`` (images trained on) as int64 when
  ``major·10 + minor >= 2`` (and both < 1000), else int32: a 20- or 16-byte header;
- per ``[convolutional]`` layer, in cfg order, float32: ``filters`` biases; for batch-normalised
  layers ``filters`` scales (γ), rolling means, rolling variances; then the kernels,
  ``filters · (in_channels / groups) · size²`` values in (out, in, kh, kw) order — torch's layout.

Other layers (maxpool, route, reorg, region) hold no weights. A batch-normalised layer's biases are
the batch norm's β (the convolution itself has no bias).

Darknet silently ignores a file that is too short (``fread`` reads nothing) or too long; here a file
whose size does not match its cfg is refused with one line naming the expected and actual sizes.
Partial files (Darknet's ``partial`` command, e.g. ``darknet19_448.conv.23``: the weights of the first
23 layers) are loaded with ``cutoff``.
"""

from __future__ import annotations

import os
import struct
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch

from twopoint.atomic import atomic_path
from twopoint.errors import TwopointError

from .cfg import ConvSection, DarknetCfg
from .darknet import Conv, Darknet


@dataclass(frozen=True)
class WeightsHeader:
    """The header's version triple and ``seen``, the number of training images the net has seen."""

    major: int = 0
    minor: int = 2
    revision: int = 0
    seen: int = 0

    @property
    def seen_is_int64(self) -> bool:
        """Darknet's rule: ``seen`` is an int64 (size_t) when major·10 + minor >= 2."""
        return (self.major * 10 + self.minor) >= 2 and self.major < 1000 and self.minor < 1000

    @property
    def nbytes(self) -> int:
        """Header size in bytes: 20 with an int64 ``seen``, 16 with an int32."""
        return 20 if self.seen_is_int64 else 16

    def pack(self) -> bytes:
        """The header bytes."""
        head = struct.pack("<iii", self.major, self.minor, self.revision)
        return head + struct.pack("<q" if self.seen_is_int64 else "<i", self.seen)


def conv_value_counts(cfg: DarknetCfg, cutoff: int | None = None) -> list[tuple[int, int]]:
    """(layer index, float count) of each convolution among the first ``cutoff`` layers: biases,
    3·filters more for batch norm, and the kernels."""
    shapes = cfg.shapes()
    n = len(cfg.layers) if cutoff is None else cutoff
    out = []
    c_in = cfg.net.channels
    for i, sec in enumerate(cfg.layers):
        if i >= n:
            break
        if isinstance(sec, ConvSection):
            k = sec.filters * (c_in // sec.groups) * sec.size * sec.size
            out.append((i, sec.filters * (4 if sec.batch_normalize else 1) + k))
        c_in = shapes[i][0]
    return out


def value_count(cfg: DarknetCfg, cutoff: int | None = None) -> int:
    """Float32 values a ``.weights`` file of ``cfg`` (first ``cutoff`` layers) holds after its header."""
    return sum(n for _, n in conv_value_counts(cfg, cutoff))


def expected_bytes(cfg: DarknetCfg, cutoff: int | None = None, header_bytes: int = 20) -> int:
    """File size in bytes for ``cfg``'s first ``cutoff`` layers (all by default)."""
    return header_bytes + 4 * value_count(cfg, cutoff)


def read_header(path: str | os.PathLike[str]) -> tuple[WeightsHeader, int]:
    """The header of ``path`` and its size in bytes (16 or 20)."""
    p = Path(path)
    try:
        with p.open("rb") as f:
            head = f.read(20)
    except OSError as exc:
        raise TwopointError(f"{p}: cannot read the weights ({exc.strerror or exc})") from exc
    if len(head) < 16:
        raise TwopointError(f"{p}: {len(head)} bytes is too short for a Darknet weights header")
    major, minor, revision = struct.unpack("<iii", head[:12])
    h = WeightsHeader(major, minor, revision)
    if h.seen_is_int64:
        if len(head) < 20:
            raise TwopointError(
                f"{p}: {len(head)} bytes is too short for a v{major}.{minor} header"
            )
        seen = struct.unpack("<q", head[12:20])[0]
    else:
        seen = struct.unpack("<i", head[12:16])[0]
    h = WeightsHeader(major, minor, revision, seen)
    return h, h.nbytes


def _prefix_match(cfg: DarknetCfg, n_values: int) -> int | None:
    """The cutoff (layer count) whose weights are exactly ``n_values`` floats, if one exists."""
    total = 0
    for i, n in conv_value_counts(cfg):
        total += n
        if total == n_values:
            return i + 1
    return None


def read_values(
    path: str | os.PathLike[str], cfg: DarknetCfg, cutoff: int | None = None
) -> tuple[WeightsHeader, np.ndarray]:
    """Header and float32 payload of ``path``, refused unless its size is exactly what ``cfg``'s
    first ``cutoff`` layers (all by default) need."""
    p = Path(path)
    header, nhead = read_header(p)
    actual = p.stat().st_size
    want = expected_bytes(cfg, cutoff, nhead)
    if actual != want:
        scope = "all layers" if cutoff is None else f"the first {cutoff} layers"
        hint = ""
        if (actual - nhead) % 4 == 0:
            k = _prefix_match(cfg, (actual - nhead) // 4)
            if k is not None and k != cutoff:
                hint = f"; the size matches the first {k} layers (load with cutoff={k})"
        raise TwopointError(
            f"{p}: {actual} bytes, but {cfg.name} ({scope}) needs {want} bytes "
            f"({nhead}-byte header + 4 x {value_count(cfg, cutoff)} floats){hint}"
        )
    values = np.fromfile(p, dtype="<f4", offset=nhead)
    return header, values


def load_weights(
    net: Darknet, path: str | os.PathLike[str], cutoff: int | None = None
) -> WeightsHeader:
    """Load a ``.weights`` file into ``net`` (its first ``cutoff`` layers when given, as Darknet's
    ``load_weights_upto``; later layers keep their values). Returns the header (``seen``)."""
    header, values = read_values(path, net.cfg, cutoff)
    pos = 0

    def take(t: torch.Tensor) -> None:
        nonlocal pos
        n = t.numel()
        src = torch.from_numpy(values[pos : pos + n].copy()).view_as(t)
        with torch.no_grad():
            t.copy_(src)
        pos += n

    for _, layer in net.conv_layers(cutoff):
        for t in _file_tensors(layer):
            take(t)
    assert pos == values.size
    return header


def _file_tensors(layer: Conv) -> list[torch.Tensor]:
    """The layer's tensors in file order: biases (β), [scales (γ), rolling mean, variance], kernels."""
    if layer.bn is not None:
        bn = layer.bn
        assert bn.running_mean is not None and bn.running_var is not None
        return [bn.bias, bn.weight, bn.running_mean, bn.running_var, layer.conv.weight]
    assert layer.conv.bias is not None
    return [layer.conv.bias, layer.conv.weight]


def weights_bytes(net: Darknet, header: WeightsHeader, cutoff: int | None = None) -> bytes:
    """The ``.weights`` file content for ``net``'s first ``cutoff`` layers (all by default)."""
    parts: list[bytes] = [header.pack()]

    def put(t: torch.Tensor) -> None:
        parts.append(
            t.detach().to("cpu", torch.float32).contiguous().numpy().astype("<f4").tobytes()
        )

    for _, layer in net.conv_layers(cutoff):
        for t in _file_tensors(layer):
            put(t)
    return b"".join(parts)


def save_weights(
    net: Darknet,
    path: str | os.PathLike[str],
    seen: int = 0,
    cutoff: int | None = None,
    major: int = 0,
    minor: int = 2,
    revision: int = 0,
) -> WeightsHeader:
    """Write ``net`` as a Darknet ``.weights`` file (atomically); version 0.2.0 by default, as
    Darknet itself writes (int64 ``seen``). ``cutoff`` writes only the first layers (``partial``)."""
    header = WeightsHeader(major, minor, revision, seen)
    data = weights_bytes(net, header, cutoff)
    with atomic_path(path) as tmp:
        tmp.write_bytes(data)
    return header


def partial(
    cfg: DarknetCfg, weights: str | os.PathLike[str], out: str | os.PathLike[str], cutoff: int
) -> WeightsHeader:
    """Darknet's ``partial`` command: the first ``cutoff`` layers of a full ``weights`` file of
    ``cfg`` written to ``out`` (``seen`` kept), e.g. cutoff 23 for a Darknet-19 backbone."""
    net = Darknet(cfg)
    header = load_weights(net, weights)
    return save_weights(net, out, header.seen, cutoff, header.major, header.minor, header.revision)


def init_from_weights(net: Darknet, path: str | os.PathLike[str]) -> str:
    """Initialise ``net`` from a Darknet file the way training starts: the file's size decides.

    - exactly ``net``'s size: every layer;
    - exactly a prefix of ``net``'s layers (a ``partial`` backbone file): those layers;
    - exactly ``net``'s cfg with another class count (the VOC file for a one-class net): every layer
      but the last convolution, which keeps its fresh initialisation.

    Anything else is refused (one line, the sizes). Returns which of the three it did, in words.
    """
    p = Path(path)
    _, nhead = read_header(p)
    n_values = (p.stat().st_size - nhead) / 4
    cfg = net.cfg
    if n_values == value_count(cfg):
        load_weights(net, p)
        return "all layers"
    k = _prefix_match(cfg, int(n_values)) if n_values == int(n_values) else None
    if k is not None:
        load_weights(net, p, cutoff=k)
        return f"the first {k} layers"
    last = cfg.last_conv_index
    sec = cfg.layers[last]
    assert isinstance(sec, ConvSection)
    c_in = cfg.shapes()[last - 1][0] if last else cfg.net.channels
    per_filter = (4 if sec.batch_normalize else 1) + (c_in // sec.groups) * sec.size * sec.size
    filters = (n_values - value_count(cfg, last)) / per_filter
    region = cfg.region
    per_anchor = filters / region.num  # = coords + 1 + classes
    classes = per_anchor - (region.coords + 1)
    if filters == int(filters) and per_anchor == int(per_anchor) and classes >= 1:
        src = Darknet(cfg.reheaded(int(classes)))
        load_weights(src, p)
        prefix = f"layers.{last}."
        state = {k: v for k, v in src.state_dict().items() if not k.startswith(prefix)}
        net.load_state_dict(state, strict=False)
        return f"all layers but the last convolution (the file's head has {int(classes)} classes)"
    raise TwopointError(
        f"{p}: {p.stat().st_size} bytes fits neither {cfg.name} ({expected_bytes(cfg, None, nhead)} bytes), "
        f"a prefix of its layers, nor its backbone with another class count"
    )


__all__ = [
    "WeightsHeader",
    "conv_value_counts",
    "expected_bytes",
    "init_from_weights",
    "load_weights",
    "partial",
    "read_header",
    "read_values",
    "save_weights",
    "value_count",
    "weights_bytes",
]
