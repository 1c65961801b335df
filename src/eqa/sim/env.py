"""The Gymnasium environment ``eqa/EmbodiedQA-v0``."""

from __future__ import annotations

import os
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from eqa.house.generate import generate_house
from eqa.house.grid import TARGET_MARGIN, OccupancyGrid, target_region
from eqa.house.mesh import house_mesh
from eqa.house.model import House, load_house
from eqa.params import AGENT
from eqa.questions.vocab import QUESTION_LENGTH, question_vocab
from eqa.sim.agent import (
    ACTION_NAMES,
    FORWARD,
    N_HEADINGS,
    STOP,
    Collider,
    Pose,
    step_pose,
)
from eqa.sim.render import FAR, Frame, Renderer

ENV_ID = "eqa/EmbodiedQA-v0"
MAX_TOKEN_ID = 65_535


@dataclass
class _HouseState:
    """Everything the env keeps per loaded house."""

    house: House
    grid: OccupancyGrid
    collider: Collider
    free_cells: np.ndarray  # (N, 2) row, col of free cells


class EmbodiedQAEnv(gym.Env):
    """An agent in a procedurally generated house, seeing through its own camera.

    ## Description
    The agent stands in one of the env's houses and sees an egocentric RGB image (optionally
    depth and semantic ids). Each episode has a target, an object the agent should reach (the
    thing a question is about once questions exist), and the slot ``question`` carries the
    question's token ids (zeros when the episode has no question).

    ## Action Space
    ``Discrete(4)``: 0 forward 0.25 m, 1 turn left 9 degrees, 2 turn right 9 degrees, 3 stop.
    A forward move into a wall or object leaves the pose unchanged (``info["collision"]``).

    ## Observation Space
    ``Dict`` with ``rgb`` (H, W, 3) uint8; ``depth`` (H, W, 1) float32 metres along the view
    axis (when ``depth=True``); ``semantic`` (H, W, 3) int32 with instance (object id + 1),
    category (``eqa.house.catalog.SEMANTIC_ID``) and room (room id + 1) per pixel (when
    ``semantic=True``); ``question`` (24,) int64 token ids.

    ## Rewards
    The decrease of geodesic distance (m) to the target region at each step (shaping as in the
    paper's RL stage); 0 when the episode has no target.

    ## Starting State
    ``reset(seed=...)`` draws a house, a free start position and heading, and a target object
    from ``self.np_random``. ``options`` may fix them: ``house`` (index into the env's houses),
    ``start`` ((x, y, heading index)), ``target_object`` (object id, or None for no target),
    ``question`` (sequence of token ids).

    ## Episode End
    Terminated when the agent chooses stop; truncated after ``max_actions`` actions (100).

    ## Arguments
    ``houses``: house JSON paths or House objects (default: ``n_houses`` generated from
    ``house_seed``); ``size``: image side or (width, height); ``depth`` and ``semantic``:
    include those sensors; ``max_actions``; ``render_mode``: None or "rgb_array"; ``target_margin``:
    the target region's margin around the object (m), as in the datasets.

    ## Version History
    v0: first version (the default target margin became 0.5 m with dataset build version 3;
    pass ``target_margin=1.0`` for the earlier reward).
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 10}

    def __init__(
        self,
        houses: Sequence[str | os.PathLike | House] | None = None,
        n_houses: int = 4,
        house_seed: int = 0,
        size: int | tuple[int, int] = 224,
        depth: bool = True,
        semantic: bool = True,
        max_actions: int = AGENT.max_actions,
        render_mode: str | None = None,
        target_margin: float = TARGET_MARGIN,
    ):
        """See the class docstring's Arguments section."""
        if render_mode not in (None, "rgb_array"):
            raise ValueError(f"render_mode must be None or 'rgb_array', got {render_mode!r}")
        self.render_mode = render_mode
        self._house_specs = list(houses) if houses is not None else None
        self._n_houses, self._house_seed = n_houses, house_seed
        if self._house_specs is not None and not self._house_specs:
            raise ValueError("houses is empty: pass house files or leave it None to generate")
        self.width, self.height = (size, size) if isinstance(size, int) else size
        self.use_depth, self.use_semantic = depth, semantic
        self.max_actions = max_actions
        self.target_margin = target_margin
        h, w = self.height, self.width
        obs = {"rgb": spaces.Box(0, 255, (h, w, 3), np.uint8)}
        if depth:
            obs["depth"] = spaces.Box(0.0, FAR, (h, w, 1), np.float32)
        if semantic:
            obs["semantic"] = spaces.Box(0, np.iinfo(np.int32).max, (h, w, 3), np.int32)
        obs["question"] = spaces.Box(0, MAX_TOKEN_ID, (QUESTION_LENGTH,), np.int64)
        self.observation_space = spaces.Dict(obs)
        self.action_space = spaces.Discrete(4)
        self._renderer: Renderer | None = None
        self._states: dict[int, _HouseState] = {}
        self._current: int | None = None
        self._ready = False
        self._n_tokens = len(question_vocab())  # valid question token ids: 0..n-1
        self._frame: Frame | None = None

    # -- houses --------------------------------------------------------------------------------

    @property
    def n_houses(self) -> int:
        """How many houses episodes are drawn from."""
        return len(self._house_specs) if self._house_specs is not None else self._n_houses

    def _state(self, k: int) -> _HouseState:
        if k not in self._states:
            if self._house_specs is None:
                house = generate_house(self._house_seed, k)
            else:
                spec = self._house_specs[k]
                house = spec if isinstance(spec, House) else load_house(spec)
            grid = OccupancyGrid(house)
            self._states[k] = _HouseState(house, grid, Collider(house), np.argwhere(grid.free))
        return self._states[k]

    @property
    def house(self) -> House:
        """The house of the current episode."""
        return self._state(self._current).house

    @property
    def grid(self) -> OccupancyGrid:
        """The occupancy grid of the current episode's house."""
        return self._state(self._current).grid

    # -- episode -------------------------------------------------------------------------------

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        """Start an episode; see the class docstring's Starting State section."""
        super().reset(seed=seed)
        self._ready = False  # a reset that fails leaves no episode to step
        options = options or {}
        k = options.get("house")
        if k is None:
            k = int(self.np_random.integers(self.n_houses))
        if not _is_int(k) or not 0 <= k < self.n_houses:
            raise ValueError(
                f"options['house'] = {k!r}: must be an integer in 0..{self.n_houses - 1}"
            )
        k = int(k)
        st = self._state(k)
        if self._renderer is None:
            self._renderer = Renderer(self.width, self.height)
        if self._current != k:
            self._renderer.load(house_mesh(st.house))
            self._current = k
        if "start" in options:
            x, y, heading = options["start"]
            self.pose = Pose(float(x), float(y), int(heading) % N_HEADINGS)
            if not st.collider.free(self.pose.x, self.pose.y):
                raise ValueError(
                    f"start {options['start']} is not a free position in {st.house.id}"
                )
        else:
            i, j = st.free_cells[self.np_random.integers(len(st.free_cells))]
            x, y = st.grid.cell_to_world(int(i), int(j))
            self.pose = Pose(x, y, int(self.np_random.integers(N_HEADINGS)))
        if "target_object" in options:
            t = options["target_object"]
            n = len(st.house.objects)
            if t is not None and (not _is_int(t) or not 0 <= t < n):
                raise ValueError(
                    f"options['target_object'] = {t!r}: must be None or an object id in "
                    f"0..{n - 1} of {st.house.id}"
                )
            self.target_object = None if t is None else int(t)
        elif st.house.objects:
            self.target_object = int(self.np_random.integers(len(st.house.objects)))
        else:
            self.target_object = None
        self._distance_field = None
        if self.target_object is not None:
            obj = st.house.objects[self.target_object]
            region = target_region(
                st.grid, st.house, self.target_object, obj.room, self.target_margin
            )
            if region.any():
                self._distance_field = st.grid.distance_to(region)
        question = np.zeros(QUESTION_LENGTH, dtype=np.int64)
        tokens = list(options.get("question", ()))
        n_tokens = self._n_tokens
        if len(tokens) > QUESTION_LENGTH or not all(
            _is_int(t) and 0 <= t < n_tokens for t in tokens
        ):
            raise ValueError(
                f"options['question'] must be at most {QUESTION_LENGTH} token ids in "
                f"0..{n_tokens - 1} (eqa.questions.vocab.question_tokens makes them)"
            )
        question[: len(tokens)] = tokens
        self.question = question
        self.actions_taken = 0
        self.path = [(self.pose.x, self.pose.y)]
        self._distance = self._geodesic()
        self._ready = True
        return self._observe(), self._info(collision=False)

    def step(self, action):
        """Apply one action; see the class docstring's Rewards and Episode End sections."""
        if self._current is None or not self._ready:
            raise RuntimeError("call reset() (successfully) before step()")
        if not _is_int(action) or not self.action_space.contains(action):
            raise ValueError(f"action {action!r} is not in Discrete(4): an integer, {ACTION_NAMES}")
        action = int(action)
        self.pose, collided = step_pose(self.pose, action, self._state(self._current).collider)
        self.actions_taken += 1
        if action == FORWARD and not collided:
            self.path.append((self.pose.x, self.pose.y))
        previous, self._distance = self._distance, self._geodesic()
        reward = 0.0
        if previous is not None and self._distance is not None:
            if np.isfinite(previous) and np.isfinite(self._distance):
                reward = float(previous - self._distance)
        terminated = action == STOP
        truncated = not terminated and self.actions_taken >= self.max_actions
        return self._observe(), reward, terminated, truncated, self._info(collision=collided)

    def _geodesic(self) -> float | None:
        if self._distance_field is None:
            return None
        j, i = self.grid.world_to_cell(self.pose.x, self.pose.y)
        return float(self._distance_field[i, j])

    def _observe(self) -> dict[str, np.ndarray]:
        f = self._renderer.render(
            self.pose.x,
            self.pose.y,
            self.pose.yaw,
            depth=self.use_depth,
            semantic=self.use_semantic,
        )
        self._frame = f
        obs = {"rgb": f.rgb}
        if self.use_depth:
            obs["depth"] = f.depth[..., None]
        if self.use_semantic:
            obs["semantic"] = np.stack([f.instance, f.category, f.room], axis=-1).astype(np.int32)
        obs["question"] = self.question.copy()
        return obs

    def _info(self, collision: bool) -> dict[str, Any]:
        room = self.grid.room_at(self.pose.x, self.pose.y)
        return {
            "house": self.house.id,
            "pose": self.pose.as_list(),
            "heading": self.pose.heading,
            "room_id": room,
            "room": self.house.rooms[room].type if room >= 0 else None,
            "collision": collision,
            "target_object": self.target_object,
            "distance": self._distance,
            "actions": self.actions_taken,
        }

    # -- rendering and lifecycle ---------------------------------------------------------------

    def render(self):
        """The last egocentric RGB frame (render_mode "rgb_array"), else None."""
        if self.render_mode == "rgb_array" and self._frame is not None:
            return self._frame.rgb.copy()
        return None

    @property
    def last_frame(self) -> Frame | None:
        """The full last rendered frame (RGB, depth and ids), or None before reset."""
        return self._frame

    def topdown(self, size_px: int = 480) -> np.ndarray:
        """Top-down map of the current house with the agent's path and pose (RGB array)."""
        from eqa.sim.views import topdown_frame

        target = None
        if self.target_object is not None:
            target = self.house.objects[self.target_object].position[:2]
        pose = (self.pose.x, self.pose.y, self.pose.yaw)
        return topdown_frame(self.house, self.path, pose, target, size_px)

    def close(self):
        """Release the GL context; the env can be reset again afterwards."""
        if self._renderer is not None:
            self._renderer.release()
            self._renderer = None
        self._current = None

    def __getstate__(self):
        # GL objects cannot cross processes: drop them, they are rebuilt on the next reset.
        state = self.__dict__.copy()
        state["_renderer"] = None
        state["_current"] = None
        state["_frame"] = None
        return state


def _is_int(v: Any) -> bool:
    """An integer (Python or numpy, 0-d arrays included), not a bool, float or string."""
    if isinstance(v, np.ndarray) and v.shape == ():
        v = v.item()
    return isinstance(v, int | np.integer) and not isinstance(v, bool | np.bool_)


def register_envs() -> None:
    """Register ``eqa/EmbodiedQA-v0`` with Gymnasium (also run through its plugin hook)."""
    if ENV_ID not in gym.registry:
        gym.register(id=ENV_ID, entry_point="eqa.sim.env:EmbodiedQAEnv")


# Gymnasium 1.x dropped plugin entry points; registering here makes both
# `import eqa.sim.env; gym.make("eqa/EmbodiedQA-v0")` and
# `gym.make("eqa.sim.env:eqa/EmbodiedQA-v0")` work.
register_envs()
