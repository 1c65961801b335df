"""House -> one triangle mesh with per-vertex colour, normal and semantic ids.

The mesh is a flat triangle list (no index buffer; three vertices per triangle) so that every
face carries its own normal and ids: this is what the renderer uploads as one vertex buffer.
Semantic ids per vertex:

- ``instance``: object id + 1, 0 for structure (walls, floors, ceilings);
- ``category``: :data:`eqa.house.catalog.SEMANTIC_ID` (0 none, then wall, floor, ceiling, objects);
- ``room``: room id + 1, 0 for the outside faces of the house.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cache

import numpy as np

from eqa.house.catalog import (
    CATEGORY,
    CEILING_RGB,
    COLORS,
    EXTERIOR_RGB,
    PART_RGB,
    SEMANTIC_ID,
)
from eqa.house.model import House, HouseObject
from eqa.house.walls import wall_pieces

SEGMENTS = 12  # around cylinders, cones and spheres
LIGHT_DIR = np.array([0.35, 0.55, 0.76])  # towards the light, world frame
AMBIENT, DIFFUSE = 0.58, 0.42


@dataclass
class Mesh:
    """A triangle list: arrays of length 3 * n_triangles."""

    positions: np.ndarray  # (V, 3) float32, metres, z up
    normals: np.ndarray  # (V, 3) float32, unit
    colors: np.ndarray  # (V, 3) uint8
    instance: np.ndarray  # (V,) int32
    category: np.ndarray  # (V,) int32
    room: np.ndarray  # (V,) int32

    @property
    def n_triangles(self) -> int:
        """Number of triangles."""
        return len(self.positions) // 3

    @property
    def nbytes(self) -> int:
        """Memory held by the arrays."""
        return sum(
            a.nbytes
            for a in (
                self.positions,
                self.normals,
                self.colors,
                self.instance,
                self.category,
                self.room,
            )
        )


# ---------------------------------------------------------------------------------------------
# Unit primitives: triangle lists (positions, normals) in the unit cube [0, 1]^3.


def _quad(a, b, c, d) -> np.ndarray:
    """Two triangles of the quad a-b-c-d (counter-clockwise seen from outside)."""
    return np.array([a, b, c, a, c, d], dtype=np.float64)


def _unit_box() -> tuple[np.ndarray, np.ndarray]:
    p = []
    n = []
    faces = {
        (0, 0, -1): [(0, 0, 0), (0, 1, 0), (1, 1, 0), (1, 0, 0)],
        (0, 0, 1): [(0, 0, 1), (1, 0, 1), (1, 1, 1), (0, 1, 1)],
        (0, -1, 0): [(0, 0, 0), (1, 0, 0), (1, 0, 1), (0, 0, 1)],
        (0, 1, 0): [(0, 1, 0), (0, 1, 1), (1, 1, 1), (1, 1, 0)],
        (-1, 0, 0): [(0, 0, 0), (0, 0, 1), (0, 1, 1), (0, 1, 0)],
        (1, 0, 0): [(1, 0, 0), (1, 1, 0), (1, 1, 1), (1, 0, 1)],
    }
    for normal, quad in faces.items():
        p.append(_quad(*quad))
        n.append(np.tile(normal, (6, 1)))
    return np.concatenate(p), np.concatenate(n).astype(np.float64)


def _ring(k: int) -> tuple[np.ndarray, np.ndarray]:
    t = np.linspace(0, 2 * np.pi, k + 1)
    return np.cos(t), np.sin(t)


def _unit_cylinder(top_radius: float, segments: int) -> tuple[np.ndarray, np.ndarray]:
    """Cylinder (or cone when ``top_radius`` is 0) along z, inscribed in the unit cube."""
    c, s = _ring(segments)
    p, n = [], []
    for k in range(segments):
        a0 = np.array([0.5 + 0.5 * c[k], 0.5 + 0.5 * s[k], 0.0])
        a1 = np.array([0.5 + 0.5 * c[k + 1], 0.5 + 0.5 * s[k + 1], 0.0])
        b0 = np.array([0.5 + 0.5 * top_radius * c[k], 0.5 + 0.5 * top_radius * s[k], 1.0])
        b1 = np.array([0.5 + 0.5 * top_radius * c[k + 1], 0.5 + 0.5 * top_radius * s[k + 1], 1.0])
        slope = 1.0 - top_radius  # radial normal tilts up for cones
        n0 = np.array([c[k], s[k], 0.5 * slope])
        n1 = np.array([c[k + 1], s[k + 1], 0.5 * slope])
        p.append([a0, a1, b1, a0, b1, b0])
        n.append([n0, n1, n1, n0, n1, n0])
        centre_b, centre_t = np.array([0.5, 0.5, 0.0]), np.array([0.5, 0.5, 1.0])
        p.append([centre_b, a1, a0])
        n.append([(0, 0, -1)] * 3)
        if top_radius > 0:
            p.append([centre_t, b0, b1])
            n.append([(0, 0, 1)] * 3)
    pos = np.array([v for tri in p for v in tri], dtype=np.float64)
    nor = np.array([v for tri in n for v in tri], dtype=np.float64)
    return _drop_degenerate((pos, nor))


def _unit_sphere(segments: int) -> tuple[np.ndarray, np.ndarray]:
    c, s = _ring(segments)
    lat = np.linspace(-np.pi / 2, np.pi / 2, max(3, segments // 2) + 1)
    p = []
    for i in range(len(lat) - 1):
        for k in range(segments):
            pts = [
                (np.cos(lat[a]) * c[b], np.cos(lat[a]) * s[b], np.sin(lat[a]))
                for a, b in ((i, k), (i, k + 1), (i + 1, k + 1), (i + 1, k))
            ]
            p += [pts[0], pts[1], pts[2], pts[0], pts[2], pts[3]]
    unit = np.array(p, dtype=np.float64)
    return _drop_degenerate((0.5 + 0.5 * unit, unit.copy()))


def _drop_degenerate(prim: tuple[np.ndarray, np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
    """Remove zero-area triangles (cone apex, sphere poles)."""
    tri = prim[0].reshape(-1, 3, 3)
    area = np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), axis=1)
    keep = np.repeat(area > 1e-9, 3)
    return prim[0][keep], prim[1][keep]


_BOX = _unit_box()
BOX_FACES = ("-z", "+z", "-y", "+y", "-x", "+x")  # order of the box's quads (6 vertices each)


@cache
def primitive(name: str, segments: int = SEGMENTS) -> tuple[np.ndarray, np.ndarray]:
    """Triangle list (positions, normals) of a unit primitive with ``segments`` around."""
    if name == "box":
        return _BOX
    if name == "sphere":
        return _unit_sphere(segments)
    if name == "cone":
        return _unit_cylinder(0.0, segments)
    p, n = _unit_cylinder(1.0, segments)
    # Cylinders along x or y: permute the z-axis cylinder's coordinates (cyclic: keeps winding).
    axes = {"cyl": [0, 1, 2], "cylx": [2, 0, 1], "cyly": [1, 2, 0]}[name]
    return p[:, axes], n[:, axes]


PRIMITIVES = ("box", "cyl", "cylx", "cyly", "cone", "sphere")


def segments_for(extent: float) -> int:
    """Segments around a round part whose largest side is ``extent`` metres (static LOD)."""
    return 6 if extent < 0.15 else 8 if extent < 0.4 else SEGMENTS


# ---------------------------------------------------------------------------------------------


class _Builder:
    def __init__(self):
        self.parts: list[tuple] = []

    def add(self, pos, nor, rgb, instance: int, category: int, room: int) -> None:
        nor = nor / np.linalg.norm(nor, axis=1, keepdims=True)
        self.parts.append((pos, nor, rgb, instance, category, room))

    def box(self, lo, hi, rgb, instance: int, category: int, room: int, faces=BOX_FACES) -> None:
        """An axis-aligned box from ``lo`` to ``hi`` with only the named ``faces``."""
        lo, hi = np.asarray(lo, float), np.asarray(hi, float)
        keep = np.concatenate(
            [np.arange(6 * i, 6 * i + 6) for i, f in enumerate(BOX_FACES) if f in faces]
        )
        self.add(lo + _BOX[0][keep] * (hi - lo), _BOX[1][keep], rgb, instance, category, room)

    def build(self) -> Mesh:
        counts = [len(p[0]) for p in self.parts]
        return Mesh(
            positions=np.concatenate([p[0] for p in self.parts]).astype(np.float32),
            normals=np.concatenate([p[1] for p in self.parts]).astype(np.float32),
            colors=np.repeat(np.array([p[2] for p in self.parts], np.uint8), counts, axis=0),
            instance=np.repeat(np.array([p[3] for p in self.parts], np.int32), counts),
            category=np.repeat(np.array([p[4] for p in self.parts], np.int32), counts),
            room=np.repeat(np.array([p[5] for p in self.parts], np.int32), counts),
        )


def _object_parts(b: _Builder, o: HouseObject) -> None:
    """Add the catalogue recipe of ``o``, scaled to its size and turned by its yaw."""
    cat = CATEGORY[o.category]
    size = np.array(o.size)
    yaw = np.radians(o.yaw_deg)
    rot = np.array([[np.cos(yaw), -np.sin(yaw), 0], [np.sin(yaw), np.cos(yaw), 0], [0, 0, 1]])
    centre = np.array([o.position[0], o.position[1], o.position[2]])
    for prim, x0, x1, y0, y1, z0, z1, role in cat.unit_parts:
        lo, hi = np.array([x0, y0, z0]), np.array([x1, y1, z1])
        unit_p, unit_n = primitive(prim, segments_for(float(((hi - lo) * size).max())))
        local = (lo + unit_p * (hi - lo) - [0.5, 0.5, 0.0]) * size
        # Normals of a scaled shape scale by the inverse of the scale (then renormalise).
        scale = (hi - lo) * size
        nloc = unit_n / np.where(scale > 0, scale, 1.0)
        rgb = o.rgb if role == "main" else PART_RGB.get(role) or COLORS[role]
        b.add(
            local @ rot.T + centre, nloc @ rot.T, rgb, o.id + 1, SEMANTIC_ID[o.category], o.room + 1
        )


def house_mesh(house: House, ceiling: bool = True) -> Mesh:
    """Triangulate ``house``: floors, ceilings (optional), walls, and every object."""
    b = _Builder()
    wall_id, floor_id, ceil_id = SEMANTIC_ID["wall"], SEMANTIC_ID["floor"], SEMANTIC_ID["ceiling"]
    h = house.wall_height
    for r in house.rooms:
        x0, y0, x1, y1 = r.bbox
        b.add(
            _quad((x0, y0, 0), (x1, y0, 0), (x1, y1, 0), (x0, y1, 0)),
            np.tile([0.0, 0.0, 1.0], (6, 1)),
            r.floor_rgb,
            0,
            floor_id,
            r.id + 1,
        )
        if ceiling and r.type != "balcony":
            b.add(
                _quad((x0, y0, h), (x0, y1, h), (x1, y1, h), (x1, y0, h)),
                np.tile([0.0, 0.0, -1.0], (6, 1)),
                CEILING_RGB,
                0,
                ceil_id,
                r.id + 1,
            )
    half = house.wall_thickness / 2
    for p in wall_pieces(house):
        a, c = p.span
        for side, room in ((-1, p.low), (1, p.high)):
            rgb = house.rooms[room].wall_rgb if room >= 0 else EXTERIOR_RGB
            lo_t, hi_t = (p.coord - half, p.coord) if side < 0 else (p.coord, p.coord + half)
            # Only faces one can see: the side facing the room, the two ends (door jambs), the
            # top of a railing and the underside of a lintel; the face between the two
            # half-slabs and those hidden by floor and ceiling are left out.
            ends = ("-y", "+y") if p.axis == "x" else ("-x", "+x")
            faces = [("-" if side < 0 else "+") + p.axis, *ends]
            if p.z[1] < h - 1e-6:
                faces.append("+z")
            if p.z[0] > 1e-6:
                faces.append("-z")
            if p.axis == "x":
                lo, hi = (lo_t, a, p.z[0]), (hi_t, c, p.z[1])
            else:
                lo, hi = (a, lo_t, p.z[0]), (c, hi_t, p.z[1])
            b.box(lo, hi, rgb, 0, wall_id, room + 1, faces)
    for o in house.objects:
        _object_parts(b, o)
    return b.build()


def lit_colors(mesh: Mesh) -> np.ndarray:
    """Vertex colours lit by ambient + directional light (both sides of a face lit alike).

    The renderer draws these as they are (the lighting is baked), and so does the glTF export.
    """
    light = LIGHT_DIR / np.linalg.norm(LIGHT_DIR)
    lambert = np.abs(mesh.normals @ light)
    lit = mesh.colors.astype(np.float32) * (AMBIENT + DIFFUSE * lambert)[:, None]
    return np.clip(lit + 0.5, 0, 255).astype(np.uint8)
