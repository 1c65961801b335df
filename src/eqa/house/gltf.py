"""A house as binary glTF 2.0 (GLB) that any viewer or simulator can read.

Layout (docs/FORMATS.md, "House GLB"):

- one root node named by the house id; below it a node per room's structure
  (``room_2_kitchen``: its floor, walls and ceiling), ``exterior`` (the outside faces of the
  walls) and a node per object named by its category and id (``sofa_3``);
- node ``extras``: category, colour, room (and ids) of an object; room type and id of a room;
- scene ``extras["eqa"]``: the house id, the axis convention, and tables id -> name for the
  per-vertex ids ``_INSTANCE`` (object id + 1; 0 structure), ``_CATEGORY``
  (:data:`eqa.house.catalog.SEMANTIC_ID`) and ``_ROOM`` (room id + 1; 0 outside);
- ``COLOR_0``: the renderer's colours with the lighting baked in; one material, marked
  ``KHR_materials_unlit`` (non-metallic, rough where unlit is not supported) so viewers show the
  colours as they are;
- y up: our z-up world point (x, y, z) is glTF's (x, z, -y), metres.

``colors="instance"`` writes a semantic mesh instead: every object, and every room's walls,
floor and ceiling, in a colour of its own (:func:`semantic_table`), for habitat's
``*.semantic.glb``.
"""

from __future__ import annotations

import json
import os
import struct
from typing import Any

import numpy as np

from eqa.fileio import atomic_write_bytes
from eqa.house.catalog import SEMANTIC_ID, SEMANTIC_NAMES
from eqa.house.mesh import Mesh, house_mesh, lit_colors
from eqa.house.model import House

TO_Y_UP = np.array([[1, 0, 0], [0, 0, 1], [0, -1, 0]], dtype=np.float32)
GLB_VERSION = 1  # of our layout (scene extras "eqa"."version")
FLOAT, UBYTE, USHORT = 5126, 5121, 5123
ARRAY_BUFFER = 34962
TRIANGLES = 4


def instance_color(key: int) -> tuple[int, int, int]:
    """A distinct, stable colour for a semantic key (never black, which means nothing)."""
    h = (key * 2654435761 + 12345) & 0xFFFFFF  # Knuth's multiplicative hash
    return (h >> 16 & 255) | 1, h >> 8 & 255, h & 255


def _groups(house: House, m: Mesh) -> list[tuple[str, dict[str, Any], np.ndarray]]:
    """(node name, extras, triangle mask) for each room's structure, the exterior, each object."""
    tri_inst, tri_room = m.instance[::3], m.room[::3]
    out = []
    for r in house.rooms:
        mask = (tri_inst == 0) & (tri_room == r.id + 1)
        if mask.any():
            extras = {"kind": "structure", "room": r.type, "room_id": r.id}
            out.append((f"room_{r.id}_{r.type}", extras, mask))
    mask = (tri_inst == 0) & (tri_room == 0)
    if mask.any():
        out.append(("exterior", {"kind": "structure", "room": None, "room_id": None}, mask))
    for o in house.objects:
        extras = {
            "kind": "object",
            "category": o.category,
            "object_id": o.id,
            "instance": o.id + 1,
            "color": o.color,
            "room": house.rooms[o.room].type,
            "room_id": o.room,
        }
        mask = tri_inst == o.id + 1
        if mask.any():  # glTF forbids empty accessors
            out.append((f"{o.category}_{o.id}", extras, mask))
    return out


class _Buffer:
    """The binary chunk and its bufferViews / accessors."""

    def __init__(self) -> None:
        self.chunks: list[bytes] = []
        self.size = 0
        self.views: list[dict] = []
        self.accessors: list[dict] = []

    def add(self, data: np.ndarray, ctype: int, kind: str, stride: int | None = None, **kw) -> int:
        raw = np.ascontiguousarray(data).tobytes()
        view = {
            "buffer": 0,
            "byteOffset": self.size,
            "byteLength": len(raw),
            "target": ARRAY_BUFFER,
        }
        if stride is not None:
            view["byteStride"] = stride
        self.chunks.append(raw)
        self.size += len(raw)  # every element here is a multiple of 4 bytes: views stay aligned
        self.views.append(view)
        self.accessors.append(
            {"bufferView": len(self.views) - 1, "componentType": ctype, "count": len(data),
             "type": kind, **kw}
        )  # fmt: skip
        return len(self.accessors) - 1


def glb_bytes(house: House, ceiling: bool = False, colors: str = "lit") -> tuple[bytes, int]:
    """The GLB file's bytes and its number of triangles (see the module docstring)."""
    if colors not in ("lit", "instance"):
        raise ValueError(f"colors must be 'lit' or 'instance', got {colors!r}")
    m = house_mesh(house, ceiling=ceiling)
    rgb = lit_colors(m) if colors == "lit" else _instance_rgb(house, m)
    positions = m.positions @ TO_Y_UP.T
    normals = m.normals @ TO_Y_UP.T
    buf = _Buffer()
    meshes, nodes = [], []
    for name, extras, tri_mask in _groups(house, m):
        v = np.repeat(tri_mask, 3)
        p = positions[v]
        rgba = np.concatenate([rgb[v], np.full((len(p), 1), 255, np.uint8)], axis=1)
        attrs = {
            "POSITION": buf.add(p, FLOAT, "VEC3", min=p.min(0).tolist(), max=p.max(0).tolist()),
            "NORMAL": buf.add(normals[v], FLOAT, "VEC3"),
            "COLOR_0": buf.add(rgba, UBYTE, "VEC4", normalized=True),
        }
        for key, ids in (("_INSTANCE", m.instance), ("_CATEGORY", m.category), ("_ROOM", m.room)):
            # 16-bit ids, one per 4 bytes: glTF wants vertex elements 4-byte aligned and
            # forbids 32-bit integer attributes.
            attrs[key] = buf.add(ids[v].astype(np.uint32), USHORT, "SCALAR", stride=4)
        meshes.append({"name": name, "primitives": [
            {"attributes": attrs, "material": 0, "mode": TRIANGLES}]})  # fmt: skip
        nodes.append({"name": name, "mesh": len(meshes) - 1, "extras": extras})
    nodes.append({"name": house.id, "children": list(range(len(nodes)))})
    table = {
        "format": "eqa-glb",
        "version": GLB_VERSION,
        "house": house.id,
        "up": "+y; eqa's z-up (x, y, z) is (x, z, -y) here",
        "colors": colors,
        "categories": {str(i): n for i, n in enumerate(SEMANTIC_NAMES)},
        "instances": {"0": "structure", **{str(o.id + 1): f"{o.category}_{o.id}"
                                          for o in house.objects}},
        "rooms": {"0": "outside", **{str(r.id + 1): f"room_{r.id}_{r.type}" for r in house.rooms}},
    }  # fmt: skip
    gltf = {
        "asset": {"version": "2.0", "generator": "eqa"},
        "extensionsUsed": ["KHR_materials_unlit"],
        "scene": 0,
        "scenes": [{"name": house.id, "nodes": [len(nodes) - 1], "extras": {"eqa": table}}],
        "nodes": nodes,
        "meshes": meshes,
        "materials": [
            {
                "name": "baked vertex colours",
                "pbrMetallicRoughness": {
                    "baseColorFactor": [1.0, 1.0, 1.0, 1.0],
                    "metallicFactor": 0.0,
                    "roughnessFactor": 1.0,
                },
                "doubleSided": True,
                "extensions": {"KHR_materials_unlit": {}},
            }
        ],
        "buffers": [{"byteLength": buf.size}],
        "bufferViews": buf.views,
        "accessors": buf.accessors,
    }
    return _pack(gltf, b"".join(buf.chunks)), m.n_triangles


STRUCTURE = ("wall", "floor", "ceiling")


def semantic_keys(house: House, m: Mesh) -> np.ndarray:
    """Per vertex the key of the semantic mesh (:func:`semantic_table` names them).

    Object id + 1 for objects, then one key per room and surface (wall, floor, ceiling), the
    outside of the walls last.
    """
    n_obj, n_rooms = len(house.objects), len(house.rooms)
    surface = np.zeros(len(m.category), np.int64)
    for k, name in enumerate(STRUCTURE):
        surface[m.category == SEMANTIC_ID[name]] = k
    structure = np.where(
        m.room > 0, n_obj + 1 + 3 * (m.room.astype(np.int64) - 1) + surface, n_obj + 1 + 3 * n_rooms
    )
    return np.where(m.instance > 0, m.instance, structure)


def semantic_table(house: House) -> dict[int, tuple[tuple[int, int, int], str, int]]:
    """Semantic key -> (colour in the semantic mesh, name, region = room id; -1 outside)."""
    n_obj = len(house.objects)
    out = {o.id + 1: (instance_color(o.id + 1), o.category, o.room) for o in house.objects}
    for r in house.rooms:
        for k, name in enumerate(STRUCTURE):
            key = n_obj + 1 + 3 * r.id + k
            out[key] = (instance_color(key), name, r.id)
    key = n_obj + 1 + 3 * len(house.rooms)
    out[key] = (instance_color(key), "wall", -1)
    return out


def _instance_rgb(house: House, m: Mesh) -> np.ndarray:
    """Per vertex the colour of its semantic key (:func:`semantic_keys`)."""
    uniq, inv = np.unique(semantic_keys(house, m), return_inverse=True)
    return np.array([instance_color(int(k)) for k in uniq], np.uint8)[inv]


def _pack(gltf: dict, binary: bytes) -> bytes:
    js = json.dumps(gltf, separators=(",", ":")).encode()
    js += b" " * (-len(js) % 4)
    binary += b"\0" * (-len(binary) % 4)
    total = 12 + 8 + len(js) + 8 + len(binary)
    return b"".join([
        struct.pack("<4sII", b"glTF", 2, total),
        struct.pack("<I4s", len(js), b"JSON"), js,
        struct.pack("<I4s", len(binary), b"BIN\0"), binary,
    ])  # fmt: skip


def export_glb(
    house: House, out: str | os.PathLike, ceiling: bool = False, colors: str = "lit"
) -> int:
    """Write ``house`` as GLB (atomically); returns the number of triangles.

    Ceilings are left out by default so that a viewer looking from above sees inside.
    """
    data, n = glb_bytes(house, ceiling=ceiling, colors=colors)
    atomic_write_bytes(out, data)
    return n


def read_glb_json(data: bytes) -> dict[str, Any]:
    """The JSON chunk of a GLB (for checks and tools)."""
    magic, version, _ = struct.unpack_from("<4sII", data)
    if magic != b"glTF" or version != 2:
        raise ValueError("not a glTF 2.0 binary file")
    length, kind = struct.unpack_from("<I4s", data, 12)
    if kind != b"JSON":
        raise ValueError("GLB's first chunk is not JSON")
    return json.loads(data[20 : 20 + length])
