"""The lane cost-map network, top to bottom in one file (nanoGPT's ``model.py`` style).

A camera frame resized to 160x128 (3x128x160 RGB, float in [0, 1]) goes in; the 1x128x160
top-down lane cost map (15 px = 1 m, ego at the bottom centre, cost in [0, 1]) comes out.

The paper's network is Drews et al.'s encoder-decoder without the fully connected bottleneck:

    encoder: ``depth`` stages of [3x3 conv -> BatchNorm -> ReLU] x ``convs`` -> 2x2 average pool,
             channels ``channels * 2**i`` capped at ``max_channels``;
    decoder: ``depth`` stages of 4x4 stride-2 ConvTranspose2d (deconvolution) -> BatchNorm ->
             LeakyReLU(0.1), mirroring the encoder's channels (with plain ReLUs the few channels
             of the last stages die inside the lane and the predicted trough comes out flat:
             a constant sigmoid(bias) whose argmin lands anywhere);
    head:    3x3 conv to one channel -> sigmoid.

Nothing is fully connected: the 128x160 input reaches an (128/2**depth)x(160/2**depth) feature map
and is upsampled back, so the input size must be divisible by ``2**depth``. The module knows nothing
of Lightning (``twopoint.models.lanecost.module`` trains it); ``parameter_count`` and ``flops``
report its size.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import torch
from torch import nn

HEIGHT = 128  # px, input and output rows
WIDTH = 160  # px, input and output columns


@dataclass
class LaneCostConfig:
    """Shape of the network: the channels of the first stage, the number of stages, convs per stage."""

    channels: int = 8  # first encoder stage; doubles per stage up to max_channels
    depth: int = 5  # encoder stages (each halves the resolution) = decoder stages
    convs: int = 1  # 3x3 convolutions per encoder stage
    max_channels: int = 64
    batch_norm: bool = True
    bilinear_init: bool = False  # deconvolutions start as bilinear 2x upsampling (FCN-style)
    decoder_slope: float = (
        0.1  # LeakyReLU slope in the decoder (0: ReLU; dead units flatten the trough)
    )

    def stage_channels(self) -> list[int]:
        """Output channels of each encoder stage."""
        return [min(self.channels * 2**i, self.max_channels) for i in range(self.depth)]


def _conv_block(c_in: int, c_out: int, batch_norm: bool) -> list[nn.Module]:
    """3x3 convolution (same size) -> optional BatchNorm -> ReLU."""
    layers: list[nn.Module] = [nn.Conv2d(c_in, c_out, 3, padding=1, bias=not batch_norm)]
    if batch_norm:
        layers.append(nn.BatchNorm2d(c_out))
    layers.append(nn.ReLU(inplace=True))
    return layers


def _deconv_block(c_in: int, c_out: int, batch_norm: bool, slope: float) -> list[nn.Module]:
    """4x4 stride-2 transposed convolution (doubles H and W) -> optional BatchNorm -> LeakyReLU."""
    layers: list[nn.Module] = [
        nn.ConvTranspose2d(c_in, c_out, 4, stride=2, padding=1, bias=not batch_norm)
    ]
    if batch_norm:
        layers.append(nn.BatchNorm2d(c_out))
    layers.append(nn.LeakyReLU(slope, inplace=True) if slope > 0 else nn.ReLU(inplace=True))
    return layers


def _init_bilinear(deconv: nn.ConvTranspose2d) -> None:
    """Weights of a 4x4 stride-2 deconvolution set to bilinear 2x upsampling of input channel
    ``i % c_in`` into output channel ``i`` (Long et al.'s FCN initialisation), plus a little
    noise so the channels that share an input can diverge."""
    c_in, c_out, k, _ = deconv.weight.shape
    f = (k + 1) // 2
    centre = f - 1 if k % 2 == 1 else f - 0.5
    og = torch.arange(k, dtype=torch.float32)
    filt1 = 1 - (og - centre).abs() / f
    kernel = filt1[:, None] * filt1[None, :]
    with torch.no_grad():
        w = torch.randn_like(deconv.weight) * 0.01
        for o in range(c_out):
            w[o % c_in, o] += kernel
        deconv.weight.copy_(w)
        if deconv.bias is not None:
            deconv.bias.zero_()


class LaneCostNet(nn.Module):
    """Encoder-decoder: (B, 3, 128, 160) RGB in [0, 1] -> (B, 1, 128, 160) cost in [0, 1]."""

    def __init__(self, config: LaneCostConfig | None = None) -> None:
        super().__init__()
        self.config = config or LaneCostConfig()
        cfg = self.config
        if cfg.depth < 1 or HEIGHT % 2**cfg.depth or WIDTH % 2**cfg.depth:
            raise ValueError(f"depth={cfg.depth}: 128x160 must be divisible by 2**depth")
        chans = cfg.stage_channels()

        enc: list[nn.Module] = []
        c_prev = 3
        for c in chans:
            for k in range(cfg.convs):
                enc += _conv_block(c_prev if k == 0 else c, c, cfg.batch_norm)
            enc.append(nn.AvgPool2d(2))
            c_prev = c
        self.encoder = nn.Sequential(*enc)

        dec: list[nn.Module] = []
        outs = [*reversed(chans[:-1]), max(chans[0] // 2, 4)]
        for c in outs:
            dec += _deconv_block(c_prev, c, cfg.batch_norm, cfg.decoder_slope)
            c_prev = c
        self.decoder = nn.Sequential(*dec)
        self.head = nn.Conv2d(c_prev, 1, 3, padding=1)
        if cfg.bilinear_init:
            for m in self.decoder:
                if isinstance(m, nn.ConvTranspose2d):
                    _init_bilinear(m)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """Cost map (B, 1, H, W) in [0, 1] of a batch of RGB frames (B, 3, H, W) in [0, 1]."""
        return torch.sigmoid(self.head(self.decoder(self.encoder(x))))


# ----- size -----------------------------------------------------------------------------------------
def parameter_count(net: nn.Module) -> int:
    """Number of trainable parameters."""
    return sum(p.numel() for p in net.parameters() if p.requires_grad)


def flops(net: nn.Module, batch: int = 1) -> int:
    """Forward FLOPs of one batch of 3x128x160 frames (a multiply-add counts 2), from
    ``torch.utils.flop_counter.FlopCounterMode`` (convolutions and matmuls; pooling, BatchNorm and
    activations, a few per cent, are not counted)."""
    from torch.utils.flop_counter import FlopCounterMode

    was_training = net.training
    net.eval()
    x = torch.zeros(batch, 3, HEIGHT, WIDTH)
    with torch.no_grad(), FlopCounterMode(display=False) as counter:
        net(x)
    net.train(was_training)
    return int(counter.get_total_flops())


def describe(config: LaneCostConfig | None = None) -> dict[str, object]:
    """The config with its parameter count and forward GFLOPs per frame."""
    net = LaneCostNet(config)
    return {
        **asdict(net.config),
        "parameters": parameter_count(net),
        "gflops_per_frame": flops(net) / 1e9,
    }


if __name__ == "__main__":
    print(describe())
