"""Darknet ``.cfg`` text parsed into typed sections, and written back.

A cfg is ``[section]`` headers followed by ``key=value`` lines; ``#`` and ``;`` start comments. The
first section is ``[net]`` (input size, training hyper-parameters); every later section is one layer,
numbered from 0 as Darknet numbers them (``route`` offsets and ``partial`` cut-offs count these
indices, maxpools and routes included). The sections this package builds are ``convolutional``,
``maxpool``, ``route``, ``reorg`` and ``region``; any other section type is refused.

Keys this module does not model are kept, in order, in each section's ``extra`` and written back by
:func:`to_text`, so a cfg survives a read-write round trip. Shapes are (channels, height, width) in
pixels of the layer's output grid.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, replace
from importlib import resources
from pathlib import Path

from twopoint.errors import TwopointError

#: The cfg files shipped with the package (``models/yolov2/cfgs/<name>.cfg``).
BUILTIN_CFGS = ("yolov2-voc", "yolov2-tiny-voc")


@dataclass(frozen=True)
class NetSection:
    """``[net]``: input size in pixels (width, height multiples of 32 for these nets), channels, and
    the training recipe as Darknet reads it (lr per image batch, momentum, L2 decay, HSV jitter)."""

    width: int = 416
    height: int = 416
    channels: int = 3
    batch: int = 1
    subdivisions: int = 1
    momentum: float = 0.9
    decay: float = 0.0005
    learning_rate: float = 0.001
    burn_in: int = 0
    max_batches: int = 0
    policy: str = "constant"
    steps: tuple[float, ...] = ()
    scales: tuple[float, ...] = ()
    angle: float = 0.0
    saturation: float = 1.0
    exposure: float = 1.0
    hue: float = 0.0
    extra: tuple[tuple[str, str], ...] = ()


@dataclass(frozen=True)
class ConvSection:
    """``[convolutional]``: ``filters`` output channels, ``size`` x ``size`` kernel, ``stride``;
    ``pad=1`` means a padding of ``size // 2`` pixels (else ``padding``); ``batch_normalize`` puts a
    batch norm (without conv bias) after it; activation ``leaky`` (slope 0.1) or ``linear``."""

    filters: int = 1
    size: int = 1
    stride: int = 1
    pad: int = 0
    padding: int = 0
    groups: int = 1
    batch_normalize: int = 0
    activation: str = "logistic"
    extra: tuple[tuple[str, str], ...] = ()

    @property
    def pad_px(self) -> int:
        """The zero padding on each side, pixels (Darknet: ``size/2`` when ``pad`` is set)."""
        return self.size // 2 if self.pad else self.padding


@dataclass(frozen=True)
class MaxpoolSection:
    """``[maxpool]``: window ``size``, ``stride``; ``padding`` (default ``size - 1``) is the TOTAL
    padding, ``padding // 2`` of it before the first row and column (Darknet's ``-pad/2`` offset)."""

    size: int = 1
    stride: int = 1
    padding: int | None = None
    extra: tuple[tuple[str, str], ...] = ()

    @property
    def pad_total(self) -> int:
        """Total padding, pixels (``size - 1`` unless the cfg says otherwise)."""
        return self.size - 1 if self.padding is None else self.padding


@dataclass(frozen=True)
class RouteSection:
    """``[route]``: concatenate (along channels) the outputs of ``layers``; negative entries count
    back from this layer, as written in the cfg."""

    layers: tuple[int, ...] = ()
    extra: tuple[tuple[str, str], ...] = ()

    def absolute(self, index: int) -> tuple[int, ...]:
        """The source layer indices for this route at layer ``index``."""
        return tuple(i + index if i < 0 else i for i in self.layers)


@dataclass(frozen=True)
class ReorgSection:
    """``[reorg]``: Darknet's reorg with ``stride`` (C, H, W) -> (C·s², H/s, W/s), in Darknet's own
    channel order (:func:`twopoint.models.yolov2.darknet.reorg`)."""

    stride: int = 2
    reverse: int = 0
    extra: tuple[tuple[str, str], ...] = ()


@dataclass(frozen=True)
class RegionSection:
    """``[region]``: the YOLOv2 head. ``anchors`` are (w, h) pairs in grid cells; ``num`` anchors per
    cell, ``classes``, ``coords`` (4); loss scales and ``thresh`` (the no-object IoU limit)."""

    anchors: tuple[float, ...] = ()
    classes: int = 20
    coords: int = 4
    num: int = 1
    softmax: int = 0
    jitter: float = 0.2
    rescore: int = 0
    object_scale: float = 1.0
    noobject_scale: float = 1.0
    class_scale: float = 1.0
    coord_scale: float = 1.0
    thresh: float = 0.5
    bias_match: int = 0
    absolute: int = 0
    random: int = 0
    extra: tuple[tuple[str, str], ...] = ()

    @property
    def anchor_pairs(self) -> tuple[tuple[float, float], ...]:
        """The anchors as ``num`` (w, h) pairs, grid cells."""
        a = self.anchors
        return tuple((a[2 * i], a[2 * i + 1]) for i in range(len(a) // 2))


Section = ConvSection | MaxpoolSection | RouteSection | ReorgSection | RegionSection

_SECTIONS: dict[str, type] = {
    "net": NetSection,
    "network": NetSection,
    "convolutional": ConvSection,
    "conv": ConvSection,
    "maxpool": MaxpoolSection,
    "max": MaxpoolSection,
    "route": RouteSection,
    "reorg": ReorgSection,
    "region": RegionSection,
}
_NAMES = {
    NetSection: "net",
    ConvSection: "convolutional",
    MaxpoolSection: "maxpool",
    RouteSection: "route",
    ReorgSection: "reorg",
    RegionSection: "region",
}


@dataclass(frozen=True)
class DarknetCfg:
    """A parsed cfg: the ``[net]`` options and the layers in Darknet's order."""

    net: NetSection
    layers: tuple[Section, ...]
    name: str = "darknet"

    @property
    def region(self) -> RegionSection:
        """The final ``[region]`` layer (the head's anchors, classes and loss scales)."""
        if not self.layers or not isinstance(self.layers[-1], RegionSection):
            raise TwopointError(f"{self.name}: the last section is not [region]")
        return self.layers[-1]

    @property
    def last_conv_index(self) -> int:
        """Layer index of the last convolution (the one re-heading replaces)."""
        convs = [i for i, s in enumerate(self.layers) if isinstance(s, ConvSection)]
        if not convs:
            raise TwopointError(f"{self.name}: no [convolutional] layer")
        return convs[-1]

    def with_size(self, width: int, height: int) -> DarknetCfg:
        """This cfg at another input size, pixels; both must be positive multiples of 32."""
        for what, v in (("width", width), ("height", height)):
            if v <= 0 or v % 32:
                raise TwopointError(f"{self.name}: {what}={v} is not a positive multiple of 32")
        return replace(self, net=replace(self.net, width=width, height=height))

    def reheaded(self, classes: int) -> DarknetCfg:
        """This cfg with the last convolution sized for ``classes``: filters = num·(5 + classes),
        and ``[region] classes`` set; every other layer is unchanged (the backbone keeps its weights)."""
        if classes < 1:
            raise TwopointError(f"{self.name}: classes={classes} must be at least 1")
        region = self.region
        last = self.last_conv_index
        conv = self.layers[last]
        assert isinstance(conv, ConvSection)
        filters = region.num * (region.coords + 1 + classes)
        layers = list(self.layers)
        layers[last] = replace(conv, filters=filters)
        layers[-1] = replace(region, classes=classes)
        return replace(self, layers=tuple(layers))

    def shapes(self) -> list[tuple[int, int, int]]:
        """Each layer's output shape (channels, height, width), from the net's input size.

        Raises TwopointError for a route of mismatched grids, a reorg of a size the stride does not
        divide, or a region whose input channels are not num·(coords + 1 + classes).
        """
        return infer_shapes(self)


def _split_list(v: str) -> list[str]:
    return [p.strip() for p in v.split(",") if p.strip()]


def _convert(cls: type, key: str, value: str, where: str) -> object:
    types = {f.name: f.type for f in dataclasses.fields(cls)}
    t = types[key]
    try:
        if t in ("int", "int | None"):
            return int(float(value)) if "." in value else int(value)
        if t == "float":
            return float(value)
        if t == "str":
            return value
        if t == "tuple[float, ...]":
            return tuple(float(p) for p in _split_list(value))
        if t == "tuple[int, ...]":
            return tuple(int(p) for p in _split_list(value))
    except ValueError as exc:
        raise TwopointError(f"{where}: {key}={value!r} is not a valid {t}") from exc
    raise AssertionError(f"unhandled field type {t}")  # pragma: no cover


def _build(kind: str, items: list[tuple[str, str]], where: str) -> NetSection | Section:
    cls = _SECTIONS[kind]
    known = {f.name for f in dataclasses.fields(cls)} - {"extra"}
    kwargs: dict[str, object] = {}
    extra: list[tuple[str, str]] = []
    for key, value in items:
        if key in known:
            kwargs[key] = _convert(cls, key, value, where)
        else:
            extra.append((key, value))
    if cls is MaxpoolSection and "size" not in kwargs:
        kwargs["size"] = kwargs.get("stride", 1)  # Darknet: size defaults to the stride
    return cls(**kwargs, extra=tuple(extra))  # type: ignore[no-any-return]


def parse_cfg(
    text: str, name: str = "darknet", width: int | None = None, height: int | None = None
) -> DarknetCfg:
    """Parse Darknet cfg ``text``; ``width``/``height`` (pixels, multiples of 32) override ``[net]``.

    Raises TwopointError (one line, naming ``name`` and the line number) for a key outside a
    section, an unknown section type, a missing or misplaced ``[net]``, or an unparsable value.
    """
    blocks: list[tuple[str, list[tuple[str, str]], int]] = []
    for lineno, raw in enumerate(text.splitlines(), start=1):
        line = raw.split("#", 1)[0].split(";", 1)[0].strip()
        if not line:
            continue
        if line.startswith("["):
            if not line.endswith("]"):
                raise TwopointError(f"{name}:{lineno}: malformed section header {line!r}")
            kind = line[1:-1].strip().lower()
            if kind not in _SECTIONS:
                raise TwopointError(
                    f"{name}:{lineno}: unsupported section [{kind}] (this build knows "
                    "net, convolutional, maxpool, route, reorg, region)"
                )
            blocks.append((kind, [], lineno))
            continue
        if "=" not in line:
            raise TwopointError(f"{name}:{lineno}: expected key=value, got {line!r}")
        if not blocks:
            raise TwopointError(f"{name}:{lineno}: key=value before the first [section]")
        key, value = (p.strip() for p in line.split("=", 1))
        blocks[-1][1].append((key, value))
    if not blocks or _SECTIONS[blocks[0][0]] is not NetSection:
        raise TwopointError(f"{name}: the first section must be [net]")
    net = _build(blocks[0][0], blocks[0][1], f"{name}:{blocks[0][2]}")
    assert isinstance(net, NetSection)
    layers: list[Section] = []
    for kind, items, lineno in blocks[1:]:
        if _SECTIONS[kind] is NetSection:
            raise TwopointError(f"{name}:{lineno}: a second [net] section")
        s = _build(kind, items, f"{name}:{lineno}")
        layers.append(s)  # type: ignore[arg-type]
    cfg = DarknetCfg(net=net, layers=tuple(layers), name=name)
    if width is not None or height is not None:
        cfg = cfg.with_size(width or net.width, height or net.height)
    return cfg


def load_cfg(
    name_or_path: str | Path, width: int | None = None, height: int | None = None
) -> DarknetCfg:
    """A shipped cfg by name (``yolov2-voc``, ``yolov2-tiny-voc``) or a ``.cfg`` file path, with an
    optional input-size override (pixels, multiples of 32)."""
    s = str(name_or_path)
    if s in BUILTIN_CFGS:
        text = resources.files("twopoint.models.yolov2").joinpath(f"cfgs/{s}.cfg").read_text()
        return parse_cfg(text, name=s, width=width, height=height)
    path = Path(s)
    try:
        text = path.read_text()
    except OSError as exc:
        raise TwopointError(
            f"{s}: cannot read the cfg ({exc.strerror or exc}); built-in cfgs: {', '.join(BUILTIN_CFGS)}"
        ) from exc
    return parse_cfg(text, name=path.stem, width=width, height=height)


def _fmt(v: object) -> str:
    if isinstance(v, tuple):
        return ",".join(_fmt(x) for x in v)
    if isinstance(v, float):
        return repr(v) if v != int(v) else str(int(v))
    return str(v)


def to_text(cfg: DarknetCfg) -> str:
    """The cfg as Darknet cfg text: every modelled field, defaults included (Darknet's parser has
    defaults of its own, e.g. ``decay`` 0.0001 where ours is 0.0005, so an omitted field would
    change the recipe), then the section's unmodelled keys. Only unset values (None, an empty
    list such as a constant policy's ``steps``) are left out."""
    out: list[str] = []
    for sec in (cfg.net, *cfg.layers):
        cls = type(sec)
        out.append(f"[{_NAMES[cls]}]")
        for f in dataclasses.fields(cls):
            if f.name == "extra":
                continue
            v = getattr(sec, f.name)
            if v is None or v == ():
                continue
            out.append(f"{f.name}={_fmt(v)}")
        out.extend(f"{k}={v}" for k, v in sec.extra)
        out.append("")
    return "\n".join(out)


def infer_shapes(cfg: DarknetCfg) -> list[tuple[int, int, int]]:
    """Output (channels, height, width) of each layer, Darknet's size arithmetic (see the sections)."""
    c, h, w = cfg.net.channels, cfg.net.height, cfg.net.width
    shapes: list[tuple[int, int, int]] = []
    for i, s in enumerate(cfg.layers):
        where = f"{cfg.name}: layer {i} [{_NAMES[type(s)]}]"
        if isinstance(s, ConvSection):
            if c % s.groups:
                raise TwopointError(
                    f"{where}: {c} input channels not divisible by groups={s.groups}"
                )
            h = (h + 2 * s.pad_px - s.size) // s.stride + 1
            w = (w + 2 * s.pad_px - s.size) // s.stride + 1
            c = s.filters
        elif isinstance(s, MaxpoolSection):
            h = (h + s.pad_total - s.size) // s.stride + 1
            w = (w + s.pad_total - s.size) // s.stride + 1
        elif isinstance(s, RouteSection):
            src = s.absolute(i)
            if not src or any(j < 0 or j >= i for j in src):
                raise TwopointError(f"{where}: layers={s.layers} must name earlier layers")
            c0, h, w = shapes[src[0]]
            c = c0
            for j in src[1:]:
                cj, hj, wj = shapes[j]
                if (hj, wj) != (h, w):
                    raise TwopointError(
                        f"{where}: layer {j} is {hj}x{wj}, layer {src[0]} is {h}x{w}; cannot concatenate"
                    )
                c += cj
        elif isinstance(s, ReorgSection):
            st = s.stride
            if s.reverse:
                if c % (st * st):
                    raise TwopointError(f"{where}: {c} channels not divisible by stride²={st * st}")
                c, h, w = c // (st * st), h * st, w * st
            else:
                if h % st or w % st:
                    raise TwopointError(f"{where}: {h}x{w} not divisible by stride={st}")
                c, h, w = c * st * st, h // st, w // st
        elif isinstance(s, RegionSection):
            want = s.num * (s.coords + 1 + s.classes)
            if c != want:
                raise TwopointError(
                    f"{where}: input has {c} channels, num·(coords+1+classes) = {want}"
                )
            if len(s.anchors) != 2 * s.num:
                raise TwopointError(f"{where}: {len(s.anchors)} anchor values for num={s.num}")
        if h <= 0 or w <= 0:
            raise TwopointError(f"{where}: the input is too small (output {h}x{w})")
        shapes.append((c, h, w))
    return shapes


__all__ = [
    "BUILTIN_CFGS",
    "ConvSection",
    "DarknetCfg",
    "MaxpoolSection",
    "NetSection",
    "RegionSection",
    "ReorgSection",
    "RouteSection",
    "Section",
    "infer_shapes",
    "load_cfg",
    "parse_cfg",
    "to_text",
]
