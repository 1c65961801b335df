import json
import os
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest
import trimesh

from eqa.house.catalog import (
    ANCHORS,
    CATEGORIES,
    CATEGORY,
    COLORS,
    PART_RGB,
    ROOM_TYPES,
    SEMANTIC_ID,
)
from eqa.house.generate import generate_house
from eqa.house.gltf import export_glb, read_glb_json
from eqa.house.mesh import PRIMITIVES, house_mesh, primitive

ROOT = Path(__file__).resolve().parents[1]
PLACEMENTS = {"wall", "corner", "middle", "beside", "on", "above"}


def test_catalogue_is_complete_and_consistent():
    assert len(CATEGORIES) >= 50
    assert len(COLORS) == 12
    assert len({c.name for c in CATEGORIES}) == len(CATEGORIES)
    for c in CATEGORIES:
        assert c.placement in PLACEMENTS, c.name
        assert len(c.parts) >= 2, f"{c.name} should be a multi-part shape"
        assert set(c.rooms) <= set(ROOM_TYPES), c.name
        assert c.colors and set(c.colors) <= set(COLORS), c.name
        for lo, hi in c.size:
            assert 0 < lo <= hi, c.name
        for prim, x0, x1, y0, y1, z0, z1, role in c.parts:
            assert prim in PRIMITIVES
            assert x0 < x1 and y0 < y1 and z0 < z1, c.name
            assert role == "main" or role in PART_RGB or role in COLORS, (c.name, role)
        if c.placement in ("beside", "on", "above"):
            assert c.supports and all(s in CATEGORY for s in c.supports), c.name
    for room, anchors in ANCHORS.items():
        assert all(room in CATEGORY[a].rooms for a in anchors)


def test_primitives_are_closed_and_wound_outwards():
    for name in PRIMITIVES:
        for segments in (6, 8, 12):
            p, n = primitive(name, segments)
            tri = p.reshape(-1, 3, 3)
            assert tri.min() >= -1e-9 and tri.max() <= 1 + 1e-9, name
            cross = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
            assert np.all((cross * n.reshape(-1, 3, 3).mean(axis=1)).sum(axis=1) > 0), name
            # Closed surface: the signed volume is positive and the faces' areas cancel out.
            assert np.abs(cross.sum(axis=0)).max() < 1e-9, name


def test_mesh_ids_match_the_house():
    h = generate_house(3, 1)
    m = house_mesh(h)
    assert m.positions.shape == (3 * m.n_triangles, 3)
    assert np.allclose(np.linalg.norm(m.normals, axis=1), 1.0, atol=1e-4)
    for o in h.objects:
        sel = m.instance == o.id + 1
        assert sel.any(), o.category
        assert set(np.unique(m.category[sel])) == {SEMANTIC_ID[o.category]}
        assert set(np.unique(m.room[sel])) == {o.room + 1}
        x0, y0, z0, x1, y1, z1 = o.bbox3d
        p = m.positions[sel]
        tol = 1e-4
        assert p[:, 0].min() >= x0 - tol and p[:, 0].max() <= x1 + tol
        assert p[:, 1].min() >= y0 - tol and p[:, 1].max() <= y1 + tol
        assert p[:, 2].min() >= z0 - tol and p[:, 2].max() <= z1 + tol
    # Every triangle's winding agrees with its normal (viewers cull back faces).
    tri = m.positions.reshape(-1, 3, 3).astype(np.float64)
    cross = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    assert np.all((cross * m.normals.reshape(-1, 3, 3).mean(axis=1)).sum(axis=1) > 0)


def test_glb_has_a_named_node_per_object_with_extras_and_an_id_table(tmp_path):
    h = generate_house(3, 2)
    out = tmp_path / "h.glb"
    n = export_glb(h, out)
    scene = trimesh.load(out)
    assert sum(len(g.faces) for g in scene.geometry.values()) == n
    edges = scene.graph.transforms.edge_data
    by_name = {child: data.get("metadata", {}) for (_, child), data in edges.items()}
    for o in h.objects:
        extras = by_name[f"{o.category}_{o.id}"]
        assert extras["category"] == o.category and extras["color"] == o.color
        assert extras["room"] == h.rooms[o.room].type and extras["instance"] == o.id + 1
        geom = scene.geometry[f"{o.category}_{o.id}"]
        assert set(np.unique(geom.vertex_attributes["_INSTANCE"])) == {o.id + 1}
        assert set(np.unique(geom.vertex_attributes["_CATEGORY"])) == {SEMANTIC_ID[o.category]}
    assert {f"room_{r.id}_{r.type}" for r in h.rooms} <= set(by_name)
    table = scene.metadata["eqa"]
    assert table["categories"][str(SEMANTIC_ID["wall"])] == "wall"
    assert (
        table["instances"][str(h.objects[0].id + 1)] == f"{h.objects[0].category}_{h.objects[0].id}"
    )
    # Unlit, non-metallic material (three.js and others render it as the simulator does).
    gltf = read_glb_json(out.read_bytes())
    (mat,) = gltf["materials"]
    assert (
        "KHR_materials_unlit" in mat["extensions"]
        and "KHR_materials_unlit" in gltf["extensionsUsed"]
    )
    assert mat["pbrMetallicRoughness"]["metallicFactor"] == 0
    # y up: the floor's normals point along +y.
    floor = scene.geometry[f"room_{h.rooms[0].id}_{h.rooms[0].type}"]
    cat = floor.vertex_attributes["_CATEGORY"].ravel()
    assert np.allclose(floor.vertex_normals[cat == SEMANTIC_ID["floor"]], [0, 1, 0], atol=1e-5)


def test_glb_passes_the_khronos_validator(tmp_path):
    node = shutil.which("node")
    if node is None:
        pytest.skip("node is not installed (CI has it; `apt-get install nodejs`)")
    modules = ROOT / ".venv" / "node" / "node_modules"
    assert (modules / "gltf-validator").is_dir(), "run `make test`: it installs gltf-validator"
    for colors in ("lit", "instance"):
        out = tmp_path / f"{colors}.glb"
        export_glb(generate_house(4, 1), out, ceiling=True, colors=colors)
        run = subprocess.run(
            [node, str(ROOT / "tests" / "validate_gltf.js"), str(out)],
            capture_output=True, text=True, env={**os.environ, "NODE_PATH": str(modules)},
        )  # fmt: skip
        assert run.returncode == 0, run.stderr
        issues = json.loads(run.stdout)["issues"]
        assert issues["numErrors"] == 0 and issues["numWarnings"] == 0, issues["messages"][:5]
