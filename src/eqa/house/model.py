"""House data model and its versioned JSON format.

A house is pure data: axis-aligned rectangular rooms that tile a rectilinear footprint, doors
(gaps in the wall between two rooms) and objects. Units are metres, z is up, x/y horizontal.

An object is an axis-aligned box in its local frame (``size`` = width along local x, depth along
local y, height), rotated about z by ``yaw_deg`` (a multiple of 90) around its footprint centre
``position[:2]``; ``position[2]`` is the height of its base. Local +y is the object's front, so an
object with yaw 0 stands with its back to a wall at smaller y.

The JSON layout is documented in ``docs/FORMATS.md``. ``save_house`` writes it atomically (a
temporary file, then a rename); ``load_house`` validates every field and raises
:class:`HouseFormatError` naming the field and the file.
"""

from __future__ import annotations

import json
import math
import os
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

from eqa.fileio import atomic_write_text

FORMAT_NAME = "eqa-house"
FORMAT_VERSION = 1
MAX_COORD = 500.0  # m: every number in a house file lies within +- this
MAX_ROOMS = 254  # room ids + 1 are packed into 8 bits of the semantic render
MAX_OBJECTS = 4096  # instance ids + 1 fit 15 bits; 4096 keeps a loaded house small
MAX_FILE_BYTES = 16 << 20  # a generated house is ~20 KB
OVERLAP_TOLERANCE = 1e-6  # m / m^2: shared walls and flush objects are not overlaps

Rect = tuple[float, float, float, float]  # (x0, y0, x1, y1)


def footprint_of(center: tuple[float, float], size: tuple, yaw_deg: int) -> Rect:
    """World (x0, y0, x1, y1) of a box of ``size`` (w, d, ...) turned by a multiple of 90 deg."""
    w, d = size[0], size[1]
    if yaw_deg % 180 == 90:
        w, d = d, w
    cx, cy = center
    return (cx - w / 2, cy - d / 2, cx + w / 2, cy + d / 2)


class HouseFormatError(ValueError):
    """A house file is malformed, of another version, or inconsistent."""


@dataclass(frozen=True)
class Room:
    """A rectangular room. ``bbox`` is (x0, y0, x1, y1) of its wall centre lines."""

    id: int
    type: str
    bbox: Rect
    floor_rgb: tuple[int, int, int]
    wall_rgb: tuple[int, int, int]

    @property
    def area(self) -> float:
        """Floor area in square metres (to the wall centre lines)."""
        x0, y0, x1, y1 = self.bbox
        return (x1 - x0) * (y1 - y0)


@dataclass(frozen=True)
class Door:
    """A gap in the wall on the line ``axis = coord`` between two rooms.

    ``axis`` is "x" for a wall on a line of constant x (the gap spans y) and "y" for a wall on a
    line of constant y (the gap spans x). ``span`` is (start, end) along the wall. An ``opening``
    is a full-height gap with no lintel (corridor joints, open kitchens).
    """

    id: int
    rooms: tuple[int, int]
    axis: str
    coord: float
    span: tuple[float, float]
    opening: bool = False

    @property
    def width(self) -> float:
        """Clear width of the gap in metres."""
        return self.span[1] - self.span[0]

    @property
    def center(self) -> tuple[float, float]:
        """The (x, y) centre of the gap."""
        mid = 0.5 * (self.span[0] + self.span[1])
        return (self.coord, mid) if self.axis == "x" else (mid, self.coord)


@dataclass(frozen=True)
class HouseObject:
    """One object instance; see the module docstring for the frame conventions.

    ``relation`` is "on" (resting on ``support``), "above" (hanging above ``support``) or
    None (standing on the floor). ``placement`` is the catalogue rule that placed it.
    """

    id: int
    category: str
    room: int
    color: str
    rgb: tuple[int, int, int]
    position: tuple[float, float, float]
    size: tuple[float, float, float]
    yaw_deg: int
    placement: str
    support: int | None = None
    relation: str | None = None

    @property
    def footprint(self) -> Rect:
        """World-frame (x0, y0, x1, y1) of the object's footprint."""
        return footprint_of(self.position[:2], self.size, self.yaw_deg)

    @property
    def z_range(self) -> tuple[float, float]:
        """(bottom, top) heights in metres."""
        return (self.position[2], self.position[2] + self.size[2])

    @property
    def bbox3d(self) -> tuple[float, float, float, float, float, float]:
        """World axis-aligned box (x0, y0, z0, x1, y1, z1)."""
        x0, y0, x1, y1 = self.footprint
        z0, z1 = self.z_range
        return (x0, y0, z0, x1, y1, z1)

    @property
    def on_floor(self) -> bool:
        """True for objects that stand on the floor (and so block the agent)."""
        return self.relation is None


@dataclass(frozen=True)
class House:
    """A whole house: rooms, doors and objects, plus its provenance."""

    id: str
    seed: int
    index: int
    generator_version: int
    wall_height: float
    wall_thickness: float
    rooms: tuple[Room, ...]
    doors: tuple[Door, ...]
    objects: tuple[HouseObject, ...] = field(default=())

    @property
    def bounds(self) -> Rect:
        """(x0, y0, x1, y1) of the union of all rooms."""
        xs0, ys0, xs1, ys1 = zip(*(r.bbox for r in self.rooms), strict=True)
        return (min(xs0), min(ys0), max(xs1), max(ys1))

    def room(self, room_id: int) -> Room:
        """The room with this id."""
        return self.rooms[room_id]

    def objects_in(self, room_id: int) -> list[HouseObject]:
        """Objects whose room is ``room_id``."""
        return [o for o in self.objects if o.room == room_id]

    def to_dict(self) -> dict[str, Any]:
        """The JSON-ready dict of the versioned format."""
        d = _jsonable(asdict(self))
        return {
            "format": FORMAT_NAME,
            "version": FORMAT_VERSION,
            "id": d.pop("id"),
            "generator": {
                "version": d.pop("generator_version"),
                "seed": d.pop("seed"),
                "index": d.pop("index"),
            },
            **d,
        }

    def to_json(self) -> str:
        """Canonical JSON text (stable key order, one object per line for diffs)."""
        return json.dumps(self.to_dict(), indent=1, sort_keys=False) + "\n"


def _jsonable(v: Any) -> Any:
    """Tuples to lists, recursively, so the dict equals what ``json.loads`` gives back."""
    if isinstance(v, dict):
        return {k: _jsonable(x) for k, x in v.items()}
    if isinstance(v, list | tuple):
        return [_jsonable(x) for x in v]
    return v


# ---------------------------------------------------------------------------------------------
# Loading with validation


class _Reader:
    """Reads typed fields from parsed JSON, raising errors that name the field and the file."""

    def __init__(self, source: str):
        self.source = source

    def fail(self, path: str, problem: str) -> HouseFormatError:
        return HouseFormatError(
            f"{self.source}: field '{path}' {problem}. "
            "Regenerate the file with `eqa houses generate` or fix that field."
        )

    def get(self, d: Any, key: str, path: str) -> Any:
        if not isinstance(d, dict):
            raise self.fail(path, "must be an object")
        if key not in d:
            raise self.fail(f"{path}.{key}" if path else key, "is missing")
        return d[key]

    def num(self, v: Any, path: str) -> float:
        if isinstance(v, bool) or not isinstance(v, int | float):
            raise self.fail(path, f"must be a number, got {type(v).__name__}")
        if not math.isfinite(v):
            raise self.fail(path, f"must be a finite number, got {v}")
        if abs(v) > MAX_COORD:
            raise self.fail(path, f"must lie within +-{MAX_COORD:g} m, got {v}")
        return float(v) if isinstance(v, float) else v

    def positive(self, v: Any, path: str) -> float:
        v = self.num(v, path)
        if v <= 0:
            raise self.fail(path, f"must be positive, got {v}")
        return v

    def rgb(self, v: Any, path: str) -> tuple:
        c = self.tup(v, 3, path, "int")
        if not all(0 <= x <= 255 for x in c):
            raise self.fail(path, f"must hold colour components in 0..255, got {list(c)}")
        return c

    def choice(self, v: Any, path: str, allowed, what: str) -> str:
        v = self.str_(v, path)
        if v not in allowed:
            raise self.fail(path, f"is an unknown {what} {v!r} (see eqa.house.catalog)")
        return v

    def int_(self, v: Any, path: str) -> int:
        if isinstance(v, bool) or not isinstance(v, int):
            raise self.fail(path, f"must be an integer, got {type(v).__name__}")
        return v

    def str_(self, v: Any, path: str) -> str:
        if not isinstance(v, str):
            raise self.fail(path, f"must be a string, got {type(v).__name__}")
        return v

    def tup(self, v: Any, n: int, path: str, kind: str = "num") -> tuple:
        if not isinstance(v, list) or len(v) != n:
            raise self.fail(path, f"must be a list of {n} numbers")
        conv = self.num if kind == "num" else self.int_
        return tuple(conv(x, f"{path}[{i}]") for i, x in enumerate(v))

    def opt(self, d: dict, key: str, path: str, conv) -> Any:
        v = d.get(key)
        return None if v is None else conv(v, f"{path}.{key}")


def house_from_dict(d: Any, source: str = "<dict>") -> House:
    """Build a :class:`House` from its JSON dict, validating every field's type and value.

    Values: numbers finite and within +-MAX_COORD m, sizes positive, colours in 0..255, room
    types, categories and colours from the catalogue, rooms that do not overlap, objects inside
    their room, and at most MAX_ROOMS rooms and MAX_OBJECTS objects (the semantic id space and a
    bound that keeps a house small in memory).
    """
    from eqa.house.catalog import CATEGORY, COLORS, ROOM_TYPES

    r = _Reader(source)
    fmt = r.get(d, "format", "")
    if fmt != FORMAT_NAME:
        raise r.fail("format", f"must be '{FORMAT_NAME}', got {fmt!r}")
    version = r.get(d, "version", "")
    if version != FORMAT_VERSION:
        raise HouseFormatError(
            f"{source}: field 'version' is {version!r} but this eqa reads version "
            f"{FORMAT_VERSION}. Regenerate the house with this version's `eqa houses generate`."
        )
    gen = r.get(d, "generator", "")
    rooms = []
    for i, rd in enumerate(_list(r, d, "rooms")):
        p = f"rooms[{i}]"
        rooms.append(
            Room(
                id=r.int_(r.get(rd, "id", p), f"{p}.id"),
                type=r.choice(r.get(rd, "type", p), f"{p}.type", ROOM_TYPES, "room type"),
                bbox=r.tup(r.get(rd, "bbox", p), 4, f"{p}.bbox"),
                floor_rgb=r.rgb(r.get(rd, "floor_rgb", p), f"{p}.floor_rgb"),
                wall_rgb=r.rgb(r.get(rd, "wall_rgb", p), f"{p}.wall_rgb"),
            )
        )
        if rooms[-1].id != i:
            raise r.fail(f"{p}.id", f"must equal its position {i}")
        x0, y0, x1, y1 = rooms[-1].bbox
        if not (x1 > x0 and y1 > y0):
            raise r.fail(f"{p}.bbox", "must have x1 > x0 and y1 > y0")
    if not rooms:
        raise r.fail("rooms", "must hold at least one room")
    if len(rooms) > MAX_ROOMS:
        raise r.fail("rooms", f"holds {len(rooms)} rooms, at most {MAX_ROOMS} are allowed")
    for a in rooms:
        for b in rooms[: a.id]:
            if _overlap(a.bbox, b.bbox) > OVERLAP_TOLERANCE:
                raise r.fail(f"rooms[{a.id}].bbox", f"overlaps room {b.id}'s")
    doors = []
    for i, dd in enumerate(_list(r, d, "doors")):
        p = f"doors[{i}]"
        pair = r.tup(r.get(dd, "rooms", p), 2, f"{p}.rooms", "int")
        if not all(0 <= k < len(rooms) for k in pair):
            raise r.fail(f"{p}.rooms", f"names a room outside 0..{len(rooms) - 1}")
        axis = r.str_(r.get(dd, "axis", p), f"{p}.axis")
        if axis not in ("x", "y"):
            raise r.fail(f"{p}.axis", f"must be 'x' or 'y', got {axis!r}")
        doors.append(
            Door(
                id=r.int_(r.get(dd, "id", p), f"{p}.id"),
                rooms=pair,
                axis=axis,
                coord=r.num(r.get(dd, "coord", p), f"{p}.coord"),
                span=_span(r, r.get(dd, "span", p), f"{p}.span"),
                opening=bool(dd.get("opening", False)),
            )
        )
    objects = []
    object_dicts = _list(r, d, "objects")
    if len(object_dicts) > MAX_OBJECTS:
        raise r.fail("objects", f"holds {len(object_dicts)} objects, at most {MAX_OBJECTS} fit")
    for i, od in enumerate(object_dicts):
        p = f"objects[{i}]"
        room = r.int_(r.get(od, "room", p), f"{p}.room")
        if not 0 <= room < len(rooms):
            raise r.fail(f"{p}.room", f"names a room outside 0..{len(rooms) - 1}")
        relation = r.opt(od, "relation", p, r.str_)
        if relation not in (None, "on", "above"):
            raise r.fail(f"{p}.relation", f"must be null, 'on' or 'above', got {relation!r}")
        objects.append(
            HouseObject(
                id=r.int_(r.get(od, "id", p), f"{p}.id"),
                category=r.choice(
                    r.get(od, "category", p), f"{p}.category", CATEGORY, "object category"
                ),
                room=room,
                color=r.choice(r.get(od, "color", p), f"{p}.color", COLORS, "colour"),
                rgb=r.rgb(r.get(od, "rgb", p), f"{p}.rgb"),
                position=r.tup(r.get(od, "position", p), 3, f"{p}.position"),
                size=tuple(
                    r.positive(v, f"{p}.size[{k}]")
                    for k, v in enumerate(r.tup(r.get(od, "size", p), 3, f"{p}.size"))
                ),
                yaw_deg=r.int_(r.get(od, "yaw_deg", p), f"{p}.yaw_deg"),
                placement=r.str_(r.get(od, "placement", p), f"{p}.placement"),
                support=r.opt(od, "support", p, r.int_),
                relation=relation,
            )
        )
        if objects[-1].id != i:
            raise r.fail(f"{p}.id", f"must equal its position {i}")
        if objects[-1].yaw_deg % 90 != 0:
            raise r.fail(f"{p}.yaw_deg", "must be a multiple of 90")
        fx0, fy0, fx1, fy1 = objects[-1].footprint
        rx0, ry0, rx1, ry1 = rooms[room].bbox
        t = OVERLAP_TOLERANCE
        if fx0 < rx0 - t or fy0 < ry0 - t or fx1 > rx1 + t or fy1 > ry1 + t:
            raise r.fail(f"{p}.position", f"puts the object outside its room {room}")
    for o in objects:
        if (o.support is None) != (o.relation is None):
            raise r.fail(f"objects[{o.id}].support", "and 'relation' must be both set or both null")
        if o.support is not None and not 0 <= o.support < len(objects):
            raise r.fail(f"objects[{o.id}].support", "names an object that does not exist")
    return House(
        id=r.str_(r.get(d, "id", ""), "id"),
        seed=r.int_(r.get(gen, "seed", "generator"), "generator.seed"),
        index=r.int_(r.get(gen, "index", "generator"), "generator.index"),
        generator_version=r.int_(r.get(gen, "version", "generator"), "generator.version"),
        wall_height=r.positive(r.get(d, "wall_height", ""), "wall_height"),
        wall_thickness=r.positive(r.get(d, "wall_thickness", ""), "wall_thickness"),
        rooms=tuple(rooms),
        doors=tuple(doors),
        objects=tuple(objects),
    )


def _overlap(a: Rect, b: Rect) -> float:
    """Area (m^2) of the intersection of two boxes."""
    w = min(a[2], b[2]) - max(a[0], b[0])
    h = min(a[3], b[3]) - max(a[1], b[1])
    return max(w, 0.0) * max(h, 0.0)


def _span(r: _Reader, v: Any, path: str) -> tuple:
    s = r.tup(v, 2, path)
    if not s[1] > s[0]:
        raise r.fail(path, f"must have end > start, got {list(s)}")
    return s


def _list(r: _Reader, d: Any, key: str) -> list:
    v = r.get(d, key, "")
    if not isinstance(v, list):
        raise r.fail(key, "must be a list")
    return v


def load_house(path: str | os.PathLike) -> House:
    """Read and validate a house JSON file."""
    path = Path(path)
    fix = "Generate houses with `eqa houses generate --out DIR`."
    try:
        if path.stat().st_size > MAX_FILE_BYTES:
            raise HouseFormatError(
                f"{path}: {path.stat().st_size} bytes, more than a house file may hold "
                f"({MAX_FILE_BYTES}). {fix}"
            )
        text = path.read_bytes().decode("utf-8")
    except FileNotFoundError:
        raise HouseFormatError(f"{path}: no such file. {fix}") from None
    except IsADirectoryError:
        raise HouseFormatError(f"{path}: is a folder, not a house JSON file. {fix}") from None
    except UnicodeDecodeError as e:
        raise HouseFormatError(
            f"{path}: not UTF-8 text ({e.reason} at byte {e.start}). {fix}"
        ) from None
    try:
        d = json.loads(text)
    except json.JSONDecodeError as e:
        raise HouseFormatError(
            f"{path}: not valid JSON ({e.msg} at line {e.lineno}, column {e.colno}). "
            "The file is corrupt; regenerate it with `eqa houses generate`."
        ) from None
    return house_from_dict(d, str(path))


def save_house(house: House, path: str | os.PathLike) -> None:
    """Write ``house`` as JSON, atomically."""
    atomic_write_text(path, house.to_json())
