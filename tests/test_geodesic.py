"""Geodesic distances on hand-made houses with known answers."""

import numpy as np
import pytest

from eqa.house.grid import OccupancyGrid
from eqa.house.model import Door, House, Room

GREY = (128, 128, 128)


def _house(rooms, doors) -> House:
    return House(
        id="test",
        seed=0,
        index=0,
        generator_version=1,
        wall_height=2.7,
        wall_thickness=0.1,
        rooms=tuple(Room(i, "hallway", b, GREY, GREY) for i, b in enumerate(rooms)),
        doors=tuple(doors),
    )


def L_corridor() -> House:
    """Two 1.5 m wide corridors meeting at a right angle: x-arm 8 m long, y-arm 8 m long."""
    return _house(
        [(0.0, 0.0, 8.0, 1.5), (6.5, 1.5, 8.0, 8.0)],
        [Door(0, (0, 1), "y", 1.5, (6.5, 8.0), opening=True)],
    )


def test_straight_corridor_is_exact():
    h = _house([(0.0, 0.0, 10.0, 1.5)], [])
    g = OccupancyGrid(h)
    d = g.distance_from(1.0, 0.75)
    j, i = g.world_to_cell(9.0, 0.75)
    assert d[i, j] == pytest.approx(8.0, abs=1e-6)


def test_l_corridor_goes_around_the_corner():
    h = L_corridor()
    g = OccupancyGrid(h)
    start, goal = (1.0, 0.75), (7.25, 7.0)
    d = g.distance_from(*start)
    j, i = g.world_to_cell(*goal)
    # The taut path hugs the inner corner of the free L: the corridor walls' corner (6.5, 1.5)
    # moved into free space by the wall half-thickness plus the agent radius, on both axes.
    clearance = h.wall_thickness / 2 + g.radius
    corner = np.array([6.5 + clearance, 1.5 - clearance])
    sx, sy = g.cell_to_world(*g.world_to_cell(*start)[::-1])
    gx, gy = g.cell_to_world(i, j)
    expected = np.linalg.norm(corner - (sx, sy)) + np.linalg.norm((gx, gy) - corner)
    assert d[i, j] == pytest.approx(expected, rel=0.03)
    assert d[i, j] > np.hypot(gx - sx, gy - sy) + 0.5  # not the straight line through the wall


def test_distance_to_region_is_zero_inside_and_inf_when_unreachable():
    h = _house([(0.0, 0.0, 4.0, 3.0), (4.0, 0.0, 8.0, 3.0)], [])  # no door: two islands
    g = OccupancyGrid(h)
    target = (g.room_id == 0) & g.free
    d = g.distance_to(target)
    assert np.all(d[target] == 0)
    assert np.all(np.isinf(d[(g.room_id == 1) & g.free]))
    assert g.components() == 2


def test_empty_target_is_a_clear_error():
    g = OccupancyGrid(L_corridor())
    with pytest.raises(ValueError, match="no free cell"):
        g.distance_to(np.zeros(g.shape, dtype=bool))


def test_door_lets_the_distance_through():
    h = _house(
        [(0.0, 0.0, 4.0, 3.0), (4.0, 0.0, 8.0, 3.0)],
        [Door(0, (0, 1), "x", 4.0, (1.0, 2.0))],
    )
    g = OccupancyGrid(h)
    d = g.distance_from(1.0, 1.5)
    j, i = g.world_to_cell(7.0, 1.5)
    assert d[i, j] == pytest.approx(6.0, rel=0.01)
