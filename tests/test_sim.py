"""Renderer, agent motion and environment: behaviour users depend on."""

import math
import pickle

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

from eqa.env import ENV_ID, EmbodiedQAEnv
from eqa.house.catalog import COLORS, SEMANTIC_ID
from eqa.house.generate import generate_house
from eqa.house.mesh import house_mesh
from eqa.house.model import House, HouseObject, Room
from eqa.sim.agent import (
    FORWARD,
    N_HEADINGS,
    STOP,
    TURN_LEFT,
    TURN_RIGHT,
    Collider,
    Pose,
    step_pose,
)
from eqa.sim.render import FAR, Renderer, RendererUnavailable

GREY = (128, 128, 128)


def one_room(objects=()) -> House:
    """A 6 x 4 m room (walls 0.1 m thick on its edges) with the given objects."""
    return House(
        id="box",
        seed=0,
        index=0,
        generator_version=1,
        wall_height=2.7,
        wall_thickness=0.1,
        rooms=(Room(0, "living_room", (0.0, 0.0, 6.0, 4.0), GREY, GREY),),
        doors=(),
        objects=tuple(objects),
    )


WARDROBE = HouseObject(
    id=0,
    category="wardrobe",
    room=0,
    color="red",
    rgb=COLORS["red"],
    position=(5.65, 2.0, 0.0),
    size=(1.2, 0.6, 2.0),
    yaw_deg=90,
    placement="wall",
)


@pytest.fixture(scope="module")
def renderer():
    r = Renderer(64)
    yield r
    r.release()


def test_depth_to_a_wall_at_known_distance(renderer):
    renderer.load(house_mesh(one_room()))
    f = renderer.render(1.0, 2.0, math.pi)  # facing -x: the wall's inner face is at x = 0.05
    c = f.depth[32, 32]
    assert c == pytest.approx(0.95, abs=0.01)
    assert f.category[32, 32] == SEMANTIC_ID["wall"]
    # Depth is along the view axis: the same for the whole flat wall straight ahead.
    assert np.allclose(f.depth[20:44, 32], 0.95, atol=0.01)


def test_centre_pixel_is_the_object_faced(renderer):
    renderer.load(house_mesh(one_room([WARDROBE])))
    f = renderer.render(2.0, 2.0, 0.0)  # facing +x, at the wardrobe's front
    assert f.instance[32, 32] == WARDROBE.id + 1
    assert f.category[32, 32] == SEMANTIC_ID["wardrobe"]
    assert f.room[32, 32] == 1
    front = 5.65 - 0.3  # the box front; the doors sit up to 3 cm behind the handles
    assert front - 2.0 <= f.depth[32, 32] <= front - 2.0 + 0.03
    # Its colour reads as red (lit, but red dominates).
    r, g, b = f.rgb[32, 32].astype(int)
    assert r > 2 * g and r > 2 * b
    # Turned away, it is not in the centre.
    assert renderer.render(2.0, 2.0, math.pi).instance[32, 32] == 0


def test_same_pose_same_pixels_and_culling_changes_nothing(renderer):
    h = generate_house(11, 3)
    renderer.load(house_mesh(h))
    grid_free = Collider(h)
    rng = np.random.default_rng(0)
    x0, y0, x1, y1 = h.bounds
    n = 0
    while n < 25:
        x, y = rng.uniform(x0, x1), rng.uniform(y0, y1)
        if not grid_free.free(x, y):
            continue
        n += 1
        yaw = rng.uniform(0, 2 * math.pi)
        a = renderer.render(x, y, yaw)
        b = renderer.render(x, y, yaw)
        assert np.array_equal(a.rgb, b.rgb) and np.array_equal(a.instance, b.instance)
        everything = renderer.visible_tiles
        renderer.visible_tiles = lambda mvp: np.ones(len(renderer._tile_first), bool)
        try:
            c = renderer.render(x, y, yaw)
        finally:
            renderer.visible_tiles = everything
        assert np.array_equal(a.rgb, c.rgb), "frustum culling dropped something visible"
        assert np.array_equal(a.depth, c.depth) and np.array_equal(a.instance, c.instance)


def test_nothing_hit_is_sky_at_far_depth(renderer):
    renderer.load(house_mesh(one_room()))
    f = renderer.render(1.0, 2.0, 0.0, height=5.0, pitch=math.radians(60))  # above the ceiling
    assert (f.depth == FAR).all() and (f.instance == 0).all() and (f.category == 0).all()


def test_forty_left_turns_return_the_same_image():
    env = EmbodiedQAEnv(n_houses=1, size=48, sensors=("rgb", "semantic"))
    obs, _ = env.reset(seed=3)
    for _ in range(N_HEADINGS):
        obs2, *_ = env.step(TURN_LEFT)
    assert np.array_equal(obs["rgb"], obs2["rgb"])
    assert np.array_equal(obs["semantic"], obs2["semantic"])
    env.close()


def test_forward_into_a_wall_is_refused():
    c = Collider(one_room())
    start = Pose(0.45, 2.0, N_HEADINGS // 2)  # facing -x, 0.4 m from the wall's face
    p, hit = step_pose(start, FORWARD, c)
    assert not hit and p.x == pytest.approx(0.2)
    p2, hit = step_pose(p, FORWARD, c)
    assert hit and p2 == p
    # Turning and stopping never move the agent; right undoes left.
    q, _ = step_pose(p, TURN_LEFT, c)
    assert (q.x, q.y) == (p.x, p.y) and step_pose(q, TURN_RIGHT, c)[0] == p
    assert step_pose(p, STOP, c) == (p, False)


def test_forward_into_furniture_is_refused():
    c = Collider(one_room([WARDROBE]))
    p = Pose(5.0, 2.0, 0)  # 0.35 m from the wardrobe's front, facing it
    q, hit = step_pose(p, FORWARD, c)
    assert hit and q == p


def test_env_passes_gymnasium_checker():
    env = EmbodiedQAEnv(n_houses=2, size=32, sensors=("rgb", "depth", "semantic"))
    check_env(env, skip_render_check=True)
    env.close()


def test_env_is_registered_and_episode_contract():
    env = gym.make(ENV_ID, n_houses=2, size=32, max_actions=7, sensors=("rgb", "depth", "semantic"))
    obs, info = env.reset(seed=5)
    assert set(obs) == {"rgb", "depth", "semantic", "question", "question_length"}
    assert obs["rgb"].shape == (32, 32, 3) and obs["depth"].shape == (32, 32, 1)
    assert {"pose", "room", "collision", "distance", "house"} <= set(info)
    assert info["distance"] is None or info["distance"] >= 0
    steps = 0
    while True:
        obs, reward, terminated, truncated, info = env.step(FORWARD)
        steps += 1
        if terminated or truncated:
            break
    assert truncated and not terminated and steps == 7
    env.reset(seed=5)
    *_, terminated, truncated, _ = env.step(STOP)
    assert terminated and not truncated
    env.close()


def test_reset_seed_determinism_and_options():
    env = EmbodiedQAEnv(n_houses=3, size=32)
    a, ia = env.reset(seed=42)
    b, ib = env.reset(seed=42)
    assert ia == ib and np.array_equal(a["rgb"], b["rgb"])
    h = generate_house(0, 1)
    obj = h.objects[0]
    free = env._state(1).free_cells[0]
    x, y = env._state(1).grid.cell_to_world(*free)
    o, info = env.reset(
        options={"house": 1, "start": (x, y, 10), "target_object": obj.id, "question": [1, 5, 9, 2]}
    )
    assert info["house"] == h.id and info["heading"] == 10 and info["target_object"] == obj.id
    assert o["question"][:5].tolist() == [1, 5, 9, 2, 0] and o["question_length"] == 4
    with pytest.raises(ValueError, match="not a free position"):
        env.reset(options={"house": 1, "start": (-50.0, -50.0, 0)})
    env.close()


def test_reward_is_the_papers_shaping_minus_a_step_cost():
    env = EmbodiedQAEnv(n_houses=1, size=32)
    _, info = env.reset(seed=1)
    d0 = info["distance"]
    assert d0 is not None and np.isfinite(d0)
    _, r, *_, info = env.step(FORWARD)
    assert r == pytest.approx(0.1 * (d0 - info["distance"]) - 0.005)
    env.close()


def test_pickle_and_vector_env():
    env = EmbodiedQAEnv(n_houses=1, size=24)
    env.reset(seed=0)
    clone = pickle.loads(pickle.dumps(env))
    env.close()
    obs, _ = clone.reset(seed=0)
    assert obs["rgb"].shape == (24, 24, 3)
    clone.close()
    vec = gym.vector.AsyncVectorEnv(
        [lambda: EmbodiedQAEnv(n_houses=2, size=24) for _ in range(2)], context="spawn"
    )
    obs, infos = vec.reset(seed=[1, 2])
    assert obs["rgb"].shape == (2, 24, 24, 3)
    for _ in range(3):
        obs, rew, term, trunc, infos = vec.step(np.array([FORWARD, TURN_LEFT]))
    assert obs["question"].shape == (2, 24)
    vec.close()


def test_close_is_clean_and_env_reusable():
    env = EmbodiedQAEnv(n_houses=1, size=24)
    env.reset(seed=0)
    env.close()
    env.close()
    obs, _ = env.reset(seed=0)  # a new context
    assert obs["rgb"].any()
    env.close()


def test_missing_egl_names_the_fix(monkeypatch):
    import moderngl

    def broken(*a, **k):
        raise RuntimeError("libEGL.so.1: cannot open shared object file")

    monkeypatch.setattr(moderngl, "create_context", broken)
    with pytest.raises(RendererUnavailable, match="apt-get install libegl1"):
        Renderer(16)


def test_topdown_map_has_the_path():
    env = EmbodiedQAEnv(n_houses=1, size=24)
    env.reset(seed=0)
    for _ in range(4):
        env.step(FORWARD)
    img = env.topdown(size_px=200)
    assert img.ndim == 3 and img.shape[0] == 200 and img.dtype == np.uint8
    env.close()
