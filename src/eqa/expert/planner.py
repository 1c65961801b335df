"""Shortest action sequences under the simulator's own motion model.

The planner runs one breadth-first search *backwards* from the goal pose over states
(position, heading): the predecessors of a state are the two states one turn away and the state
one forward step behind it, if that step is collision-free under :class:`~eqa.sim.agent.Collider`.
Every action costs one, so BFS layers are exact action distances, and a single search from a
target gives the shortest path to it from every reachable state: the source is then drawn among
the far ones. States are merged per (cell of ``merge_cell`` metres, heading), keeping the first
(shortest) arrival, which keeps the search finite; the positions themselves stay continuous.

Paths are replayed forward through :func:`eqa.sim.agent.step_pose`; the stored poses are the
replay's, so a user replaying the actions lands exactly on them.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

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
    step_pose,
)

MAX_DEPTH = 600


class PlanningError(RuntimeError):
    """No path was found, or a found path does not replay."""


@dataclass
class SearchTree:
    """Result of a backward search: every reached state, its distance and next action.

    Arrays are aligned: state k is at (x[k], y[k]) facing ``heading[k]``, is ``dist[k]``
    actions (stop excluded) from the goal, and ``action[k]`` taken there leads to state
    ``succ[k]`` one action closer (-1 for the goal itself).
    """

    x: np.ndarray
    y: np.ndarray
    heading: np.ndarray
    dist: np.ndarray
    action: np.ndarray
    succ: np.ndarray

    def actions_from(self, k: int) -> list[int]:
        """The action sequence from state ``k`` to the goal, stop appended."""
        out = []
        while self.succ[k] >= 0:
            out.append(int(self.action[k]))
            k = int(self.succ[k])
        return [*out, STOP]


_COS = np.cos(np.arange(N_HEADINGS) * 2 * np.pi / N_HEADINGS)
_SIN = np.sin(np.arange(N_HEADINGS) * 2 * np.pi / N_HEADINGS)


def backward_search(
    collider: Collider, goal: Pose, merge_cell: float = 0.1, max_depth: int = MAX_DEPTH
) -> SearchTree:
    """Breadth-first search backwards from ``goal`` (see the module docstring)."""
    if not collider.free(goal.x, goal.y):
        raise PlanningError(f"goal ({goal.x:.2f}, {goal.y:.2f}) is not a free position")
    ox, oy = collider.origin
    ny = int(math.ceil(collider.shape[0] * collider.cell / merge_cell)) + 1
    nx = int(math.ceil(collider.shape[1] * collider.cell / merge_cell)) + 1
    seen = np.zeros((ny, nx, N_HEADINGS), dtype=bool)

    def key(x, y, h):
        i = np.floor((y - oy) / merge_cell).astype(np.int64)
        j = np.floor((x - ox) / merge_cell).astype(np.int64)
        return i, j, h

    xs = [np.array([goal.x])]
    ys = [np.array([goal.y])]
    hs = [np.array([goal.heading])]
    dist = [np.array([0])]
    acts = [np.array([STOP])]
    succ = [np.array([-1])]
    i, j, h = key(xs[0], ys[0], hs[0])
    seen[i, j, h] = True
    start, depth = 0, 0
    fx, fy, fh = xs[0], ys[0], hs[0]
    step = AGENT.forward_step
    while len(fx) and depth < max_depth:
        depth += 1
        idx = np.arange(start, start + len(fx))
        # Predecessors: turned the other way, or one forward step behind (if that move is free).
        px = fx - step * _COS[fh]
        py = fy - step * _SIN[fh]
        ok = collider.free_many(px, py)
        for k in range(1, FORWARD_SAMPLES):
            t = k / FORWARD_SAMPLES
            ok &= collider.free_many(px + (fx - px) * t, py + (fy - py) * t)
        cand_x = np.concatenate([fx, fx, px[ok]])
        cand_y = np.concatenate([fy, fy, py[ok]])
        cand_h = np.concatenate([(fh - 1) % N_HEADINGS, (fh + 1) % N_HEADINGS, fh[ok]])
        cand_a = np.concatenate(
            [np.full(len(fx), TURN_LEFT), np.full(len(fx), TURN_RIGHT), np.full(ok.sum(), FORWARD)]
        )
        cand_s = np.concatenate([idx, idx, idx[ok]])
        i, j, h = key(cand_x, cand_y, cand_h)
        fresh = ~seen[i, j, h]
        # Keep one candidate per merged state (the first), then mark them seen.
        flat = (i * nx + j) * N_HEADINGS + h
        _, first = np.unique(flat[fresh], return_index=True)
        keep = np.flatnonzero(fresh)[np.sort(first)]
        seen[i[keep], j[keep], h[keep]] = True
        start += len(fx)
        fx, fy, fh = cand_x[keep], cand_y[keep], cand_h[keep]
        xs.append(fx)
        ys.append(fy)
        hs.append(fh)
        dist.append(np.full(len(keep), depth))
        acts.append(cand_a[keep])
        succ.append(cand_s[keep])
    return SearchTree(
        np.concatenate(xs),
        np.concatenate(ys),
        np.concatenate(hs),
        np.concatenate(dist),
        np.concatenate(acts),
        np.concatenate(succ),
    )


def replay(collider: Collider, start: Pose, actions: list[int]) -> list[Pose]:
    """Poses visited by ``actions`` from ``start`` in the simulator (start included).

    Raises:
        PlanningError: when a forward step collides.
    """
    poses = [start]
    for a in actions:
        nxt, hit = step_pose(poses[-1], a, collider)
        if hit:
            raise PlanningError(f"step {len(poses)} of the path collides")
        poses.append(nxt)
    return poses
