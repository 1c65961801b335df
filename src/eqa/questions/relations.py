"""Spatial relations between objects, from geometry and the recorded supports.

``on``: A rests on B (recorded support, or A's base at B's top with overlapping footprints);
``above``: A hangs over B (recorded, or A's base clearly higher than B's top over its footprint);
``below``: A is below B when B is on or above A; ``next to``: two floor objects of the same room
whose footprints are within NEXT_TO_GAP of each other. ``relations[rel][b]`` lists the objects
A with ``A rel b``, so "what is on the table?" reads ``relations["on"][table]``.
"""

from __future__ import annotations

import math
from collections import defaultdict

from eqa.house.model import House

NEXT_TO_GAP = 0.3  # m between footprints
CLOSE, FAR = 0.2, 2.0  # distance questions: one pair this close, the other at least this far


def footprint_gap(a, b) -> float:
    """Horizontal distance between two footprints (0 when they touch or overlap)."""
    dx = max(a[0] - b[2], b[0] - a[2], 0.0)
    dy = max(a[1] - b[3], b[1] - a[3], 0.0)
    return math.hypot(dx, dy)


def _overlap(a, b) -> bool:
    return a[0] < b[2] and b[0] < a[2] and a[1] < b[3] and b[1] < a[3]


def relations(house: House, eligible: set[int]) -> dict[str, dict[int, list[int]]]:
    """All relations among ``eligible`` objects (see the module docstring)."""
    rel: dict[str, dict[int, list[int]]] = {
        r: defaultdict(list) for r in ("on", "above", "below", "next to")
    }
    objs = [house.objects[i] for i in sorted(eligible)]
    for a in objs:
        for b in objs:
            if a.id == b.id or a.room != b.room:
                continue
            fa, fb = a.footprint, b.footprint
            a0, _ = a.z_range
            _, b1 = b.z_range
            recorded = a.support == b.id
            if (recorded and a.relation == "on") or (
                not recorded and abs(a0 - b1) < 0.02 and _overlap(fa, fb)
            ):
                rel["on"][b.id].append(a.id)
                rel["below"][a.id].append(b.id)
            elif (recorded and a.relation == "above") or (
                not recorded and a0 > b1 + 0.05 and _overlap(fa, fb)
            ):
                rel["above"][b.id].append(a.id)
                rel["below"][a.id].append(b.id)
            if a.on_floor and b.on_floor and footprint_gap(fa, fb) < NEXT_TO_GAP:
                rel["next to"][b.id].append(a.id)
    return {k: dict(v) for k, v in rel.items()}


def closer_answer(house: House, a: int, b: int, c: int) -> str | None:
    """'yes' if A is close to B and far from C, 'no' if the reverse, None when ambiguous."""
    fa = house.objects[a].footprint
    dab = footprint_gap(fa, house.objects[b].footprint)
    dac = footprint_gap(fa, house.objects[c].footprint)
    if dab < CLOSE and dac >= FAR:
        return "yes"
    if dac < CLOSE and dab >= FAR:
        return "no"
    return None
