"""Invariants of generated houses, over many seeds (hypothesis)."""

import numpy as np
from hypothesis import given
from hypothesis import strategies as st

from eqa.house.catalog import CATEGORY, COLORS, HALLWAY_TYPES
from eqa.house.floorplan import ROOM_MAX, ROOM_MIN, shared_wall
from eqa.house.generate import generate_house
from eqa.house.grid import OccupancyGrid
from eqa.house.model import house_from_dict
from eqa.house.placement import inside, overlaps
from eqa.house.stats import overlapping_pairs
from eqa.params import WORLD

seeds = st.integers(min_value=0, max_value=2**31 - 1)
indices = st.integers(min_value=0, max_value=10_000)


@given(seeds, indices)
def test_free_space_is_one_component_and_every_room_reachable(seed, index):
    h = generate_house(seed, index)
    g = OccupancyGrid(h)
    assert g.components() == 1
    for r in h.rooms:
        assert (g.free & (g.room_id == r.id)).any(), f"room {r.id} ({r.type}) has no free cell"


@given(seeds, indices)
def test_rooms_tile_without_overlap_and_doors_join_them(seed, index):
    h = generate_house(seed, index)
    assert 3 <= len(h.rooms) <= 12
    for a in h.rooms:
        side = (a.bbox[2] - a.bbox[0], a.bbox[3] - a.bbox[1])
        if a.type not in HALLWAY_TYPES:
            assert ROOM_MIN - 1e-6 <= min(side) and max(side) <= ROOM_MAX + 1e-6
        for b in h.rooms[a.id + 1 :]:
            assert not overlaps(a.bbox, b.bbox, -1e-6)
    parent = list(range(len(h.rooms)))

    def find(i):
        while parent[i] != i:
            i = parent[i]
        return i

    for d in h.doors:
        wall = shared_wall(h.rooms[d.rooms[0]].bbox, h.rooms[d.rooms[1]].bbox)
        assert wall is not None and wall[0] == d.axis and abs(wall[1] - d.coord) < 1e-6
        assert wall[2][0] - 1e-6 <= d.span[0] < d.span[1] <= wall[2][1] + 1e-6
        assert d.width >= 0.9 - 1e-6
        parent[find(d.rooms[0])] = find(d.rooms[1])
    assert len({find(i) for i in range(len(h.rooms))}) == 1


@given(seeds, indices)
def test_objects_inside_their_room_and_no_floor_overlaps(seed, index):
    h = generate_house(seed, index)
    half = WORLD.wall_thickness / 2
    for o in h.objects:
        x0, y0, x1, y1 = h.rooms[o.room].bbox
        assert inside(o.footprint, (x0 + half, y0 + half, x1 - half, y1 - half)), o
        assert o.z_range[1] <= h.wall_height + 1e-6
        assert o.color in COLORS and tuple(o.rgb) == COLORS[o.color]
        assert o.color in CATEGORY[o.category].colors
    assert overlapping_pairs(h) == []


@given(seeds, indices)
def test_supports_hold(seed, index):
    h = generate_house(seed, index)
    for o in h.objects:
        if o.relation is None:
            assert o.position[2] == 0.0
            continue
        s = h.objects[o.support]
        assert s.room == o.room and s.category in CATEGORY[o.category].supports
        if o.relation == "on":
            assert abs(o.z_range[0] - s.z_range[1]) < 1e-6, "rests on the support's top"
            assert inside(o.footprint, s.footprint)
        else:
            assert o.z_range[0] >= s.z_range[1] - 1e-6, "hangs above the support"
            assert overlaps(o.footprint, s.footprint), "hangs over the support"


@given(seeds, indices)
def test_determinism_and_round_trip(seed, index):
    a = generate_house(seed, index)
    b = generate_house(seed, index)
    assert a.to_json() == b.to_json()
    assert house_from_dict(a.to_dict()) == a


def test_different_indices_give_different_houses():
    texts = {generate_house(0, i).to_json() for i in range(20)}
    assert len(texts) == 20


def test_coverage_over_100_houses():
    houses = [generate_house(123, i) for i in range(100)]
    rooms = {r.type for h in houses for r in h.rooms}
    cats = {o.category for h in houses for o in h.objects}
    from eqa.house.catalog import CATEGORIES, ROOM_TYPES

    assert rooms == set(ROOM_TYPES)
    assert cats == {c.name for c in CATEGORIES}
    n_obj = [len(h.objects) for h in houses]
    n_cat = [len({o.category for o in h.objects}) for h in houses]
    assert 5 <= np.median(n_obj) <= 40
    assert np.mean([5 <= n <= 40 for n in n_obj]) >= 0.8
    assert np.median(n_cat) >= 10


def test_sensible_adjacency():
    """Garages and balconies touch the outside; kitchens usually open onto dining rooms."""
    kitchen_dining = total = 0
    for i in range(60):
        h = generate_house(5, i)
        x0, y0, x1, y1 = h.bounds
        for r in h.rooms:
            if r.type in ("garage", "balcony"):
                others = [shared_wall(r.bbox, q.bbox) for q in h.rooms if q.id != r.id]
                shared = sum(s[2][1] - s[2][0] for s in others if s)
                perim = 2 * (r.bbox[2] - r.bbox[0] + r.bbox[3] - r.bbox[1])
                assert shared < perim - 1e-6, f"{r.type} {r.id} of {h.id} is enclosed"
        types = {r.type for r in h.rooms}
        if {"kitchen", "dining_room"} <= types:
            total += 1
            k = next(r for r in h.rooms if r.type == "kitchen")
            d = next(r for r in h.rooms if r.type == "dining_room")
            kitchen_dining += shared_wall(k.bbox, d.bbox) is not None
    assert total >= 5 and kitchen_dining / total >= 0.6
