"""The modular navigator's perception: a small U-Net from RGB to segmentation and depth.

The paper's CNN (:mod:`eqa.models.cnn`) is kept as it is for the rows it feeds; its encoder is
deliberately tiny (8 to 32 channels) and its decoder exists only for pretraining, so its
segmentation is too poor to map objects with (val mIoU 0.06 on the shipped checkpoint). This
network is what the modular navigator sees with instead: four stride-2 stages of two 3x3
convolutions (16, 32, 64, 96 channels, BatchNorm, ReLU), a decoder that upsamples and adds the
skip connections (one 3x3 refinement at 1/4 resolution), and the same three heads as the
multitask CNN (semantic logits, depth in metres, RGB), predicting at ``1 / OUTPUT_STRIDE`` of the
input, so that it trains with the same losses, data and metrics (``eqa train perception``).

With ``context`` the deepest stage also gets the whole frame's mean features and each row's
height in the frame (a 1x1 convolution of both, added to its lateral). Without it a pixel sees
about 90 px of the 160 px frame, so a bare wall up close looks like a wall across a room
(``bench/perception_depth.py``); a frame's bottom rows showing floor or not, and the row a pixel
is on, are what tell the two apart.

``stages`` sets the encoder's channels and ``width`` the decoder's (a wider network sees small
objects better and costs more per frame), and ``bf16`` computes in bfloat16 (autocast,
weights kept in float32; outputs in float32): on a CPU with AVX-512 BF16 it trains 1.4x (these
channels) to 1.9x (twice as wide) and infers 1.9x faster than float32
(``bench/perception_speed.py``, ``docs/BENCHMARKS.md``). A network computes the same
way in training and in use: its checkpoint's config rebuilds it
(:func:`eqa.models.checkpoint.load_perception`).
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import nn

from eqa.models.cnn import OUTPUT_STRIDE

STAGES = (16, 32, 64, 96)


def _stage(c_in: int, c_out: int) -> nn.Sequential:
    return nn.Sequential(
        nn.Conv2d(c_in, c_out, 3, stride=2, padding=1, bias=False),
        nn.BatchNorm2d(c_out),
        nn.ReLU(inplace=True),
        nn.Conv2d(c_out, c_out, 3, padding=1, bias=False),
        nn.BatchNorm2d(c_out),
        nn.ReLU(inplace=True),
    )


class PerceptionNet(nn.Module):
    """RGB (B, 3, H, W) in [0, 1] -> seg logits, depth and RGB at (H, W) / OUTPUT_STRIDE."""

    def __init__(
        self,
        n_classes: int,
        width: int = 32,
        context: bool = False,
        stages: tuple[int, ...] = STAGES,
        bf16: bool = False,
    ):
        """Heads predict ``n_classes`` semantic classes, depth and RGB; the rest: above."""
        super().__init__()
        if len(stages) != len(STAGES):
            raise ValueError(f"stages must give {len(STAGES)} channel counts, got {stages!r}")
        self.bf16 = bf16
        chans = (3, *stages)
        pairs = zip(chans[:-1], chans[1:], strict=True)
        self.stages = nn.ModuleList(_stage(a, b) for a, b in pairs)
        self.lateral = nn.ModuleList(nn.Conv2d(c, width, 1) for c in stages)
        self.context = nn.Conv2d(stages[-1] + 1, width, 1) if context else None
        self.refine = nn.Sequential(
            nn.Conv2d(width, width, 3, padding=1, bias=False),
            nn.BatchNorm2d(width),
            nn.ReLU(inplace=True),
        )
        self.seg = nn.Conv2d(width, n_classes, 1)
        self.depth = nn.Conv2d(width, 1, 1)
        self.rgb = nn.Conv2d(width, 3, 1)

    def forward(self, rgb: torch.Tensor) -> dict[str, torch.Tensor]:
        """Seg logits (B, K, h, w), depth (B, h, w) and RGB (B, 3, h, w), in float32."""
        if self.bf16:
            with torch.autocast(rgb.device.type, dtype=torch.bfloat16):
                out = self._forward(rgb)
            return {k: v.float() for k, v in out.items()}
        return self._forward(rgb)

    def _forward(self, rgb: torch.Tensor) -> dict[str, torch.Tensor]:
        h, w = rgb.shape[-2] // OUTPUT_STRIDE, rgb.shape[-1] // OUTPUT_STRIDE
        maps, x = [], rgb
        for stage in self.stages:
            x = stage(x)
            maps.append(x)
        y = self.lateral[-1](maps[-1])
        if self.context is not None:
            deep = maps[-1]
            b, _, rows, cols = deep.shape
            mean = deep.mean(dim=(2, 3), keepdim=True).expand(-1, -1, rows, cols)
            row = torch.linspace(-1.0, 1.0, rows, dtype=deep.dtype, device=deep.device)
            row = row.view(1, 1, rows, 1).expand(b, 1, rows, cols)
            y = y + self.context(torch.cat([mean, row], dim=1))
        for k in (2, 1, 0):
            if k == 0:  # refine at 1/4 (a 3x3 convolution at 1/2 would cost most of the net)
                y = self.refine(y)
            m = maps[k]
            y = F.interpolate(y, size=m.shape[-2:], mode="bilinear", align_corners=False)
            y = y + self.lateral[k](m)
        if y.shape[-2:] != (h, w):
            y = F.interpolate(y, size=(h, w), mode="bilinear", align_corners=False)
        return {
            "seg": self.seg(y),
            "depth": F.softplus(self.depth(y)).squeeze(1),
            "rgb": torch.sigmoid(self.rgb(y)),
        }


class FlipAverage(nn.Module):
    """A perception network's outputs averaged with those of the mirrored frame.

    The frame and its left-right mirror run as one batch; the mirror's outputs are flipped
    back (an output column covers whole input columns, since the width is a multiple of
    ``OUTPUT_STRIDE``) and averaged with the frame's: segmentation logits, depth and RGB.
    Test-time augmentation at twice the network's cost per frame.
    """

    def __init__(self, model: nn.Module):
        super().__init__()
        self.model = model

    def forward(self, rgb: torch.Tensor) -> dict[str, torch.Tensor]:
        """The wrapped network's outputs, each the mean over the frame and its mirror."""
        if rgb.shape[-1] % OUTPUT_STRIDE:
            raise ValueError(f"frame width {rgb.shape[-1]} is not a multiple of {OUTPUT_STRIDE}")
        n = rgb.shape[0]
        out = self.model(torch.cat([rgb, rgb.flip(-1)]))
        return {k: (v[:n] + v[n:].flip(-1)) / 2 for k, v in out.items()}
