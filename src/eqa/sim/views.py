"""Pictures for people: labelled RGB / depth / semantic triples and top-down maps with the agent."""

from __future__ import annotations

import os

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from eqa.house.catalog import SEMANTIC_NAMES  # noqa: E402
from eqa.house.model import House  # noqa: E402
from eqa.house.topdown import draw_house, save_figure  # noqa: E402
from eqa.sim.render import FAR, Frame  # noqa: E402


def id_colors(ids: np.ndarray, seed: int = 7) -> np.ndarray:
    """A fixed pseudo-random colour per id (0 stays black): (H, W) int -> (H, W, 3) uint8."""
    rng = np.random.default_rng(seed)
    lut = rng.integers(40, 256, size=(int(ids.max(initial=0)) + 1, 3)).astype(np.uint8)
    lut[0] = 0
    return lut[ids]


def save_triple(frame: Frame, out: str | os.PathLike, title: str = "") -> None:
    """Write RGB, depth and semantic (object categories, labelled) side by side as a PNG."""
    fig, axes = plt.subplots(1, 3, figsize=(12, 4.6))
    axes[0].imshow(frame.rgb)
    axes[0].set_title("RGB")
    depth = np.where(frame.depth >= FAR, np.nan, frame.depth)
    im = axes[1].imshow(depth, cmap="viridis")
    axes[1].set_title("depth (m)")
    fig.colorbar(im, ax=axes[1], fraction=0.046, pad=0.02)
    axes[2].imshow(id_colors(frame.category))
    axes[2].set_title("semantic: object category")
    # Label each category near the middle of its largest visible area.
    h, w = frame.category.shape
    for cat in np.unique(frame.category):
        mask = frame.category == cat
        if cat == 0 or mask.sum() < 0.004 * h * w:
            continue
        ys, xs = np.nonzero(mask)
        k = np.argmin((ys - ys.mean()) ** 2 + (xs - xs.mean()) ** 2)
        axes[2].text(
            xs[k],
            ys[k],
            SEMANTIC_NAMES[cat].replace("_", " "),
            fontsize=7,
            ha="center",
            va="center",
            color="white",
            bbox={"facecolor": "black", "alpha": 0.55, "pad": 1, "linewidth": 0},
        )
    for ax in axes:
        ax.set_xticks([])
        ax.set_yticks([])
    if title:
        fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    save_figure(fig, out, 110)


def topdown_frame(
    house: House,
    path: list[tuple[float, float]] | None = None,
    pose: tuple[float, float, float] | None = None,
    target: tuple[float, float] | None = None,
    size_px: int = 480,
) -> np.ndarray:
    """Top-down map with the agent's path and pose as an RGB array (for videos and humans).

    Args:
        house: the house.
        path: (x, y) positions visited, drawn as a line.
        pose: (x, y, yaw radians) of the agent, drawn as an arrow.
        target: (x, y) of the goal, drawn as a star.
        size_px: height of the image in pixels.
    """
    bx0, by0, bx1, by1 = house.bounds
    aspect = (bx1 - bx0 + 1) / (by1 - by0 + 1)
    dpi = 100
    fig = plt.figure(figsize=(size_px * aspect / dpi, size_px / dpi), dpi=dpi)
    ax = fig.add_axes((0, 0, 1, 1))
    draw_house(house, ax, labels=False)
    if path:
        p = np.asarray(path)
        ax.plot(p[:, 0], p[:, 1], "-", color="#d62728", linewidth=2, zorder=8)
    if target is not None:
        ax.plot(*target, marker="*", markersize=14, color="gold", mec="black", zorder=9)
    if pose is not None:
        x, y, yaw = pose
        ax.add_patch(plt.Circle((x, y), 0.18, color="#1f77b4", zorder=10))
        ax.arrow(
            x,
            y,
            0.45 * np.cos(yaw),
            0.45 * np.sin(yaw),
            width=0.06,
            color="#1f77b4",
            zorder=10,
            length_includes_head=True,
        )
    ax.axis("off")
    fig.canvas.draw()
    img = np.asarray(fig.canvas.buffer_rgba())[..., :3].copy()
    plt.close(fig)
    return img
