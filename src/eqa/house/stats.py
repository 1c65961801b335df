"""Statistics over a folder of houses, and the invariant checks they report."""

from __future__ import annotations

from collections import Counter
from collections.abc import Iterable
from typing import Any

import numpy as np

from eqa.house.grid import OccupancyGrid
from eqa.house.model import House
from eqa.house.placement import overlaps


def overlapping_pairs(house: House) -> list[tuple[int, int]]:
    """Pairs of floor objects whose footprints overlap with positive area."""
    floor = [o for o in house.objects if o.on_floor]
    return [
        (a.id, b.id)
        for i, a in enumerate(floor)
        for b in floor[i + 1 :]
        if overlaps(a.footprint, b.footprint, -1e-6)
    ]


def house_stats(houses: Iterable[House]) -> dict[str, Any]:
    """Counts over ``houses``: rooms and objects by type, and invariant violations."""
    room_types: Counter[str] = Counter()
    categories: Counter[str] = Counter()
    n_objects, n_categories, n_rooms = [], [], []
    disconnected: list[str] = []
    overlapping = 0
    n = 0
    for h in houses:
        n += 1
        room_types.update(r.type for r in h.rooms)
        categories.update(o.category for o in h.objects)
        n_rooms.append(len(h.rooms))
        n_objects.append(len(h.objects))
        n_categories.append(len({o.category for o in h.objects}))
        if OccupancyGrid(h).components() != 1:
            disconnected.append(h.id)
        overlapping += len(overlapping_pairs(h))

    def summary(v: list[int]) -> dict[str, float]:
        if not v:
            return {"min": 0, "median": 0, "max": 0}
        return {"min": int(min(v)), "median": float(np.median(v)), "max": int(max(v))}

    return {
        "houses": n,
        "room_types": dict(sorted(room_types.items())),
        "object_categories": dict(sorted(categories.items())),
        "rooms_per_house": summary(n_rooms),
        "objects_per_house": summary(n_objects),
        "categories_per_house": summary(n_categories),
        "disconnected": len(disconnected),
        "disconnected_houses": disconnected,
        "overlapping_objects": overlapping,
    }
