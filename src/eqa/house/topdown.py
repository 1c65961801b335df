"""Top-down maps of a house for people: rooms named, walls, doors, objects drawn and labelled."""

from __future__ import annotations

import os

import matplotlib

matplotlib.use("Agg")
import matplotlib.patches as mpatches  # noqa: E402
import matplotlib.patheffects as pe  # noqa: E402
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from eqa.fileio import atomic_path  # noqa: E402
from eqa.house.grid import OccupancyGrid  # noqa: E402
from eqa.house.model import House  # noqa: E402
from eqa.house.walls import wall_pieces  # noqa: E402


def draw_house(
    house: House,
    ax: plt.Axes,
    grid: OccupancyGrid | None = None,
    labels: bool = True,
) -> None:
    """Draw ``house`` onto ``ax`` in world coordinates (x right, y up)."""
    for r in house.rooms:
        x0, y0, x1, y1 = r.bbox
        ax.add_patch(
            mpatches.Rectangle((x0, y0), x1 - x0, y1 - y0, color=np.array(r.floor_rgb) / 255)
        )
        lx, ly = _label_spot(house, r.id)
        ax.text(
            lx,
            ly,
            r.type.replace("_", " "),
            ha="center",
            va="center",
            fontsize=9,
            weight="bold",
            color="#202020",
            zorder=7,
            path_effects=[pe.withStroke(linewidth=2.5, foreground="white")],
        )
    if grid is not None:
        overlay = np.zeros((*grid.shape, 4))
        overlay[~grid.free & (grid.room_id >= 0)] = (0.0, 0.0, 0.0, 0.25)
        x0, y0 = grid.origin
        ext = (x0, x0 + grid.shape[1] * grid.cell, y0, y0 + grid.shape[0] * grid.cell)
        ax.imshow(overlay, origin="lower", extent=ext, interpolation="nearest", zorder=1)
    t = house.wall_thickness
    for p in wall_pieces(house):
        a, b = p.span
        color = "#1a1a1a" if p.z[0] == 0.0 else "#9a9a9a"
        if p.z[0] == 0.0 and p.z[1] < 2.0:
            color = "#6a6a9a"  # railing
        if p.axis == "x":
            rect = (p.coord - t / 2, a - t / 2), t, b - a + t
        else:
            rect = (a - t / 2, p.coord - t / 2), b - a + t, t
        ax.add_patch(mpatches.Rectangle(*rect, color=color, zorder=3))
    order = sorted(house.objects, key=lambda o: o.z_range[0])
    for o in order:
        x0, y0, x1, y1 = o.footprint
        ax.add_patch(
            mpatches.Rectangle(
                (x0, y0),
                x1 - x0,
                y1 - y0,
                facecolor=np.array(o.rgb) / 255,
                edgecolor="black",
                linewidth=0.6,
                zorder=4,
                linestyle="--" if o.relation == "above" else "-",
                alpha=0.55 if o.relation == "above" else 1.0,
            )
        )
        if labels:
            ax.text(
                (x0 + x1) / 2,
                (y0 + y1) / 2,
                o.category.replace("_", " "),
                ha="center",
                va="center",
                fontsize=5.5,
                zorder=6,
                path_effects=[pe.withStroke(linewidth=1.8, foreground="white")],
            )
    bx0, by0, bx1, by1 = house.bounds
    ax.set_xlim(bx0 - 0.5, bx1 + 0.5)
    ax.set_ylim(by0 - 0.5, by1 + 0.5)
    ax.set_aspect("equal")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")


def _label_spot(house: House, room_id: int) -> tuple[float, float]:
    """A point in the room for its name, where the label covers the least furniture."""
    x0, y0, x1, y1 = house.rooms[room_id].bbox
    half_w, half_h = 0.55, 0.2
    best, best_cost = ((x0 + x1) / 2, y1 - 0.35), np.inf
    for fy in (0.88, 0.12, 0.5, 0.7, 0.3):
        for fx in (0.5, 0.3, 0.7):
            cx, cy = x0 + fx * (x1 - x0), y0 + fy * (y1 - y0)
            cost = 0.0
            for o in house.objects_in(room_id):
                ox0, oy0, ox1, oy1 = o.footprint
                w = max(0.0, min(ox1, cx + half_w) - max(ox0, cx - half_w))
                h = max(0.0, min(oy1, cy + half_h) - max(oy0, cy - half_h))
                cost += w * h
            if cost < best_cost - 1e-9:
                best, best_cost = (cx, cy), cost
    return best


def save_map(
    house: House, out: str | os.PathLike, grid: OccupancyGrid | None = None, dpi: int = 130
) -> None:
    """Write a labelled top-down map of ``house`` to ``out`` (PNG)."""
    bx0, by0, bx1, by1 = house.bounds
    w, h = bx1 - bx0 + 1, by1 - by0 + 1
    scale = 11.0 / max(w, h)
    fig, ax = plt.subplots(figsize=(max(4.0, w * scale), max(4.0, h * scale) + 0.4))
    draw_house(house, ax, grid)
    ax.set_title(
        f"house {house.id}: {len(house.rooms)} rooms, {len(house.objects)} objects", fontsize=10
    )
    fig.tight_layout()
    save_figure(fig, out, dpi)


def save_figure(fig: plt.Figure, out: str | os.PathLike, dpi: int) -> None:
    """Write ``fig`` to the PNG ``out`` atomically (temporary file, then rename) and close it."""
    try:
        with atomic_path(out) as tmp:
            fig.savefig(tmp, dpi=dpi, format="png")
    finally:
        plt.close(fig)
