"""Wall geometry derived from a house's rooms and doors.

Every room edge lies on a line ``axis = coord``. Along each line the edges of the rooms on its
two sides are cut into pieces with a constant pair (room on the low side, room on the high side;
-1 for outside), door gaps are cut out, and lintels are added above doors. Outward-facing walls of
a balcony are railings, lower than the camera, so a balcony looks out.
"""

from __future__ import annotations

from collections import defaultdict
from dataclasses import dataclass

from eqa.house.model import House
from eqa.params import WORLD

EPS = 1e-6


@dataclass(frozen=True)
class WallPiece:
    """A straight piece of wall centred on line ``axis = coord``, over ``span`` and ``z``.

    ``low`` / ``high`` are the rooms on the side of smaller / larger coordinate (-1: outside).
    """

    axis: str
    coord: float
    span: tuple[float, float]
    z: tuple[float, float]
    low: int
    high: int


def wall_pieces(house: House) -> list[WallPiece]:
    """All wall pieces of ``house``: full walls, railings and lintels, door gaps excluded."""
    # edges[(axis, coord)] -> list of (lo, hi, room, side) with side -1 = room on the low side
    edges: dict[tuple[str, float], list[tuple[float, float, int, int]]] = defaultdict(list)
    for r in house.rooms:
        x0, y0, x1, y1 = r.bbox
        edges[("x", round(x0, 4))].append((y0, y1, r.id, +1))
        edges[("x", round(x1, 4))].append((y0, y1, r.id, -1))
        edges[("y", round(y0, 4))].append((x0, x1, r.id, +1))
        edges[("y", round(y1, 4))].append((x0, x1, r.id, -1))
    gaps: dict[tuple[str, float], list] = defaultdict(list)
    for d in house.doors:
        gaps[(d.axis, round(d.coord, 4))].append(d)
    balcony = {r.id for r in house.rooms if r.type == "balcony"}
    pieces: list[WallPiece] = []
    for (axis, coord), segs in sorted(edges.items()):
        cuts = sorted(
            {p for lo, hi, _, _ in segs for p in (lo, hi)}
            | {p for d in gaps[(axis, coord)] for p in d.span}
        )
        for a, b in zip(cuts[:-1], cuts[1:], strict=True):
            mid = 0.5 * (a + b)
            low = high = -1
            for lo, hi, room, side in segs:
                if lo - EPS <= mid <= hi + EPS:
                    if side == -1:
                        low = room
                    else:
                        high = room
            if low == high == -1:
                continue
            door = next(
                (d for d in gaps[(axis, coord)] if d.span[0] - EPS <= mid <= d.span[1] + EPS),
                None,
            )
            rooms = {low, high} - {-1}
            top = WORLD.railing_height if rooms <= balcony else WORLD.wall_height
            if door is None:
                pieces.append(WallPiece(axis, coord, (a, b), (0.0, top), low, high))
            elif not door.opening and top > WORLD.door_height:
                pieces.append(WallPiece(axis, coord, (a, b), (WORLD.door_height, top), low, high))
    return pieces
