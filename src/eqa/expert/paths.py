"""Expert demonstrations for a house's questions: target viewpoint, far source, shortest path."""

from __future__ import annotations

from typing import Any

import numpy as np

from eqa.expert.planner import PlanningError, backward_search, replay
from eqa.expert.viewpoint import Viewpoint, object_viewpoint, room_viewpoint
from eqa.house.grid import OccupancyGrid
from eqa.house.mesh import house_mesh
from eqa.house.model import House
from eqa.sim.agent import Collider, Pose
from eqa.sim.render import Renderer

SPAWNS = (10, 30, 50)  # T-k: k actions before the end of the path, stop included


def pose_list(p: Pose) -> list:
    """JSON form of a pose in a dataset: [x, y, heading index] (yaw = 9 degrees x heading)."""
    return [p.x, p.y, p.heading]


def house_experts(house: House, questions: list, cfg, renderer: Renderer) -> dict[str, Any]:
    """For each question: its target and expert path, or ``{"dropped": reason}``.

    One viewpoint per target (object or room) and one backward search per viewpoint are shared
    by all questions about the same thing.
    """
    if not questions:
        return {}
    grid = OccupancyGrid(house)
    collider = Collider(house)
    renderer.load(house_mesh(house))
    views: dict[tuple[str, int], Viewpoint | None] = {}
    trees: dict[tuple[str, int], Any] = {}
    results: dict[str, Any] = {}
    for q in questions:
        rng = np.random.default_rng(
            np.random.SeedSequence([cfg.seed, house.index, int(q.id.rsplit("/", 1)[1])])
        )
        if q.target_object is not None:
            key = ("object", q.target_object, q.view_also)
        else:
            key = ("room", q.target_room, None)
        if key not in views:
            view_rng = np.random.default_rng(
                np.random.SeedSequence([cfg.seed, house.index, *map(ord, key[0]), key[1]])
            )
            if key[0] == "object":
                views[key] = object_viewpoint(
                    renderer, grid, house, key[1], view_rng, key[2], cfg.target_margin
                )
            else:
                views[key] = room_viewpoint(renderer, grid, house, key[1], view_rng)
        view = views[key]
        if view is None:
            results[q.id] = {"dropped": "target not visible"}
            continue
        if key not in trees:
            try:
                trees[key] = backward_search(collider, view.pose)
            except PlanningError:  # a viewpoint on the knife edge of the collision raster
                trees[key] = None
        if trees[key] is None:
            results[q.id] = {"dropped": "target not free"}
            continue
        try:
            results[q.id] = _path(grid, collider, trees[key], view, rng, cfg)
        except PlanningError:
            results[q.id] = {"dropped": "path does not replay"}
    return results


def _path(grid, collider, tree, view: Viewpoint, rng, cfg) -> dict[str, Any]:
    geo = grid.distance_from(view.pose.x, view.pose.y)
    reachable = geo[np.isfinite(geo) & grid.free]
    threshold = np.percentile(reachable, cfg.source_percentile)
    j = np.floor((tree.x - grid.origin[0]) / grid.cell).astype(int)
    i = np.floor((tree.y - grid.origin[1]) / grid.cell).astype(int)
    state_geo = geo[i, j]
    far = np.flatnonzero(np.isfinite(state_geo) & (state_geo >= threshold))
    if len(far) == 0:
        far = np.flatnonzero(state_geo == state_geo[np.isfinite(state_geo)].max())
    k = int(far[rng.integers(len(far))])
    actions = tree.actions_from(k)
    if len(actions) < cfg.min_path:
        return {"dropped": "short path"}
    start = Pose(float(tree.x[k]), float(tree.y[k]), int(tree.heading[k]))
    poses = replay(collider, start, actions)
    end = poses[-1]
    if (
        abs(end.x - view.pose.x) > 1e-6
        or abs(end.y - view.pose.y) > 1e-6
        or end.heading != view.pose.heading
    ):
        return {"dropped": "replay mismatch"}
    n = len(actions)
    return {
        "target": {"pose": pose_list(view.pose), "visible_share": round(view.share, 4)},
        "expert": {
            "actions": actions,
            "poses": [pose_list(p) for p in poses],
            "geodesic_m": round(float(state_geo[k]), 3),
            "spawns": {f"T{t}": n - t for t in SPAWNS if n - t >= 0},
        },
    }
