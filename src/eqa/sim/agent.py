"""Agent motion: poses, the four actions, and collision against walls and furniture.

A pose is a continuous position and one of ``360 / turn_deg`` discrete headings (40 for the
paper's 9 degree turns), so that turning back and forth returns exactly to the same view and
expert paths can be replayed bit for bit. Heading index k looks along yaw = k * turn_deg,
counter-clockwise from +x: "turn left" adds one, "turn right" subtracts one.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from eqa.house.grid import OccupancyGrid
from eqa.house.model import House
from eqa.params import AGENT, WORLD

FORWARD, TURN_LEFT, TURN_RIGHT, STOP = 0, 1, 2, 3
ACTION_NAMES = ("forward", "turn_left", "turn_right", "stop")
N_HEADINGS = round(360 / AGENT.turn_deg)
SWEEP_STEP = 0.05  # spacing of the collision checks along a forward move (m)
FORWARD_SAMPLES = math.ceil(AGENT.forward_step / SWEEP_STEP - 1e-9)


@dataclass(frozen=True)
class Pose:
    """Agent position (m) and heading index (0 .. N_HEADINGS - 1)."""

    x: float
    y: float
    heading: int

    @property
    def yaw(self) -> float:
        """Heading in radians, counter-clockwise from +x."""
        return self.heading * 2 * math.pi / N_HEADINGS

    @property
    def yaw_deg(self) -> float:
        """Heading in degrees."""
        return self.heading * 360.0 / N_HEADINGS

    def as_list(self) -> list[float]:
        """[x, y, yaw_deg], the JSON form of a pose."""
        return [self.x, self.y, self.yaw_deg]


def heading_from_yaw(yaw: float) -> int:
    """The nearest heading index to ``yaw`` (radians)."""
    return round(yaw / (2 * math.pi) * N_HEADINGS) % N_HEADINGS


class Collider:
    """Collision test of the agent's disc against walls and floor objects of a house.

    A position is free when it lies inside a room and the disc of radius ``radius`` around it
    touches no wall and no floor-standing object. The predicate is evaluated once, exactly, at
    the centres of a fine raster (a fifth of the occupancy grid's cell, aligned with it, so the
    two agree at every grid cell centre); a query looks up the raster cell holding the point.
    The motion model is thus exact to 2 cm and costs one array lookup per test, which is what
    lets the expert planner simulate millions of moves.
    """

    SUBDIVISION = 5  # odd, so that each grid cell centre is a raster cell centre

    def __init__(self, house: House, radius: float = AGENT.radius, cell: float = WORLD.grid_cell):
        """Rasterise the free space of ``house`` at ``cell / SUBDIVISION`` metres."""
        fine = OccupancyGrid(house, cell=cell / self.SUBDIVISION, radius=radius)
        self.radius = radius
        self.cell = fine.cell
        self.origin = fine.origin
        self.shape = fine.shape
        self.free_raster = fine.free

    def free(self, x: float, y: float) -> bool:
        """True when the agent can stand at (x, y)."""
        i = math.floor((y - self.origin[1]) / self.cell)
        j = math.floor((x - self.origin[0]) / self.cell)
        return 0 <= i < self.shape[0] and 0 <= j < self.shape[1] and bool(self.free_raster[i, j])

    def free_many(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        """Vectorised :meth:`free` over arrays of positions."""
        i = np.floor((y - self.origin[1]) / self.cell).astype(np.int64)
        j = np.floor((x - self.origin[0]) / self.cell).astype(np.int64)
        ok = (i >= 0) & (i < self.shape[0]) & (j >= 0) & (j < self.shape[1])
        out = np.zeros(np.shape(x), dtype=bool)
        out[ok] = self.free_raster[i[ok], j[ok]]
        return out

    def path_free(self, x0: float, y0: float, x1: float, y1: float) -> bool:
        """True when the disc can slide straight from (x0, y0) to (x1, y1)."""
        # The tolerance keeps a forward step at exactly FORWARD_SAMPLES checks, whatever the
        # rounding of its length: the expert planner checks the same points.
        n = max(1, math.ceil(math.hypot(x1 - x0, y1 - y0) / SWEEP_STEP - 1e-9))
        return all(
            self.free(x0 + (x1 - x0) * k / n, y0 + (y1 - y0) * k / n) for k in range(1, n + 1)
        )


def step_pose(pose: Pose, action: int, collider: Collider) -> tuple[Pose, bool]:
    """Apply ``action`` to ``pose``.

    Returns:
        (new pose, collided). A forward move that would hit something leaves the pose
        unchanged and reports a collision; turns and stop never collide.
    """
    if action == TURN_LEFT:
        return Pose(pose.x, pose.y, (pose.heading + 1) % N_HEADINGS), False
    if action == TURN_RIGHT:
        return Pose(pose.x, pose.y, (pose.heading - 1) % N_HEADINGS), False
    if action == STOP:
        return pose, False
    if action != FORWARD:
        raise ValueError(f"unknown action {action!r}: use 0 forward, 1 left, 2 right, 3 stop")
    x = pose.x + AGENT.forward_step * math.cos(pose.yaw)
    y = pose.y + AGENT.forward_step * math.sin(pose.yaw)
    if not collider.path_free(pose.x, pose.y, x, y):
        return pose, True
    return Pose(x, y, pose.heading), False
