"""The expert's action from any state the agent reaches (the labels of DAgger).

The stored expert path is optimal from its own states only. An agent that left it stands on
positions the backward search (:func:`eqa.expert.planner.backward_search`) never visited: its
lattice of forward steps is offset from the search's by a few centimetres. Reading the search's
action at the nearest merged state walks into walls there, and following the geodesic distance
field greedily ignores the turns a route costs and wanders. So the policy combines the two, on
the agent's actual position, in the simulator:

- within ``reach`` metres of the view position: turn towards the view's heading; STOP facing it;
- elsewhere: of the moves "turn k times (left or right, k = 0..20), then one forward step that
  does not collide from here", take the one with the fewest actions in all: k + 1 + the search's
  action count from the merged state where the step lands (its heading included), and return its
  first action; among equals, the search's own action at this state (as the stored paths have).

With ``reach`` = 0.3 m any straight approach passes close enough, and the frames from there show
what the best view shows.
"""

from __future__ import annotations

import numpy as np

from eqa.expert.planner import backward_search
from eqa.params import AGENT
from eqa.sim.agent import (
    FORWARD,
    FORWARD_SAMPLES,
    N_HEADINGS,
    STOP,
    TURN_LEFT,
    TURN_RIGHT,
    Collider,
    Pose,
)

REACH = 0.3  # m from the view position where the expert turns to the view's heading and stops
MERGE_CELL = 0.1  # the backward search's merged cell (its default)


class ExpertPolicy:
    """Shortest-path actions towards one target view, from any pose (see the module docstring)."""

    def __init__(self, collider: Collider, view, reach: float = REACH):
        """``view``: the target pose [x, y, heading index] (a dataset question's target pose)."""
        self.collider = collider
        self.view = (float(view[0]), float(view[1]), int(view[2]) % N_HEADINGS)
        self.reach = reach
        self.tree = backward_search(collider, Pose(*self.view), MERGE_CELL)
        keys = self._keys(self.tree.x, self.tree.y, self.tree.heading)
        self.order = np.argsort(keys, kind="stable")
        self.sorted = keys[self.order]

    def _keys(self, x, y, h, di=0, dj=0) -> np.ndarray:
        ox, oy = self.collider.origin
        i = np.floor((np.asarray(y) - oy) / MERGE_CELL).astype(np.int64) + di
        j = np.floor((np.asarray(x) - ox) / MERGE_CELL).astype(np.int64) + dj
        return (i * (1 << 20) + j) * N_HEADINGS + np.asarray(h, dtype=np.int64) % N_HEADINGS

    def remaining(self, x, y, h) -> np.ndarray:
        """The search's action counts from poses (x, y, h) (arrays); inf where unknown.

        A pose takes its merged state's count, else the smallest among the 8 cells around it
        with the same heading.
        """
        x, y, h = np.atleast_1d(x), np.atleast_1d(y), np.atleast_1d(h)
        own = self._lookup(self._keys(x, y, h))
        if np.isfinite(own).all():
            return own
        around = np.full(len(x), np.inf)
        for di in (-1, 0, 1):
            for dj in (-1, 0, 1):
                if di or dj:
                    around = np.fmin(around, self._lookup(self._keys(x, y, h, di, dj)))
        return np.where(np.isfinite(own), own, around)

    def _index(self, keys: np.ndarray) -> np.ndarray:
        pos = np.clip(np.searchsorted(self.sorted, keys), 0, len(self.sorted) - 1)
        return np.where(self.sorted[pos] == keys, self.order[pos], -1)

    def _lookup(self, keys: np.ndarray) -> np.ndarray:
        k = self._index(keys)
        return np.where(k >= 0, self.tree.dist[np.maximum(k, 0)], np.inf)

    def action(self, x: float, y: float, heading: int) -> int:
        """The expert's action at pose (x, y, heading); -1 where the view cannot be reached."""
        vx, vy, vh = self.view
        heading = int(heading) % N_HEADINGS
        if np.hypot(x - vx, y - vy) <= self.reach:
            turn = (vh - heading) % N_HEADINGS
            if turn == 0:
                return STOP
            return TURN_LEFT if turn <= N_HEADINGS // 2 else TURN_RIGHT
        ks = np.arange(-(N_HEADINGS // 2) + 1, N_HEADINGS // 2 + 1)
        # One forward step after each number of turns, all at once (as step_pose checks it).
        nh = (heading + ks) % N_HEADINGS
        yaw = nh * (2 * np.pi / N_HEADINGS)
        nx = x + AGENT.forward_step * np.cos(yaw)
        ny = y + AGENT.forward_step * np.sin(yaw)
        t = np.arange(1, FORWARD_SAMPLES + 1)[:, None] / FORWARD_SAMPLES
        ok = self.collider.free_many(x + (nx - x) * t, y + (ny - y) * t).all(axis=0)
        rest = self.remaining(nx, ny, nh)
        near = np.hypot(nx - vx, ny - vy) <= self.reach
        turns_left = np.minimum((vh - nh) % N_HEADINGS, (nh - vh) % N_HEADINGS)
        rest = np.where(near, np.minimum(rest, turns_left), rest)
        cost = np.where(ok, np.abs(ks) + 1 + rest, np.inf)
        if not np.isfinite(cost).any():
            return -1
        # Among equally short moves, the search's own first action here (the stored paths break
        # ties that way too), then the fewest turns.
        k = int(
            self._index(self._keys(np.atleast_1d(x), np.atleast_1d(y), np.atleast_1d(heading)))[0]
        )
        own = int(self.tree.action[k]) if k >= 0 else -1
        first = np.where(ks == 0, FORWARD, np.where(ks > 0, TURN_LEFT, TURN_RIGHT))
        best = int(ks[np.lexsort((np.abs(ks), first != own, cost))[0]])
        if best == 0:
            return FORWARD
        return TURN_LEFT if best > 0 else TURN_RIGHT

    def actions(self, poses) -> np.ndarray:
        """:meth:`action` at each pose ([x, y, heading]), as an int64 array."""
        return np.array([self.action(p[0], p[1], p[2]) for p in poses], dtype=np.int64)
