"""Floor plans: rectilinear multi-room layouts with typed rooms and doors.

The footprint is a rectangle, cut by binary space partition into rooms (optionally with a
central corridor first, and optionally one corner room removed so the outline is an L). Room
types are then assigned by a small local search that rewards sensible adjacency (kitchen by the
dining room, bathroom off a bedroom or hallway, garage and balcony on the outside), and doors
are placed along a spanning tree of the adjacency graph plus a few extra connections.
All coordinates are multiples of :data:`GRID` metres.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from eqa.house.model import Rect

GRID = 0.1  # every wall line lies on a multiple of this
ROOM_MIN, ROOM_MAX = 2.5, 8.0  # side limits of ordinary rooms
HALL_WIDTH = (1.5, 2.0)  # corridor width range
MIN_SHARED = 1.3  # shortest shared wall that can take a door
DOOR_WIDTH = (0.9, 1.0)
OPENING_WIDTH = (1.4, 2.2)
MAX_ATTEMPTS = 200


class FloorPlanError(RuntimeError):
    """The floor-plan sampler ran out of attempts."""


@dataclass
class PlanRoom:
    """A room of a floor plan under construction."""

    rect: Rect
    type: str = ""
    exterior: bool = False  # touches the outer boundary

    @property
    def w(self) -> float:
        """Width along x (m)."""
        return self.rect[2] - self.rect[0]

    @property
    def d(self) -> float:
        """Depth along y (m)."""
        return self.rect[3] - self.rect[1]

    @property
    def area(self) -> float:
        """Floor area (m^2)."""
        return self.w * self.d


@dataclass
class PlanDoor:
    """A door of a floor plan: between rooms ``a`` and ``b`` on line ``axis = coord``."""

    a: int
    b: int
    axis: str
    coord: float
    span: tuple[float, float]
    opening: bool


def _snap(v: float) -> float:
    return round(round(v / GRID) * GRID, 4)


def shared_wall(r1: Rect, r2: Rect) -> tuple[str, float, tuple[float, float]] | None:
    """The wall segment two rectangles share, as (axis, coord, (start, end)), or None."""
    ax0, ay0, ax1, ay1 = r1
    bx0, by0, bx1, by1 = r2
    eps = 1e-6
    for c1, c2, axis, lo, hi in (
        (ax1, bx0, "x", max(ay0, by0), min(ay1, by1)),
        (bx1, ax0, "x", max(ay0, by0), min(ay1, by1)),
        (ay1, by0, "y", max(ax0, bx0), min(ax1, bx1)),
        (by1, ay0, "y", max(ax0, bx0), min(ax1, bx1)),
    ):
        if abs(c1 - c2) < eps and hi - lo > eps:
            return axis, c1, (lo, hi)
    return None


def _split(rng: np.random.Generator, rect: Rect, lo: float) -> tuple[Rect, Rect] | None:
    """Cut ``rect`` across its longer side, both parts at least ``lo`` wide; None if too small."""
    x0, y0, x1, y1 = rect
    w, d = x1 - x0, y1 - y0
    along_x = w > d + 1e-6 or (abs(w - d) <= 1e-6 and bool(rng.integers(2)))
    length = w if along_x else d
    if length < 2 * lo - 1e-6:
        return None
    t = float(rng.uniform(0.35, 0.65))
    cut = _snap((x0 if along_x else y0) + length * t)
    base = x0 if along_x else y0
    lo_cut = round(np.ceil((base + lo) / GRID - 1e-6) * GRID, 4)
    hi_cut = round(np.floor((base + length - lo) / GRID + 1e-6) * GRID, 4)
    if lo_cut > hi_cut + 1e-6:
        return None
    cut = min(max(cut, lo_cut), hi_cut)
    if along_x:
        return (x0, y0, cut, y1), (cut, y0, x1, y1)
    return (x0, y0, x1, cut), (x0, cut, x1, y1)


def _partition(rng: np.random.Generator, rect: Rect, n: int) -> list[Rect]:
    """Binary space partition of ``rect`` into about ``n`` rooms with sides <= ROOM_MAX."""
    leaves = [rect]
    for _ in range(64):
        too_big = [r for r in leaves if max(r[2] - r[0], r[3] - r[1]) > ROOM_MAX + 1e-6]
        if len(leaves) >= n and not too_big:
            break
        pool = too_big or leaves
        pool = sorted(pool, key=lambda r: -(r[2] - r[0]) * (r[3] - r[1]))
        for r in pool:
            parts = _split(rng, r, ROOM_MIN)
            if parts is not None:
                leaves.remove(r)
                leaves.extend(parts)
                break
        else:
            break
    return leaves


def _layout(rng: np.random.Generator, n_rooms: int) -> list[PlanRoom]:
    """Room rectangles (untyped) for a house of about ``n_rooms`` rooms."""
    corridor = n_rooms >= 6 and rng.random() < 0.6
    drop_corner = n_rooms >= 4 and rng.random() < 0.4
    n_cells = n_rooms + int(drop_corner) - int(corridor)
    area = sum(float(rng.uniform(11.0, 24.0)) for _ in range(n_cells))
    aspect = float(rng.uniform(1.0, 1.7))
    width = _snap(max(np.sqrt(area * aspect), ROOM_MIN))
    depth = _snap(max(area / width, ROOM_MIN))
    rooms: list[PlanRoom] = []
    if corridor:
        # A corridor along the long (x) axis, with rooms on both sides.
        hall = _snap(float(rng.uniform(*HALL_WIDTH)))
        depth = max(depth, _snap(2 * ROOM_MIN + hall))
        y_hall = _snap(float(rng.uniform(ROOM_MIN, depth - ROOM_MIN - hall)))
        below = (0.0, 0.0, width, y_hall)
        above = (0.0, _snap(y_hall + hall), width, depth)
        n_below = max(1, round(n_cells * (below[3] / (depth - hall))))
        for part, k in ((below, n_below), (above, max(1, n_cells - n_below))):
            rooms += [PlanRoom(r) for r in _partition(rng, part, k)]
        # Corridors longer than ROOM_MAX are cut into hallway segments joined by openings.
        n_seg = int(np.ceil(width / ROOM_MAX - 1e-6))
        xs = [_snap(width * i / n_seg) for i in range(n_seg + 1)]
        for x0, x1 in zip(xs[:-1], xs[1:], strict=True):
            rooms.append(PlanRoom((x0, y_hall, x1, _snap(y_hall + hall)), type="hallway"))
    else:
        rooms = [PlanRoom(r) for r in _partition(rng, (0.0, 0.0, width, depth), n_cells)]
    if drop_corner:
        corners = [
            i
            for i, r in enumerate(rooms)
            if not r.type
            and (abs(r.rect[0]) < 1e-6 or abs(r.rect[2] - width) < 1e-6)
            and (abs(r.rect[1]) < 1e-6 or abs(r.rect[3] - depth) < 1e-6)
        ]
        if corners and len(rooms) > 3:
            rooms.pop(int(rng.choice(corners)))
    x_min = min(r.rect[0] for r in rooms)
    x_max = max(r.rect[2] for r in rooms)
    y_min = min(r.rect[1] for r in rooms)
    y_max = max(r.rect[3] for r in rooms)
    for r in rooms:
        r.exterior = _touches_outside(r.rect, rooms, (x_min, y_min, x_max, y_max))
    return rooms


def _touches_outside(rect: Rect, rooms: list[PlanRoom], bounds: Rect) -> bool:
    """True when some part of the room's boundary is not shared with another room."""
    x0, y0, x1, y1 = rect
    perimeter = 2 * ((x1 - x0) + (y1 - y0))
    shared = 0.0
    for other in rooms:
        if other.rect == rect:
            continue
        s = shared_wall(rect, other.rect)
        if s:
            shared += s[2][1] - s[2][0]
    return shared < perimeter - 1e-6


def adjacency(rooms: list[PlanRoom]) -> dict[tuple[int, int], tuple[str, float, tuple]]:
    """Pairs of rooms whose shared wall is long enough for a door."""
    adj = {}
    for i in range(len(rooms)):
        for j in range(i + 1, len(rooms)):
            s = shared_wall(rooms[i].rect, rooms[j].rect)
            if s and s[2][1] - s[2][0] >= MIN_SHARED - 1e-6:
                adj[(i, j)] = s
    return adj


def _connected(n: int, edges) -> bool:
    parent = list(range(n))

    def find(a: int) -> int:
        while parent[a] != a:
            parent[a] = parent[parent[a]]
            a = parent[a]
        return a

    for a, b in edges:
        parent[find(a)] = find(b)
    return len({find(i) for i in range(n)}) == 1


# ---------------------------------------------------------------------------------------------
# Room types

_EXTRA_WEIGHTS = {
    "bedroom": 3.0,
    "bathroom": 2.0,
    "dining_room": 2.5,
    "garage": 2.0,
    "gym": 1.1,
    "balcony": 1.3,
}
_CAPS = {"bedroom": 4, "bathroom": 3, "dining_room": 1, "garage": 1, "gym": 1, "balcony": 2}


def _type_multiset(rng: np.random.Generator, n: int) -> list[str]:
    """Which room types a house of ``n`` non-hallway rooms has."""
    types = ["living_room", "kitchen", "bedroom", "bathroom"][:n]
    counts = {t: types.count(t) for t in _CAPS}
    while len(types) < n:
        names = [t for t in _EXTRA_WEIGHTS if counts[t] < _CAPS[t]]
        w = np.array([_EXTRA_WEIGHTS[t] for t in names])
        t = names[int(rng.choice(len(names), p=w / w.sum()))]
        counts[t] += 1
        types.append(t)
    return types


def _fits_garage(r: PlanRoom) -> bool:
    return r.exterior and min(r.w, r.d) >= 3.2 and max(r.w, r.d) >= 5.4


def _score(rooms: list[PlanRoom], types: list[str], adj) -> float:
    """How sensible an assignment of ``types`` to ``rooms`` is (higher is better)."""
    nbrs: dict[int, set[str]] = {i: set() for i in range(len(rooms))}
    for a, b in adj:
        nbrs[a].add(types[b])
        nbrs[b].add(types[a])
    s = 0.0
    for i, (r, t) in enumerate(zip(rooms, types, strict=True)):
        near = nbrs[i]
        if t == "garage":
            s += 0.0 if _fits_garage(r) else -20.0
            s -= 2.0 * bool(near & {"bedroom", "bathroom", "dining_room"})
        elif t == "balcony":
            s += (0.0 if r.exterior else -20.0) + 3.0 * bool(near & {"living_room", "bedroom"})
            s -= 0.2 * max(0.0, r.area - 14)
        elif t == "kitchen":
            s += 4.0 * ("dining_room" in near) + 1.5 * ("living_room" in near)
        elif t == "bathroom":
            s += 4.0 * bool(near & {"bedroom", "hallway"}) - 0.4 * max(0.0, r.area - 10)
        elif t == "living_room":
            s += r.area / 4 + 1.0 * ("hallway" in near)
        elif t == "bedroom":
            s += 1.0 * bool(near & {"hallway", "living_room"}) + 0.1 * min(r.area, 16)
        elif t == "dining_room":
            s += 1.0 * ("living_room" in near)
    return s


def _assign_types(rng: np.random.Generator, rooms: list[PlanRoom], adj) -> None:
    """Give every untyped room a type by hill-climbing on :func:`_score`."""
    free = [i for i, r in enumerate(rooms) if not r.type]
    wanted = _type_multiset(rng, len(free))
    if "garage" in wanted and not any(_fits_garage(rooms[i]) for i in free):
        wanted[wanted.index("garage")] = "bedroom" if wanted.count("bedroom") < 4 else "gym"
    order = list(rng.permutation(len(free)))
    types = [r.type for r in rooms]

    def apply(perm) -> list[str]:
        t = types.copy()
        for slot, k in zip(free, perm, strict=True):
            t[slot] = wanted[k]
        return t

    best = _score(rooms, apply(order), adj)
    for _ in range(30 * len(free)):
        i, j = rng.choice(len(free), 2, replace=len(free) < 2)
        if i == j:
            continue
        order[i], order[j] = order[j], order[i]
        s = _score(rooms, apply(order), adj)
        if s >= best:
            best = s
        else:
            order[i], order[j] = order[j], order[i]
    for room, t in zip(rooms, apply(order), strict=True):
        room.type = t


# ---------------------------------------------------------------------------------------------
# Doors

_HUBS = {"hallway": 0.0, "living_room": 0.5}
# Pairs that should not get a door if avoidable (cost added to the spanning tree edge).
_AVOID = {
    frozenset({"garage", "bedroom"}): 6.0,
    frozenset({"garage", "bathroom"}): 6.0,
    frozenset({"garage", "dining_room"}): 3.0,
    frozenset({"bathroom"}): 6.0,
    frozenset({"balcony", "kitchen"}): 3.0,
    frozenset({"balcony", "bathroom"}): 8.0,
    frozenset({"balcony", "garage"}): 8.0,
    frozenset({"balcony"}): 8.0,
    frozenset({"bathroom", "kitchen"}): 4.0,
    frozenset({"bathroom", "dining_room"}): 4.0,
    frozenset({"bathroom", "gym"}): 1.0,
}


def _edge_cost(rng: np.random.Generator, ta: str, tb: str) -> float:
    cost = 1.0 + min(_HUBS.get(ta, 1.0), _HUBS.get(tb, 1.0)) + float(rng.uniform(0, 0.8))
    if {ta, tb} == {"kitchen", "dining_room"}:
        cost -= 1.0
    return cost + _AVOID.get(frozenset({ta, tb}), 0.0)


def _doors(rng: np.random.Generator, rooms: list[PlanRoom], adj) -> list[PlanDoor]:
    """Doors along a cheapest spanning tree of the adjacency graph, plus a few extra ones."""
    costs = {e: _edge_cost(rng, rooms[e[0]].type, rooms[e[1]].type) for e in adj}
    parent = list(range(len(rooms)))

    def find(a: int) -> int:
        while parent[a] != a:
            parent[a] = parent[parent[a]]
            a = parent[a]
        return a

    chosen = []
    for e in sorted(adj, key=lambda e: costs[e]):
        ra, rb = find(e[0]), find(e[1])
        if ra != rb:
            parent[ra] = rb
            chosen.append(e)
        elif costs[e] < 2.5 and rng.random() < 0.25:
            chosen.append(e)
    doors = []
    for a, b in sorted(chosen):
        axis, coord, (lo, hi) = adj[(a, b)]
        ta, tb = rooms[a].type, rooms[b].type
        opening = (ta == tb == "hallway") or (
            {ta, tb} == {"kitchen", "dining_room"} and rng.random() < 0.5
        )
        if ta == tb == "hallway":
            span = (lo, hi)
        else:
            wr = OPENING_WIDTH if opening else DOOR_WIDTH
            width = min(_snap(float(rng.uniform(*wr))), _snap(hi - lo - 0.4))
            start = _snap(float(rng.uniform(lo + 0.2, max(lo + 0.2, hi - 0.2 - width))))
            span = (start, _snap(start + width))
        doors.append(PlanDoor(a, b, axis, coord, span, opening))
    return doors


def sample_floorplan(
    rng: np.random.Generator, n_rooms: int | None = None
) -> tuple[list[PlanRoom], list[PlanDoor]]:
    """Sample a typed floor plan with doors; every room reachable from every other.

    Args:
        rng: the generator all randomness comes from.
        n_rooms: rooms wanted (3..12), hallways included; drawn when None.

    Raises:
        FloorPlanError: when no valid plan was found in MAX_ATTEMPTS tries.
    """
    for _ in range(MAX_ATTEMPTS):
        n = int(n_rooms if n_rooms is not None else rng.choice(np.arange(3, 13)))
        rooms = _layout(rng, n)
        if not 3 <= len(rooms) <= 12:
            continue
        adj = adjacency(rooms)
        if not _connected(len(rooms), adj):
            continue
        _assign_types(rng, rooms, adj)
        doors = _doors(rng, rooms, adj)
        if _connected(len(rooms), [(d.a, d.b) for d in doors]):
            return rooms, doors
    raise FloorPlanError(f"no valid floor plan in {MAX_ATTEMPTS} attempts (n_rooms={n_rooms})")
