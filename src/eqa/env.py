"""The Gymnasium environment ``eqa/EmbodiedQA-v0``: EQA episodes from a dataset, or free roaming.

``gym.make("eqa/EmbodiedQA-v0", data="data/eqa-v1", split="train", spawn="T30")`` draws the
dataset's questions and spawns; without ``data`` the env roams generated houses with a random
target object and no question (the simulator on its own).
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from eqa.data.format import (
    SPLITS,
    DatasetRecord,
    QuestionRecord,
    house_path,
    load_dataset,
)
from eqa.data.format import target_margin as dataset_margin
from eqa.house.generate import generate_house
from eqa.house.grid import GOAL_ENTRY_MARGIN, TARGET_MARGIN, OccupancyGrid, target_region
from eqa.house.mesh import Mesh, house_mesh
from eqa.house.model import House, load_house
from eqa.params import AGENT
from eqa.questions.vocab import QUESTION_LENGTH, encode_question, question_vocab
from eqa.rollout.episodes import distance_at, goal_center, question_region, spawn_index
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
SENSORS = ("rgb", "depth", "semantic")
SPAWNS = ("T10", "T30", "T50")
N_NAV_ACTIONS = 4  # forward, left, right, stop; answer actions follow when the agent answers
HOUSE_CACHE = 16  # houses whose grid and collider the env keeps
ANSWER_FRAMES = 5  # the paper's VQA attends over the last 5 frames

# The reward of the paper's RL stage, as `eqa train rl` uses it (eqa.train.rl.RLConfig).
SHAPING = 0.1  # per metre of geodesic progress towards the target region
STEP_PENALTY = 0.005  # per action
ANSWER_REWARD = 1.0  # for stopping and answering correctly


@dataclass
class _HouseState:
    """Everything the env keeps per loaded house."""

    house: House
    grid: OccupancyGrid
    collider: Collider
    free_cells: np.ndarray  # (N, 2) row, col of free cells


@dataclass(frozen=True)
class EpisodeSpec:
    """One episode of a dataset: a question and a spawn on its expert path."""

    house: str
    question: str  # question id
    spawn: str  # "T10", "T30" or "T50"
    start: int  # index of the spawn pose in the expert path


class EmbodiedQAEnv(gym.Env):
    """An agent in a procedurally generated house, seeing through its own camera.

    ## Description
    With ``data`` (a dataset folder from ``eqa dataset build``), each episode is an EQA episode
    of the paper: a question of the ``split`` ("what color is the car?"), the agent spawned
    10, 30 or 50 expert actions from the question's best view (``spawn``), navigation, then an
    answer. Without ``data``, the agent roams generated houses towards a random target object
    and there is no question.

    ## Action Space
    0 forward 0.25 m, 1 turn left 9 degrees, 2 turn right 9 degrees, 3 stop. A forward move
    into a wall or object leaves the pose unchanged (``info["collision"]``).
    With ``data`` and no ``answerer``: ``Discrete(4 + A)``, where action ``4 + k`` stops and
    answers ``env.answers[k]`` (one of the dataset's A answers); stop (3) ends the episode
    unanswered. With an ``answerer`` (the paper's VQA): ``Discrete(4)``, and the answerer
    answers from the last 5 frames when the episode ends. Without ``data``: ``Discrete(4)``.

    ## Observation Space
    ``Dict`` with the chosen ``sensors``: ``rgb`` (H, W, 3) uint8; ``depth`` (H, W, 1) float32
    metres along the view axis; ``semantic`` (H, W, 3) int32 with instance (object id + 1),
    category (``eqa.house.catalog.SEMANTIC_ID``) and room (room id + 1) per pixel. Always
    ``question``: ``MultiDiscrete([V] * 24)`` token ids of the dataset's vocabulary
    (START ... END, NULL-padded; all NULL without a question) and ``question_length``:
    ``Discrete(25)``, the number of tokens before the padding.

    ## Rewards
    The paper's RL reward (``eqa train rl``): ``shaping`` x the decrease of geodesic distance
    (m) to the target region at each action, minus ``step_penalty`` per action, plus
    ``answer_reward`` when the agent stops and the answer is right.

    ## Starting State
    ``reset(seed=...)`` draws from ``self.np_random``. With ``data``: an episode of
    :attr:`episodes` (every question of the split that has the spawn). ``options`` may pick it:
    ``{"episode": i}`` or ``{"question_id": "s1_00003/004", "spawn": "T30"}``. Without
    ``data``: a house, a free start and a target object; ``options`` may fix ``house`` (index),
    ``start`` ((x, y, heading index)), ``target_object`` (object id or None) and ``question``
    (token ids).

    ## Episode End
    Terminated when the agent stops (or answers); truncated after ``max_actions`` actions (100).
    The last ``info`` then holds the paper's metrics: ``d_0``, ``d_T``, ``d_delta``, ``d_min``
    (geodesic m to the target region), ``r_T`` / ``r_e`` (ended in / entered the target's room),
    ``stop`` and, with a question, ``answer``, ``answer_correct``, ``question_type``.

    ## Arguments
    ``data``: dataset folder (None: free roaming); ``split``: "train", "val" or "test";
    ``spawn``: "T10", "T30", "T50", a list of them, or None for all three; ``answerer``: None,
    "vqa" (the shipped VQA and CNN) or a run folder holding ``cnn.pt`` and ``vqa.pt``;
    ``houses``, ``n_houses``, ``house_seed``: the houses when there is no ``data`` (paths or
    House objects, else ``n_houses`` generated from ``house_seed``); ``size``: image side or
    (width, height); ``sensors``: any of "rgb", "depth", "semantic"; ``max_actions``;
    ``render_mode``: None or "rgb_array"; ``target_margin``: margin of the target region around
    the object (m; the dataset's own with ``data``); ``shaping``, ``step_penalty``,
    ``answer_reward``: the reward's terms.

    ## Version History
    v0: first version. Dataset episodes, the answer step, ``question_length``, ``sensors``
    (default RGB only) and the paper's reward came with the episode env; the earlier
    ``depth=`` / ``semantic=`` flags are ``sensors=("rgb", "depth", "semantic")``.
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 10}

    def __init__(
        self,
        data: str | os.PathLike | None = None,
        split: str = "train",
        spawn: str | Sequence[str] | None = None,
        answerer: str | os.PathLike | None = None,
        houses: Sequence[str | os.PathLike | House] | None = None,
        n_houses: int = 4,
        house_seed: int = 0,
        size: int | tuple[int, int] = 224,
        sensors: Sequence[str] = ("rgb",),
        max_actions: int = AGENT.max_actions,
        render_mode: str | None = None,
        target_margin: float | None = None,
        shaping: float = SHAPING,
        step_penalty: float = STEP_PENALTY,
        answer_reward: float = ANSWER_REWARD,
    ):
        """See the class docstring's Arguments section."""
        if render_mode not in (None, "rgb_array"):
            raise ValueError(f"render_mode must be None or 'rgb_array', got {render_mode!r}")
        self.render_mode = render_mode
        sensors = (sensors,) if isinstance(sensors, str) else tuple(sensors)
        unknown = [s for s in sensors if s not in SENSORS]
        if unknown or not sensors:
            raise ValueError(
                f"sensors={sensors!r}: choose one or more of {', '.join(SENSORS)}, "
                "e.g. sensors=('rgb',)"
            )
        self.sensors = tuple(s for s in SENSORS if s in sensors)
        self.width, self.height = (size, size) if isinstance(size, int) else size
        self.max_actions = max_actions
        self.reward_terms = (shaping, step_penalty, answer_reward)
        self.data_dir: Path | None = None
        self.dataset: DatasetRecord | None = None
        self.episodes: list[EpisodeSpec] = []
        if data is not None:
            if houses is not None:
                raise ValueError("pass data (a dataset's houses) or houses, not both")
            ds = self._load_episodes(data, split, spawn)
            vocab = ds["vocab"]["questions"]
            margin = dataset_margin(ds)
            self.target_margin = margin if target_margin is None else target_margin
        else:
            if spawn is not None or answerer is not None:
                raise ValueError("spawn and answerer need data=DATASET_FOLDER (questions)")
            vocab = question_vocab()
            self.target_margin = TARGET_MARGIN if target_margin is None else target_margin
        self._house_specs = list(houses) if houses is not None else None
        self._n_houses, self._house_seed = n_houses, house_seed
        if self._house_specs is not None and not self._house_specs:
            raise ValueError("houses is empty: pass house files or leave it None to generate")
        self.vocab = vocab
        self.answers: list[str] = []
        if self.dataset is not None:
            a = self.dataset["vocab"]["answers"]
            self.answers = sorted(a, key=a.get)
        self._answerer_spec = answerer
        self._answerer: Any = None  # (encoder, vqa, image size), loaded on the first answer
        h, w = self.height, self.width
        obs: dict[str, spaces.Space] = {}
        if "rgb" in self.sensors:
            obs["rgb"] = spaces.Box(0, 255, (h, w, 3), np.uint8)
        if "depth" in self.sensors:
            obs["depth"] = spaces.Box(0.0, FAR, (h, w, 1), np.float32)
        if "semantic" in self.sensors:
            obs["semantic"] = spaces.Box(0, np.iinfo(np.int32).max, (h, w, 3), np.int32)
        obs["question"] = spaces.MultiDiscrete(np.full(QUESTION_LENGTH, len(vocab)), np.int64)
        obs["question_length"] = spaces.Discrete(QUESTION_LENGTH + 1)
        self.observation_space = spaces.Dict(obs)
        answering = self.dataset is not None and answerer is None
        self.action_space = spaces.Discrete(N_NAV_ACTIONS + (len(self.answers) if answering else 0))
        self._renderer: Renderer | None = None
        self._answer_renderer: Renderer | None = None
        self._states: dict[Any, _HouseState] = {}
        self._mesh: Mesh | None = None  # the current house's, for the renderers
        self._current: Any = None
        self._ready = False
        self._frame: Frame | None = None
        self.question_record: QuestionRecord | None = None
        self.episode: EpisodeSpec | None = None

    # -- dataset -------------------------------------------------------------------------------

    def _load_episodes(self, data, split: str, spawn) -> DatasetRecord:
        if split not in SPLITS:
            raise ValueError(f"split={split!r}: must be one of {', '.join(SPLITS)}")
        spawns = SPAWNS if spawn is None else (spawn,) if isinstance(spawn, str) else spawn
        spawns = tuple(spawns)
        bad = [s for s in spawns if s not in SPAWNS]
        if bad or not spawns:
            raise ValueError(
                f"spawn={spawn!r}: use 'T10', 'T30', 'T50', a list of them, or None for all"
            )
        self.data_dir = Path(data)
        self.dataset = ds = load_dataset(self.data_dir, check_houses=False)
        self._questions = {q["id"]: q for h in ds["splits"][split] for q in ds["questions"][h]}
        for qid in sorted(self._questions):
            q = self._questions[qid]
            for s in spawns:
                start = spawn_index(q, s)
                if start is not None:
                    self.episodes.append(EpisodeSpec(q["house"], qid, s, start))
        if not self.episodes:
            raise ValueError(
                f"{self.data_dir}: the {split} split has no question with a {'/'.join(spawns)} "
                "spawn; pick another split or spawn, or build a larger dataset"
            )
        self.split, self.spawns = split, spawns
        return ds

    def _pick_episode(self, options: dict[str, Any]) -> EpisodeSpec:
        known = {"episode", "question_id", "spawn"}
        extra = set(options) - known
        if extra:
            raise ValueError(
                f"options {sorted(extra)} are for the env without data; with a dataset use "
                "{'episode': i} or {'question_id': ..., 'spawn': 'T30'}"
            )
        if "episode" in options:
            i = options["episode"]
            if not _is_int(i) or not 0 <= i < len(self.episodes):
                raise ValueError(
                    f"options['episode'] = {i!r}: must be an integer in 0..{len(self.episodes) - 1}"
                )
            return self.episodes[int(i)]
        if "question_id" in options:
            qid, s = options["question_id"], options.get("spawn")
            found = [e for e in self.episodes if e.question == qid and s in (None, e.spawn)]
            if not found:
                raise ValueError(
                    f"question {qid!r} with spawn {s!r} is not an episode of this env "
                    f"(split {self.split!r}, spawns {list(self.spawns)}); see env.episodes"
                )
            return found[0]
        pool = self.episodes
        if "spawn" in options:
            pool = [e for e in self.episodes if e.spawn == options["spawn"]]
            if not pool:
                raise ValueError(
                    f"options['spawn'] = {options['spawn']!r}: this env's spawns are "
                    f"{list(self.spawns)}"
                )
        return pool[int(self.np_random.integers(len(pool)))]

    # -- houses --------------------------------------------------------------------------------

    @property
    def n_houses(self) -> int:
        """How many houses episodes are drawn from."""
        if self.dataset is not None:
            return len({e.house for e in self.episodes})
        return len(self._house_specs) if self._house_specs is not None else self._n_houses

    def _state(self, key: Any) -> _HouseState:
        if key not in self._states:
            if self.dataset is not None and self.data_dir is not None:
                house = load_house(house_path(self.data_dir, self.dataset, key))
            elif self._house_specs is None:
                house = generate_house(self._house_seed, key)
            else:
                spec = self._house_specs[key]
                house = spec if isinstance(spec, House) else load_house(spec)
            grid = OccupancyGrid(house)
            if len(self._states) >= HOUSE_CACHE:
                self._states.pop(next(k for k in self._states if k != self._current))
            self._states[key] = _HouseState(house, grid, Collider(house), np.argwhere(grid.free))
        return self._states[key]

    @property
    def house(self) -> House:
        """The house of the current episode."""
        return self._here().house

    @property
    def grid(self) -> OccupancyGrid:
        """The occupancy grid of the current episode's house."""
        return self._here().grid

    def _here(self) -> _HouseState:
        if self._current is None:
            raise RuntimeError("no episode: call reset() first (close() and pickling end one)")
        return self._state(self._current)

    def _enter(self, key: Any) -> _HouseState:
        st = self._state(key)
        if self._renderer is None:
            self._renderer = Renderer(self.width, self.height)
        if self._current != key:
            self._mesh = house_mesh(st.house)
            self._renderer.load(self._mesh)
            if self._answer_renderer is not None:
                self._answer_renderer.load(self._mesh)
            self._current = key
        return st

    # -- episode -------------------------------------------------------------------------------

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        """Start an episode; see the class docstring's Starting State section."""
        super().reset(seed=seed)
        self._ready = False  # a reset that fails leaves no episode to step
        options = options or {}
        if self.dataset is not None:
            self._reset_question(self._pick_episode(options))
        else:
            self._reset_free(options)
        self.actions_taken = 0
        self.path = [(self.pose.x, self.pose.y)]
        self.poses = [self.pose.as_list()]
        self.rooms = [self.grid.room_at(self.pose.x, self.pose.y)]
        self._distance = self._geodesic()
        self.distances = [self._distance]
        self._ready = True
        return self._observe(), self._info(collision=False)

    def _reset_question(self, ep: EpisodeSpec) -> None:
        st = self._enter(ep.house)
        q = self._questions[ep.question]
        self.episode, self.question_record = ep, q
        x, y, heading = q["expert"]["poses"][ep.start]
        self.pose = Pose(float(x), float(y), int(heading) % N_HEADINGS)
        t = q["target"]
        self.target_object = t.get("object")
        self.target_room = int(t["room"])
        region = question_region(st.grid, st.house, q, self.target_margin)
        self._distance_field = st.grid.distance_to(region) if region.any() else None
        self._set_question(encode_question(q["question"], self.vocab))

    def _reset_free(self, options: dict[str, Any]) -> None:
        k = options.get("house")
        if k is None:
            k = int(self.np_random.integers(self.n_houses))
        if not _is_int(k) or not 0 <= k < self.n_houses:
            raise ValueError(
                f"options['house'] = {k!r}: must be an integer in 0..{self.n_houses - 1}"
            )
        st = self._enter(int(k))
        self.episode, self.question_record = None, None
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
        self.target_room = -1
        if self.target_object is not None:
            obj = st.house.objects[self.target_object]
            self.target_room = obj.room
            region = target_region(
                st.grid, st.house, self.target_object, obj.room, self.target_margin
            )
            if region.any():
                self._distance_field = st.grid.distance_to(region)
        tokens = list(options.get("question", ()))
        n_tokens = len(self.vocab)
        if len(tokens) > QUESTION_LENGTH or not all(
            _is_int(t) and 0 <= t < n_tokens for t in tokens
        ):
            raise ValueError(
                f"options['question'] must be at most {QUESTION_LENGTH} token ids in "
                f"0..{n_tokens - 1} (eqa.questions.vocab.question_tokens makes them)"
            )
        self._set_question(tokens)

    def _set_question(self, tokens: Sequence[int]) -> None:
        question = np.zeros(QUESTION_LENGTH, dtype=np.int64)
        question[: len(tokens)] = tokens
        self.question = question
        self.question_length = int(np.count_nonzero(question))

    def step(self, action):
        """Apply one action; see the class docstring's Rewards and Episode End sections."""
        if self._current is None or not self._ready:
            raise RuntimeError("call reset() (successfully) before step()")
        if not _is_int(action) or not self.action_space.contains(action):
            raise ValueError(
                f"action {action!r} is not in Discrete({self.action_space.n}): an integer, "
                f"{ACTION_NAMES}" + (", then 4 + k answers env.answers[k]" if self.answers else "")
            )
        action = int(action)
        answer = action - N_NAV_ACTIONS if action >= N_NAV_ACTIONS else None
        move = STOP if answer is not None else action
        self.pose, collided = step_pose(self.pose, move, self._state(self._current).collider)
        self.actions_taken += 1
        if move == FORWARD and not collided:
            self.path.append((self.pose.x, self.pose.y))
        previous, self._distance = self._distance, self._geodesic()
        self.poses.append(self.pose.as_list())
        self.rooms.append(self.grid.room_at(self.pose.x, self.pose.y))
        self.distances.append(self._distance)
        shaping, step_penalty, answer_reward = self.reward_terms
        reward = -step_penalty
        if previous is not None and self._distance is not None:
            if np.isfinite(previous) and np.isfinite(self._distance):
                reward += shaping * float(previous - self._distance)
        terminated = move == STOP
        truncated = not terminated and self.actions_taken >= self.max_actions
        obs = self._observe()
        info = self._info(collision=collided)
        if terminated or truncated:
            self._ready = False
            info.update(self._final_metrics(stopped=terminated))
            if self.question_record is not None:
                if self._answerer_spec is not None:
                    answer = self._vqa_answer(stopped=terminated)
                truth = self.question_record["answer"]
                correct = answer is not None and self.answers[answer] == truth
                info.update(
                    answer=None if answer is None else self.answers[answer],
                    answer_correct=bool(correct),
                    truth=truth,
                )
                if correct and terminated:
                    reward += answer_reward
        return obs, float(reward), terminated, truncated, info

    def _geodesic(self) -> float | None:
        if self._distance_field is None:
            return None
        return distance_at(self._distance_field, self.grid, self.pose.x, self.pose.y)

    def _final_metrics(self, stopped: bool) -> dict[str, Any]:
        d = np.array([np.nan if v is None else v for v in self.distances], dtype=float)
        d[~np.isfinite(d)] = np.nan
        out: dict[str, Any] = {
            "d_0": float(d[0]),
            "d_T": float(d[-1]),
            "d_delta": float(d[0] - d[-1]),
            "d_min": float(np.nanmin(d)) if np.isfinite(d).any() else float("nan"),
            # No target room (free roaming without objects): never "in the target's room".
            "r_T": bool(self.target_room >= 0 and self.rooms[-1] == self.target_room),
            "r_e": bool(self.target_room >= 0 and self.target_room in self.rooms),
            "stop": bool(stopped),
        }
        if self.question_record is not None:
            st = self._state(self._current)
            entry = question_region(st.grid, st.house, self.question_record, GOAL_ENTRY_MARGIN)
            centre = st.grid.distance_to_point(*goal_center(st.house, self.question_record), entry)
            d_goal = distance_at(centre, st.grid, self.pose.x, self.pose.y)
            out["d_goal_center"] = d_goal if np.isfinite(d_goal) else float("nan")
        return out

    def _vqa_answer(self, stopped: bool) -> int:
        """The answerer's answer from the last 5 frames (expert frames before the spawn pad)."""
        import torch

        from eqa.models.checkpoint import SHIPPED, load_answerer, load_encoder
        from eqa.models.cnn import Encoder, inference_encoder
        from eqa.questions.vocab import question_tokens
        from eqa.rollout.episodes import FeatureCache

        q, ep, ds = self.question_record, self.episode, self.dataset
        assert q is not None and ep is not None and ds is not None and self._mesh is not None
        if self._answerer is None:
            spec = str(self._answerer_spec)
            folder = SHIPPED if spec == "vqa" else Path(spec)
            cnn, vqa = folder / "cnn.pt", folder / "vqa.pt"
            if not (cnn.is_file() and vqa.is_file()):
                raise FileNotFoundError(
                    f"answerer={self._answerer_spec!r}: {folder} lacks cnn.pt and vqa.pt; pass "
                    "'vqa' for the shipped models or a folder from `eqa train vqa`"
                )
            enc, ck = load_encoder(cnn)
            image = ck["config"]["size"]
            model, _ = load_answerer(vqa, ds, Encoder.feature_dim(image), kind="vqa")
            self._answerer = (inference_encoder(enc), model, image)
        encoder, model, image = self._answerer
        if self._answer_renderer is None:
            self._answer_renderer = Renderer(image)
            self._answer_renderer.load(self._mesh)
        seen = self.poses[:-1] if stopped else self.poses
        before = q["expert"]["poses"][max(0, ep.start - ANSWER_FRAMES) : ep.start]
        frames = (before + seen)[-ANSWER_FRAMES:]
        frames = [frames[0]] * (ANSWER_FRAMES - len(frames)) + frames
        feats = FeatureCache(self._answer_renderer, encoder)(frames).reshape(1, ANSWER_FRAMES, -1)
        tokens = torch.from_numpy(question_tokens([q["question"]], self.vocab))
        with torch.no_grad():
            logits, _ = model(tokens, feats)
        return int(logits[0].argmax())

    def _observe(self) -> dict[str, Any]:
        assert self._renderer is not None
        f = self._renderer.render(
            self.pose.x,
            self.pose.y,
            self.pose.yaw,
            depth="depth" in self.sensors,
            semantic="semantic" in self.sensors,
        )
        self._frame = f
        obs: dict[str, Any] = {}
        if "rgb" in self.sensors:
            obs["rgb"] = f.rgb
        if "depth" in self.sensors:
            obs["depth"] = f.depth[..., None]
        if "semantic" in self.sensors:
            obs["semantic"] = np.stack([f.instance, f.category, f.room], axis=-1).astype(np.int32)
        obs["question"] = self.question.copy()
        obs["question_length"] = np.int64(self.question_length)
        return obs

    def _info(self, collision: bool) -> dict[str, Any]:
        room = self.grid.room_at(self.pose.x, self.pose.y)
        info = {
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
        q, ep = self.question_record, self.episode
        if q is not None and ep is not None:
            info.update(
                question=q["question"],
                question_id=q["id"],
                question_type=q["type"],
                spawn=ep.spawn,
            )
        return info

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
        """Release the GL contexts; the env can be reset again afterwards."""
        for r in (self._renderer, self._answer_renderer):
            if r is not None:
                r.release()
        self._renderer = self._answer_renderer = None
        self._current = None
        self._ready = False

    def __getstate__(self):
        # GL objects cannot cross processes: drop them, they are rebuilt on the next reset.
        state = self.__dict__.copy()
        state.update(_renderer=None, _answer_renderer=None, _current=None, _frame=None, _mesh=None)
        state.update(_answerer=None, _ready=False)
        return state


def _is_int(v: Any) -> bool:
    """An integer (Python or numpy, 0-d arrays included), not a bool, float or string."""
    if isinstance(v, np.ndarray) and v.shape == ():
        v = v.item()
    return isinstance(v, int | np.integer) and not isinstance(v, bool | np.bool_)


def make_env(**kwargs: Any) -> gym.Env:
    """``gym.make("eqa/EmbodiedQA-v0", **kwargs)``: the env with Gymnasium's checks around it."""
    register_envs()
    return gym.make(ENV_ID, **kwargs)


def register_envs() -> None:
    """Register ``eqa/EmbodiedQA-v0`` with Gymnasium (importing ``gymnasium`` does it too)."""
    if ENV_ID not in gym.registry:
        gym.register(id=ENV_ID, entry_point="eqa.env:EmbodiedQAEnv")


register_envs()
