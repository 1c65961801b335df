"""The paper's CNN and its multitask encoder-decoder (segmentation, depth, RGB).

Encoder: four blocks of [5x5 conv (no padding), BatchNorm, ReLU, 2x2 max-pool], channels
3 -> 8 -> 16 -> 32 -> 32 (the EQA release); a 224 px frame gives 32 x 10 x 10 = 3200 features,
a 128 px one 32 x 4 x 4 = 512. Decoder: a 1x1 conv to a wider map, then bilinear upsampling
stages with skip connections from blocks 2 and 3 (as in habitat-lab's port), and three heads:
semantic logits over the object categories, depth (m) and RGB in [0, 1]. The heads predict at
``1 / OUTPUT_STRIDE`` of the input resolution (targets are downsampled to match): decoding at
full resolution made pretraining 15x slower on a CPU for the same encoder.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import nn

CHANNELS = (3, 8, 16, 32, 32)
OUTPUT_STRIDE = 2


def _block(c_in: int, c_out: int) -> nn.Sequential:
    return nn.Sequential(
        nn.Conv2d(c_in, c_out, 5), nn.BatchNorm2d(c_out), nn.ReLU(inplace=True), nn.MaxPool2d(2)
    )


class Encoder(nn.Module):
    """The four conv blocks; ``forward`` returns the flattened features (B, C*H*W)."""

    def __init__(self):
        """Build the four blocks of CHANNELS."""
        super().__init__()
        self.blocks = nn.ModuleList(
            _block(a, b) for a, b in zip(CHANNELS[:-1], CHANNELS[1:], strict=True)
        )

    def feature_maps(self, rgb: torch.Tensor) -> list[torch.Tensor]:
        """Output of every block for ``rgb`` (B, 3, H, W) in [0, 1]."""
        maps, x = [], rgb
        for block in self.blocks:
            x = block(x)
            maps.append(x)
        return maps

    def forward(self, rgb: torch.Tensor) -> torch.Tensor:
        """(B, 3, H, W) in [0, 1] -> (B, feature_dim)."""
        return self.feature_maps(rgb)[-1].flatten(1)

    @staticmethod
    def feature_dim(image_size: int) -> int:
        """Length of the feature vector for a square ``image_size`` input."""
        s = image_size
        for _ in CHANNELS[1:]:
            s = (s - 4) // 2
        if s < 1:
            raise ValueError(f"image size {image_size} is too small for four 5x5 conv blocks")
        return CHANNELS[-1] * s * s


class MultitaskCNN(nn.Module):
    """Encoder + decoder with segmentation, depth and RGB heads (pretraining only)."""

    def __init__(self, n_classes: int, width: int = 32):
        """Heads predict ``n_classes`` semantic classes, depth and RGB."""
        super().__init__()
        self.encoder = Encoder()
        self.bottleneck = nn.Sequential(nn.Conv2d(CHANNELS[-1], width, 1), nn.ReLU(inplace=True))
        self.skip3 = nn.Conv2d(CHANNELS[3], width, 1)
        self.skip2 = nn.Conv2d(CHANNELS[2], width, 1)
        self.refine = nn.Sequential(nn.Conv2d(width, width, 3, padding=1), nn.ReLU(inplace=True))
        self.seg = nn.Conv2d(width, n_classes, 1)
        self.depth = nn.Conv2d(width, 1, 1)
        self.rgb = nn.Conv2d(width, 3, 1)

    def forward(self, rgb: torch.Tensor) -> dict[str, torch.Tensor]:
        """(B, 3, H, W) -> seg logits (B, K, h, w), depth (B, h, w), rgb (B, 3, h, w).

        (h, w) = (H, W) // OUTPUT_STRIDE.
        """
        h, w = rgb.shape[-2] // OUTPUT_STRIDE, rgb.shape[-1] // OUTPUT_STRIDE
        _, m2, m3, m4 = self.encoder.feature_maps(rgb)
        x = self.bottleneck(m4)
        x = F.interpolate(x, size=m3.shape[-2:], mode="bilinear", align_corners=False) + self.skip3(
            m3
        )
        x = F.interpolate(x, size=m2.shape[-2:], mode="bilinear", align_corners=False) + self.skip2(
            m2
        )
        x = self.refine(x)
        x = F.interpolate(x, size=(h, w), mode="bilinear", align_corners=False)
        return {
            "seg": self.seg(x),
            "depth": self.depth(x).squeeze(1),
            "rgb": torch.sigmoid(self.rgb(x)),
        }


class Max2x2(nn.Module):
    """``nn.MaxPool2d(2)`` as the largest of four strided views.

    The same values, and on a CPU 3-4x faster on channels-last maps, where the pooling took a
    fifth of the encoder's time.
    """

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """(..., H, W) -> (..., H // 2, W // 2)."""
        x = x[..., : x.shape[-2] // 2 * 2, : x.shape[-1] // 2 * 2]
        top = torch.maximum(x[..., 0::2, 0::2], x[..., 0::2, 1::2])
        return torch.maximum(top, torch.maximum(x[..., 1::2, 0::2], x[..., 1::2, 1::2]))


def _is_max2x2(m: nn.Module) -> bool:
    """Whether ``m`` is a plain ``nn.MaxPool2d(2)``, which :class:`Max2x2` computes exactly."""
    if not isinstance(m, nn.MaxPool2d) or m.ceil_mode or m.return_indices:
        return False
    pair = lambda v: tuple(v) if isinstance(v, tuple | list) else (v, v)  # noqa: E731
    return (pair(m.kernel_size), pair(m.stride), pair(m.padding), pair(m.dilation)) == (
        (2, 2), (2, 2), (0, 0), (1, 1))  # fmt: skip


def inference_encoder(encoder: Encoder) -> nn.Module:
    """A copy of a frozen ``encoder`` for inference, 2-3x faster on a CPU.

    BatchNorm is folded into the convolutions, memory is channels-last and the 2x2 pooling is
    :class:`Max2x2`; features agree with the original to ~1e-5.
    """
    import copy

    from torch.fx.experimental.optimization import fuse

    enc = fuse(copy.deepcopy(encoder).eval())
    for parent in list(enc.modules()):
        for name, child in list(parent.named_children()):
            if _is_max2x2(child):
                setattr(parent, name, Max2x2())
    return enc.to(memory_format=torch.channels_last)


@torch.inference_mode()
def encode_rgb(encoder: nn.Module, rgb, batch: int = 8) -> torch.Tensor:
    """Features (N, D) of uint8 frames (N, H, W, 3) (a numpy array or tensor).

    Frames go through the encoder ``batch`` at a time: on a CPU 4-8 frames a call are the
    fastest (64 at once took 1.7x as long a frame, their feature maps no longer in cache), and
    the features do not depend on it.
    """
    x = torch.as_tensor(rgb)
    out = []
    for i in range(0, len(x), batch):
        # (N, H, W, 3) viewed as (N, 3, H, W) is already channels-last memory.
        out.append(encoder(x[i : i + batch].permute(0, 3, 1, 2).float().div_(255.0)))
    return torch.cat(out) if out else torch.zeros(0)
