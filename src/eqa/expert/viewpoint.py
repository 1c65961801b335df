"""Target viewpoints: where the agent should end up to see what a question is about.

Object questions: among the cells of the object's target region (free cells of its room within
the dataset's target margin of its footprint, :func:`eqa.house.grid.object_region`), the pose
whose semantic render shows the largest share of the object ("best view", as in the EQA
release); for a preposition question the view also favours the related object (the answer). Room
questions: among free cells of the room, the pose that shows the most pixels of the room's
objects. Candidates are a deterministic sample of cells, headings those pointing near the object
(or every fourth heading for rooms), rendered at a small size for speed.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from eqa.house.grid import TARGET_MARGIN, OccupancyGrid, object_region
from eqa.house.model import House
from eqa.sim.agent import N_HEADINGS, Pose, heading_from_yaw
from eqa.sim.render import Renderer

N_CANDIDATES = 16
HEADING_SPREAD = 3  # headings tried on each side of the one pointing at the object
VIEW_SIZE = 64


@dataclass(frozen=True)
class Viewpoint:
    """A target pose and the share of the frame its subject covers there."""

    pose: Pose
    share: float


def _sample(cells: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    if len(cells) <= N_CANDIDATES:
        return cells
    return cells[np.sort(rng.choice(len(cells), N_CANDIDATES, replace=False))]


def object_viewpoint(
    renderer: Renderer,
    grid: OccupancyGrid,
    house: House,
    object_id: int,
    rng: np.random.Generator,
    also: int | None = None,
    margin: float = TARGET_MARGIN,
) -> Viewpoint | None:
    """Best view of an object, or None when no candidate pose sees it.

    With ``also`` (the answer of "what is on the X?"), the view must show the object and is
    chosen to show the other one too: the score is the object's share plus twice the other's,
    so that a small thing on a large support is not left at the edge of the frame.
    """
    cells = _sample(np.argwhere(object_region(grid, house, object_id, margin)), rng)
    o = house.objects[object_id]
    cx, cy = o.position[0], o.position[1]
    if also is not None:
        a = house.objects[also]
        cx, cy = 0.5 * (cx + a.position[0]), 0.5 * (cy + a.position[1])
    best: Viewpoint | None = None
    best_score = -1.0
    for i, j in cells:
        x, y = grid.cell_to_world(int(i), int(j))
        k0 = heading_from_yaw(math.atan2(cy - y, cx - x))
        for dk in range(-HEADING_SPREAD, HEADING_SPREAD + 1):
            k = (k0 + dk) % N_HEADINGS
            f = renderer.render(x, y, k * 2 * math.pi / N_HEADINGS, depth=False)
            share = float((f.instance == object_id + 1).mean())
            score = share
            if also is not None:
                score += 2.0 * float((f.instance == also + 1).mean())
            if share > 0 and score > best_score:
                best, best_score = Viewpoint(Pose(x, y, k), share), score
    return best


def room_viewpoint(
    renderer: Renderer, grid: OccupancyGrid, house: House, room_id: int, rng: np.random.Generator
) -> Viewpoint | None:
    """The pose in a room that sees the most of the room's objects, or None."""
    cells = _sample(np.argwhere(grid.free & (grid.room_id == room_id)), rng)
    best: Viewpoint | None = None
    for i, j in cells:
        x, y = grid.cell_to_world(int(i), int(j))
        for k in range(0, N_HEADINGS, 4):
            f = renderer.render(x, y, k * 2 * math.pi / N_HEADINGS, depth=False)
            share = float(((f.instance > 0) & (f.room == room_id + 1)).mean())
            if best is None or share > best.share:
                best = Viewpoint(Pose(x, y, k), share)
    return best if best is not None and best.share > 0 else None
