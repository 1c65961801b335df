"""Object placement: the catalogue's rules applied inside one room.

Invariants every placed object keeps (and tests check over many seeds):
floor footprints never overlap; footprints stay inside the room's walls; door approaches stay
clear; the agent can still walk between all doors of the room and reach every floor object;
``on`` objects rest on their support's top inside its footprint, ``above`` objects hang over it.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy import ndimage

from eqa.house.catalog import ANCHORS, CATEGORIES, CATEGORY, OBJECTS_PER_ROOM, Category
from eqa.house.model import Rect, footprint_of
from eqa.params import AGENT, WORLD

TRIES_PER_OBJECT = 25
DOOR_CLEARANCE = 0.9  # depth kept free in front of a door (m)
WALKWAY = 0.6  # minimum distance of "middle" objects from the walls (m)
REACH = 0.7  # a floor object must have walkable space within this distance (m)
CHECK_CELL = 0.1  # resolution of the walkability check (m)
CHECK_MARGIN = 0.06  # body radius added in the walkability check (m)
POCKET_MARGIN = 0.03  # body radius removed in the pocket check (m)


@dataclass
class Placed:
    """An object placed in a room (before it becomes a HouseObject)."""

    category: str
    size: tuple[float, float, float]
    yaw: int
    center: tuple[float, float]
    z: float
    placement: str
    support: int | None = None  # index into the room's placed list
    relation: str | None = None

    @property
    def footprint(self) -> Rect:
        """World (x0, y0, x1, y1) of the footprint."""
        return footprint_of(self.center, self.size, self.yaw)

    @property
    def top(self) -> float:
        """Height of the object's top (m)."""
        return self.z + self.size[2]


def _r(v: float) -> float:
    return round(float(v), 3)


def overlaps(a: Rect, b: Rect, gap: float = 0.0) -> bool:
    """True when rectangles ``a`` and ``b`` (grown by ``gap``) overlap with positive area."""
    return a[0] < b[2] + gap and b[0] < a[2] + gap and a[1] < b[3] + gap and b[1] < a[3] + gap


def inside(a: Rect, b: Rect, tol: float = 1e-6) -> bool:
    """True when rectangle ``a`` lies inside ``b``."""
    return a[0] >= b[0] - tol and a[1] >= b[1] - tol and a[2] <= b[2] + tol and a[3] <= b[3] + tol


# Yaw that puts an object's back against each wall: S (y0), E (x1), N (y1), W (x0).
_WALL_YAW = {"S": 0, "E": 90, "N": 180, "W": 270}


class RoomPlacer:
    """Places catalogue objects inside one room's interior, keeping the invariants."""

    def __init__(
        self,
        rng: np.random.Generator,
        room_type: str,
        interior: Rect,
        door_spans: list[tuple[str, float, tuple[float, float]]],
    ):
        """Prepare placement in a room.

        Args:
            rng: the house's generator.
            room_type: catalogue room type.
            interior: room rectangle shrunk by half a wall thickness.
            door_spans: (axis, coord, span) of every door in the room's walls.
        """
        self.rng = rng
        self.type = room_type
        self.interior = interior
        self.placed: list[Placed] = []
        self.clear: list[Rect] = []  # door approaches
        self.entries: list[tuple[float, float]] = []  # points just inside each door
        x0, y0, x1, y1 = interior
        for axis, coord, (lo, hi) in door_spans:
            mid = 0.5 * (lo + hi)
            if axis == "x":
                sign = 1 if abs(coord - x0) < abs(coord - x1) else -1
                far = coord + sign * DOOR_CLEARANCE
                self.clear.append((min(coord, far), lo - 0.15, max(coord, far), hi + 0.15))
                self.entries.append((coord + sign * (0.05 + AGENT.radius + CHECK_CELL), mid))
            else:
                sign = 1 if abs(coord - y0) < abs(coord - y1) else -1
                far = coord + sign * DOOR_CLEARANCE
                self.clear.append((lo - 0.15, min(coord, far), hi + 0.15, max(coord, far)))
                self.entries.append((mid, coord + sign * (0.05 + AGENT.radius + CHECK_CELL)))

    # -- choosing what to place -----------------------------------------------------------------

    def wishlist(self) -> list[str]:
        """Categories to try, in placement order (supports before what they support)."""
        lo, hi = OBJECTS_PER_ROOM[self.type]
        n = int(self.rng.integers(lo, hi + 1))
        names = list(ANCHORS[self.type])
        pool = [c for c in CATEGORIES if self.type in c.rooms]
        w = np.array([c.rooms[self.type] for c in pool])
        counts = {c: names.count(c) for c in CATEGORY}
        for _ in range(40):
            if len(names) >= n or not pool:
                break
            c = pool[int(self.rng.choice(len(pool), p=w / w.sum()))]
            if counts[c.name] < c.max_per_room:
                counts[c.name] += 1
                names.append(c.name)
        rank = {"wall": 0, "corner": 0, "middle": 0, "beside": 1, "on": 2, "above": 3}

        def key(name: str) -> tuple[int, float]:
            c = CATEGORY[name]
            return (rank[c.placement], -c.size[0][1] * c.size[1][1])

        return sorted(names, key=key)

    def populate(self) -> list[Placed]:
        """Place the room's wishlist; objects that find no valid spot are skipped."""
        for name in self.wishlist():
            self.place(CATEGORY[name])
        return self.placed

    # -- one object -----------------------------------------------------------------------------

    def place(self, cat: Category) -> Placed | None:
        """Try to place one object of ``cat``; returns it, or None when no spot was valid."""
        for _ in range(TRIES_PER_OBJECT):
            size = tuple(_r(self.rng.uniform(lo, hi)) for lo, hi in cat.size)
            cand = getattr(self, f"_{cat.placement}")(cat, size)
            if cand is not None and self._valid(cand):
                self.placed.append(cand)
                return cand
        return None

    def _wall(self, cat: Category, size) -> Placed | None:
        side = str(self.rng.choice(["S", "E", "N", "W"]))
        return self._against(cat, size, side, None)

    def _corner(self, cat: Category, size) -> Placed | None:
        corner = str(self.rng.choice(["SW", "SE", "NW", "NE"]))
        side = corner[int(self.rng.integers(2))]
        other = corner.replace(side, "")
        other = {"S": "S", "N": "N", "W": "W", "E": "E"}[other]
        return self._against(cat, size, side, other)

    def _against(self, cat, size, side: str, corner: str | None) -> Placed | None:
        """Back against wall ``side``; pushed into the ``corner`` wall when given."""
        yaw = _WALL_YAW[side]
        w, d, _ = size
        fw, fd = (d, w) if yaw % 180 == 90 else (w, d)
        x0, y0, x1, y1 = self.interior
        if fw > x1 - x0 or fd > y1 - y0:
            return None
        gap = 0.01
        cx = float(self.rng.uniform(x0 + fw / 2, x1 - fw / 2))
        cy = float(self.rng.uniform(y0 + fd / 2, y1 - fd / 2))
        for wall in (side, corner):
            if wall == "S":
                cy = y0 + fd / 2 + gap
            elif wall == "N":
                cy = y1 - fd / 2 - gap
            elif wall == "W":
                cx = x0 + fw / 2 + gap
            elif wall == "E":
                cx = x1 - fw / 2 - gap
        return Placed(cat.name, size, yaw, (_r(cx), _r(cy)), 0.0, cat.placement)

    def _middle(self, cat: Category, size) -> Placed | None:
        yaw = int(self.rng.choice([0, 90, 180, 270]))
        w, d, _ = size
        fw, fd = (d, w) if yaw % 180 == 90 else (w, d)
        x0, y0, x1, y1 = self.interior
        for margin in (WALKWAY, 0.45):
            lx, hx = x0 + margin + fw / 2, x1 - margin - fw / 2
            ly, hy = y0 + margin + fd / 2, y1 - margin - fd / 2
            if lx <= hx and ly <= hy:
                c = (_r(self.rng.uniform(lx, hx)), _r(self.rng.uniform(ly, hy)))
                return Placed(cat.name, size, yaw, c, 0.0, cat.placement)
        return None

    def _supports(self, cat: Category) -> list[int]:
        return [i for i, p in enumerate(self.placed) if p.category in cat.supports]

    def _beside(self, cat: Category, size) -> Placed | None:
        idx = self._supports(cat)
        if not idx:
            return None
        k = int(self.rng.choice(idx))
        s = self.placed[k]
        sx0, sy0, sx1, sy1 = s.footprint
        gap = float(self.rng.uniform(0.03, 0.15))
        w, d, _ = size
        if cat.name in ("nightstand", "side_table"):
            # Same orientation as the support, to its left or right, backs aligned.
            yaw = s.yaw
            fw, fd = (d, w) if yaw % 180 == 90 else (w, d)
            left = bool(self.rng.integers(2))
            if yaw % 180 == 0:
                cx = sx0 - gap - fw / 2 if left else sx1 + gap + fw / 2
                cy = sy0 + fd / 2 if yaw == 0 else sy1 - fd / 2
            else:
                cy = sy0 - gap - fd / 2 if left else sy1 + gap + fd / 2
                cx = sx1 - fw / 2 if yaw == 90 else sx0 + fw / 2
        else:
            # Facing the support from one of its sides (office chairs only from its front).
            fronts = {0: "N", 90: "W", 180: "S", 270: "E"}
            side = (
                fronts[s.yaw]
                if cat.name == "office_chair"
                else str(self.rng.choice(["S", "E", "N", "W"]))
            )
            yaw = {"N": 180, "S": 0, "E": 90, "W": 270}[side]
            fw, fd = (d, w) if yaw % 180 == 90 else (w, d)
            if side in ("N", "S"):
                cx = float(self.rng.uniform(sx0 + fw / 2, max(sx0 + fw / 2, sx1 - fw / 2)))
                cy = sy1 + gap + fd / 2 if side == "N" else sy0 - gap - fd / 2
            else:
                cy = float(self.rng.uniform(sy0 + fd / 2, max(sy0 + fd / 2, sy1 - fd / 2)))
                cx = sx1 + gap + fw / 2 if side == "E" else sx0 - gap - fw / 2
        return Placed(cat.name, size, yaw, (_r(cx), _r(cy)), 0.0, cat.placement)

    def _on(self, cat: Category, size) -> Placed | None:
        idx = self._supports(cat)
        if not idx:
            return None
        k = int(self.rng.choice(idx))
        s = self.placed[k]
        yaw = s.yaw
        w, d, _ = size
        fw, fd = (d, w) if yaw % 180 == 90 else (w, d)
        sx0, sy0, sx1, sy1 = s.footprint
        m = 0.03
        if fw > sx1 - sx0 - 2 * m or fd > sy1 - sy0 - 2 * m:
            return None
        cx = _r(self.rng.uniform(sx0 + m + fw / 2, sx1 - m - fw / 2))
        cy = _r(self.rng.uniform(sy0 + m + fd / 2, sy1 - m - fd / 2))
        return Placed(cat.name, size, yaw, (cx, cy), _r(s.top), "on", k, "on")

    def _above(self, cat: Category, size) -> Placed | None:
        idx = [i for i in self._supports(cat) if cat.ceiling or self.placed[i].placement == "wall"]
        if not idx:
            return None
        k = int(self.rng.choice(idx))
        s = self.placed[k]
        sx0, sy0, sx1, sy1 = s.footprint
        w, d, h = size
        if cat.ceiling:
            z = WORLD.wall_height - h
            if z < s.top + 0.5:
                return None
            c = (_r(0.5 * (sx0 + sx1)), _r(0.5 * (sy0 + sy1)))
            return Placed(cat.name, size, s.yaw, c, _r(z), "above", k, "above")
        # Flush with the wall the support stands against, over the support's width.
        yaw = s.yaw
        fw, fd = (d, w) if yaw % 180 == 90 else (w, d)
        z = _r(s.top + self.rng.uniform(0.15, 0.45))
        if z + h > WORLD.wall_height - 0.1:
            return None
        ix0, iy0, ix1, iy1 = self.interior
        if yaw % 180 == 0:
            if fw > sx1 - sx0:
                return None
            cx = float(self.rng.uniform(sx0 + fw / 2, sx1 - fw / 2))
            cy = iy0 + fd / 2 + 0.005 if yaw == 0 else iy1 - fd / 2 - 0.005
        else:
            if fd > sy1 - sy0:
                return None
            cy = float(self.rng.uniform(sy0 + fd / 2, sy1 - fd / 2))
            cx = ix1 - fw / 2 - 0.005 if yaw == 90 else ix0 + fw / 2 + 0.005
        return Placed(cat.name, size, yaw, (_r(cx), _r(cy)), z, "above", k, "above")

    # -- validity -------------------------------------------------------------------------------

    def _valid(self, p: Placed) -> bool:
        fp = p.footprint
        if not inside(fp, self.interior):
            return False
        if p.relation == "on":
            return not any(
                q.support == p.support and q.relation == "on" and overlaps(fp, q.footprint, 0.02)
                for q in self.placed
            )
        if p.relation == "above":
            return not any(
                q.relation == "above" and overlaps(fp, q.footprint, 0.05) for q in self.placed
            )
        if any(overlaps(fp, c) for c in self.clear):
            return False
        if any(q.relation is None and overlaps(fp, q.footprint, 0.02) for q in self.placed):
            return False
        return self._walkable([q.footprint for q in self.placed if q.relation is None] + [fp])

    def _free(self, footprints: list[Rect], r: float, cell: float) -> np.ndarray:
        """Cells (at ``cell`` m) whose centre a disc of radius ``r`` can occupy."""
        x0, y0, x1, y1 = self.interior
        xs = x0 + (np.arange(int(np.ceil((x1 - x0) / cell))) + 0.5) * cell
        ys = y0 + (np.arange(int(np.ceil((y1 - y0) / cell))) + 0.5) * cell
        free = (
            (xs[None, :] > x0 + r)
            & (xs[None, :] < x1 - r)
            & (ys[:, None] > y0 + r)
            & (ys[:, None] < y1 - r)
        )
        for fx0, fy0, fx1, fy1 in footprints:
            dx = np.maximum(np.maximum(fx0 - xs, xs - fx1), 0.0)
            dy = np.maximum(np.maximum(fy0 - ys, ys - fy1), 0.0)
            free &= dx[None, :] ** 2 + dy[:, None] ** 2 > r * r
        return free

    def _walkable(self, footprints: list[Rect]) -> bool:
        """Free space stays one piece that touches every door and comes near every object.

        Checked twice, to survive any alignment of the house's grid: with a body wider than
        the agent's (every passage kept is a grid cell wider than needed), and, at a finer
        resolution, with a narrower one (no pocket the agent would fit in gets walled in).
        """
        if ndimage.label(self._free(footprints, AGENT.radius - POCKET_MARGIN, 0.05))[1] != 1:
            return False
        free = self._free(footprints, AGENT.radius + CHECK_MARGIN, CHECK_CELL)
        if ndimage.label(free)[1] != 1:
            return False
        x0, y0, _, _ = self.interior
        ny, nx = free.shape
        for ex, ey in self.entries:
            j = min(max(int((ex - x0) / CHECK_CELL), 0), nx - 1)
            i = min(max(int((ey - y0) / CHECK_CELL), 0), ny - 1)
            if not free[i, j]:
                return False
        reach = ndimage.binary_dilation(free, iterations=int(round(REACH / CHECK_CELL)))
        for fx0, fy0, fx1, fy1 in footprints:
            j0 = max(int((fx0 - x0) / CHECK_CELL), 0)
            j1 = min(int(np.ceil((fx1 - x0) / CHECK_CELL)), nx)
            i0 = max(int((fy0 - y0) / CHECK_CELL), 0)
            i1 = min(int(np.ceil((fy1 - y0) / CHECK_CELL)), ny)
            if not reach[i0:i1, j0:j1].any():
                return False
        return True
