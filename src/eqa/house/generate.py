"""House generation: seed -> floor plan -> furnished :class:`House`.

``generate_house(seed, index)`` is a pure function of its arguments and
:data:`GENERATOR_VERSION`: house ``index`` of a seed is the same whatever else is generated.
"""

from __future__ import annotations

import os
from collections.abc import Callable
from dataclasses import replace
from pathlib import Path

import numpy as np
from scipy import ndimage

from eqa.fileio import locked
from eqa.house.catalog import CATEGORY, COLORS, ROOM_STYLE
from eqa.house.floorplan import sample_floorplan
from eqa.house.grid import OccupancyGrid
from eqa.house.model import Door, House, HouseFormatError, HouseObject, Room, load_house, save_house
from eqa.house.placement import RoomPlacer
from eqa.parallel import imap
from eqa.params import WORLD

GENERATOR_VERSION = 1
MAX_POCKET_FIXES = 20
POCKET_CANDIDATES = 8


class PlacementError(RuntimeError):
    """Furniture could not be arranged so that free space is connected."""


def house_rng(seed: int, index: int) -> np.random.Generator:
    """The generator for house ``index`` of ``seed`` (independent streams per house)."""
    return np.random.default_rng(np.random.SeedSequence([GENERATOR_VERSION, seed, index]))


def _jitter(rng: np.random.Generator, rgb: tuple[int, int, int], amount: int = 10):
    return tuple(int(np.clip(c + rng.integers(-amount, amount + 1), 0, 255)) for c in rgb)


def generate_house(seed: int, index: int = 0, n_rooms: int | None = None) -> House:
    """Generate house ``index`` of ``seed``.

    Args:
        seed: dataset seed.
        index: which house of that seed.
        n_rooms: force the number of rooms (3..12); drawn when None.
    """
    rng = house_rng(seed, index)
    plan_rooms, plan_doors = sample_floorplan(rng, n_rooms)
    rooms = []
    for i, pr in enumerate(plan_rooms):
        floor, wall = ROOM_STYLE[pr.type]
        rooms.append(Room(i, pr.type, pr.rect, _jitter(rng, floor), _jitter(rng, wall)))
    doors = [
        Door(i, (d.a, d.b), d.axis, d.coord, d.span, d.opening) for i, d in enumerate(plan_doors)
    ]
    half = WORLD.wall_thickness / 2
    objects: list[HouseObject] = []
    for room in rooms:
        x0, y0, x1, y1 = room.bbox
        spans = [(d.axis, d.coord, d.span) for d in doors if room.id in d.rooms]
        placer = RoomPlacer(rng, room.type, (x0 + half, y0 + half, x1 - half, y1 - half), spans)
        base = len(objects)
        for p in placer.populate():
            color = str(rng.choice(CATEGORY[p.category].colors))
            objects.append(
                HouseObject(
                    id=len(objects),
                    category=p.category,
                    room=room.id,
                    color=color,
                    rgb=COLORS[color],
                    position=(p.center[0], p.center[1], p.z),
                    size=p.size,
                    yaw_deg=p.yaw,
                    placement=p.placement,
                    support=None if p.support is None else base + p.support,
                    relation=p.relation,
                )
            )
    house = House(
        id=f"s{seed}_{index:05d}",
        seed=seed,
        index=index,
        generator_version=GENERATOR_VERSION,
        wall_height=WORLD.wall_height,
        wall_thickness=WORLD.wall_thickness,
        rooms=tuple(rooms),
        doors=tuple(doors),
        objects=tuple(objects),
    )
    return _open_pockets(house)


def _open_pockets(house: House) -> House:
    """Remove furniture that walls in pockets of free space, until free space is one piece.

    Room-level placement checks already keep each room walkable; this pass catches the rare
    pockets that only appear at the whole-house grid's cell alignment. Of the floor objects
    nearest the smallest pocket, it removes the first whose removal joins the pocket up.
    """
    for _ in range(MAX_POCKET_FIXES):
        grid = OccupancyGrid(house)
        labels, n = ndimage.label(grid.free)
        if n <= 1:
            return house
        sizes = np.bincount(labels.ravel())[1:]
        pocket = labels == 1 + int(sizes.argmin())
        near = ndimage.distance_transform_edt(~pocket) * grid.cell
        floor = sorted(
            (o for o in house.objects if o.on_floor),
            key=lambda o: _mask_distance(grid, near, o.footprint),
        )
        if not floor:
            break
        for o in floor[:POCKET_CANDIDATES]:
            trial = _without(house, o.id)
            if OccupancyGrid(trial).components() < n:
                house = trial
                break
        else:
            house = _without(house, floor[0].id)
    raise PlacementError(f"house {house.id}: free space still split after {MAX_POCKET_FIXES} fixes")


def _mask_distance(grid: OccupancyGrid, near: np.ndarray, rect) -> float:
    """Smallest value of the distance field ``near`` over the cells of rectangle ``rect``."""
    j0, i0 = grid.world_to_cell(rect[0], rect[1])
    j1, i1 = grid.world_to_cell(rect[2], rect[3])
    return float(near[max(i0, 0) : i1 + 1, max(j0, 0) : j1 + 1].min())


def _without(house: House, object_id: int) -> House:
    """``house`` minus an object and everything resting on or hanging above it; ids renumbered."""
    drop = {object_id}
    changed = True
    while changed:
        changed = False
        for o in house.objects:
            if o.support in drop and o.id not in drop:
                drop.add(o.id)
                changed = True
    keep = [o for o in house.objects if o.id not in drop]
    new_id = {o.id: i for i, o in enumerate(keep)}
    objects = tuple(
        replace(o, id=new_id[o.id], support=None if o.support is None else new_id[o.support])
        for o in keep
    )
    return replace(house, objects=objects)


# ---------------------------------------------------------------------------------------------
# Many houses to a folder


def house_filename(seed: int, index: int) -> str:
    """File name of house ``index`` of ``seed`` inside an output folder."""
    return f"s{seed}_{index:05d}.json"


class HouseWriter:
    """The worker of :func:`write_houses` (it holds nothing: a house is ~14 ms of Python)."""

    def write(self, job: tuple[int, int, str, bool]) -> str:
        """Write house ``index`` of ``seed`` into ``out``: "written", "kept" or "regenerated"."""
        return _write_one(*job)


def _write_one(seed: int, index: int, out: str, force: bool) -> str:
    path = Path(out) / house_filename(seed, index)
    house = generate_house(seed, index)  # cheap (~14 ms): every existing file is checked
    if not force and path.exists():
        try:
            if path.read_bytes() == house.to_json().encode():
                return "kept"
            h = load_house(path)
            edited = h.generator_version == GENERATOR_VERSION and (h.seed, h.index) == (seed, index)
        except (HouseFormatError, OSError):
            edited = False  # a corrupt or stale file is regenerated
        if edited:
            save_house(house, path)
            return "regenerated"
    save_house(house, path)
    return "written"


@locked("out", "house generation")
def write_houses(
    seed: int,
    n: int,
    out: str | os.PathLike,
    workers: int = 1,
    force: bool = False,
    progress: Callable[[int], None] | None = None,
) -> dict[str, int]:
    """Generate houses 0..n-1 of ``seed`` into ``out`` as JSON; resumable.

    Files that already hold exactly the house the seed gives are kept unless ``force``; a file
    of the same seed and index whose content differs (edited by hand) is ``regenerated`` from
    the seed, so that a folder always holds the seed's houses. Each file is written atomically,
    so an interrupted run leaves no partial file behind and a rerun continues where it stopped.

    Returns:
        Counts of files ``written``, ``kept`` and ``regenerated``.
    """
    Path(out).mkdir(parents=True, exist_ok=True)
    jobs = [(seed, i, str(out), force) for i in range(n)]
    counts = {"written": 0, "kept": 0, "regenerated": 0}
    for r in imap(HouseWriter.write, jobs, workers, HouseWriter):
        counts[r] += 1
        if progress:
            progress(1)
    return counts
