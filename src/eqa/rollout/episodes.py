"""Running navigation episodes with live rendering, many at once, house by house.

An episode is (question, spawn, row). The agent starts ``k`` actions before the end of the
question's expert path (T-k, the spawn index the dataset stores; a question whose path is
shorter than k has no T-k episode and is counted as skipped), first warms up on the (at most) 5
expert steps before the spawn (teacher-forced), then acts for at most ``max_actions`` actions or
until it stops. Every step renders the frame each agent that looks sees, encodes all of them in
one batch with the frozen CNN (features are cached per house by pose: navigators often see the
same views), and moves the agents with the simulator's own motion model and collisions. At the
end the VQA model answers from the last 5 frames (expert frames before the spawn fill in when
the agent saw fewer).

The modular rows (:mod:`eqa.rollout.modular`) do not read features: every step they are handed
the rendered frame (RGB and depth; the semantic render too for Modular-True) and the pose, and
told when a forward move collided; they get no warm-up.

:meth:`RolloutWorker.run_house` runs one :class:`HouseJob` in five phases: plan the episodes,
start one agent per row, warm up, act in lockstep, answer. Work is split by house over worker
processes (:mod:`eqa.parallel`); each :class:`RolloutWorker` holds a renderer, the encoder, the
answerer and the navigators.
"""

from __future__ import annotations

import math
import zlib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch

from eqa.data.format import QuestionRecord, house_path, load_dataset, target_margin
from eqa.house.catalog import SEMANTIC_ID
from eqa.house.grid import GOAL_ENTRY_MARGIN, OccupancyGrid, distance_at, target_region
from eqa.house.mesh import Mesh, house_mesh
from eqa.house.model import House, load_house
from eqa.models.checkpoint import load_answerer, load_encoder, load_navigator, load_perception
from eqa.models.cnn import Encoder, encode_rgb, inference_encoder
from eqa.models.nav import N_FRAMES, START, STOP
from eqa.parallel import WorkerPool, default_workers
from eqa.params import AGENT
from eqa.questions.vocab import encode_question, question_tokens
from eqa.rollout import modular
from eqa.rollout.agents import QUESTION_ONLY, Agent, RandomAgent, ReplayAgent, row_agent
from eqa.rollout.answer_stop import ANSWER_STOP_SUFFIX, answer_stop_base, settled, watching
from eqa.rollout.colour import COLOUR_TYPES, WAY_STRIDE, ColourReader, histogram, object_colours
from eqa.rollout.colour import MIN_PIXELS as COLOUR_MIN_PIXELS
from eqa.rollout.look import SEARCH_SUFFIX, LookAgent, base_row
from eqa.rollout.modular import (
    MODULAR_ROWS,
    PERCEPTION_CKPT,
    CnnPerception,
    ModularAgent,
    TruePerception,
    category_ids,
    question_category,
    question_relation,
    room_affinity,
)
from eqa.rollout.relation import RELATION_TYPES, answer_ids, fused_scores, neighbour_counts
from eqa.rollout.rooms import room_colours, room_prior, wanted_rooms
from eqa.sim.agent import N_HEADINGS, Collider, Pose, step_pose
from eqa.sim.render import Renderer, render_poses

HOUSE_CACHE = 64  # houses a worker keeps loaded (about 6 MB each)
VISIBLE_SHARE = 0.01  # an object "in view" covers at least this share of a frame's pixels
PAPER_ANSWERER_ROW = "ShortestPath+VQA"  # answers with the paper's VQA, always
WARMUP = 5  # expert steps before the spawn that recurrent agents are teacher-forced on


@dataclass
class HouseJob:
    """The episodes of one house: every question x spawn x row."""

    house: str
    questions: list[str]  # question ids
    spawns: list  # names like "T10", or integers k
    rows: list[str]  # row names: a loaded navigator's, or a baseline's
    seed: int = 0  # seeds the Random row and sampled actions
    sample: bool = False  # draw actions from the policy (RL) instead of the most likely
    record: bool = False  # keep the frames and decisions (RL)
    max_actions: int = AGENT.max_actions
    replays: dict[tuple, list[int]] = field(default_factory=dict)  # HumanNav's actions
    repeats: int = 1  # episodes per (question, spawn, row): RL samples several from one start
    # The evaluation's diagnostics, ``visible`` (a semantic render of every answer pose) and
    # ``goal_distance``; training that rewards neither leaves them NaN (PPO: about 12% of a
    # rollout step once the policy stops early, docs/BENCHMARKS.md)
    diagnostics: bool = True


@dataclass
class Episode:
    """One finished episode: where the agent went and what it answered."""

    question: str
    spawn: str
    row: str
    poses: list  # [x, y, heading] from the spawn to the end
    actions: list
    stopped: bool
    distances: list  # geodesic distance (m) to the target region at every pose
    rooms: list  # room id at every pose
    target_room: int
    goal_distance: float = float("nan")  # at the end: geodesic metres to the goal's centre
    scores: np.ndarray | None = None  # answer scores
    answer: int = -1
    visible: float = float("nan")  # largest share of target-object pixels in the answer frames
    answer_poses: list = field(default_factory=list)  # the 5 poses whose frames were answered from
    attention: np.ndarray | None = None  # the answerer's weights over those 5 frames
    # RL: features and decisions; "frames" holds the steps whose agent read them (a look row's
    # end when its navigator stops)
    record: dict[str, Any] = field(default_factory=dict)


@dataclass
class _Running:
    """An episode in progress."""

    q: QuestionRecord  # the dataset's question entry
    spawn: Any
    row: str
    start: int  # index of the spawn pose in the expert path
    pose: Pose  # where the agent is now
    warmup: int = 0  # teacher-forced expert steps before the spawn
    first_prev: int = START  # the action before the agent's first step
    slot: int = 0  # index among its agent's episodes
    poses: list = field(default_factory=list)
    actions: list = field(default_factory=list)
    stopped: bool = False
    done: bool = False
    frames: list = field(default_factory=list)  # features seen (RL)
    warm_actions: list = field(default_factory=list)  # the warm-up's actions (RL)
    said: dict = field(default_factory=dict)  # an answer-stop row's answer per prefix


def question_region(
    grid: OccupancyGrid, house: House, q: QuestionRecord, margin: float
) -> np.ndarray:
    """A dataset question's target region (:func:`eqa.house.grid.target_region`)."""
    t = q["target"]
    return target_region(grid, house, t.get("object"), t["room"], margin)


def spawn_index(q: QuestionRecord, spawn) -> int | None:
    """Index into the expert poses of spawn ``spawn`` ("T30" or 30), None when the path is shorter.

    The dataset's stored spawns (T-10 / T-30 / T-50) are used as they are; other T-k (the RL
    curriculum's T-20, T-40) are k actions before the end when the path has them.
    """
    name = spawn if isinstance(spawn, str) else f"T{spawn}"
    stored = q["expert"].get("spawns", {})
    if name in stored:
        return int(stored[name])
    start = len(q["expert"]["actions"]) - int(name.lstrip("T"))
    return start if start >= 0 else None


def answer_poses(q: QuestionRecord, start: int, seen: list) -> list:
    """The 5 poses whose frames the answerer sees after an agent saw ``seen`` from ``start``.

    The last 5 of the expert poses before the spawn followed by ``seen``; fewer than 5 are
    padded with the first.
    """
    frames = (q["expert"]["poses"][max(0, start - N_FRAMES) : start] + list(seen))[-N_FRAMES:]
    return [frames[0]] * (N_FRAMES - len(frames)) + frames


def goal_center(house: House, q: QuestionRecord) -> tuple[float, float]:
    """The centre of the question's object (its room's for a room question)."""
    t = q["target"]
    obj = t.get("object")
    if obj is not None:
        o = house.objects[obj]
        return float(o.position[0]), float(o.position[1])
    x0, y0, x1, y1 = house.rooms[t["room"]].bbox
    return 0.5 * (x0 + x1), 0.5 * (y0 + y1)


def hash_id(qid: str, spawn) -> int:
    """A stable integer for (question, spawn), to seed per-episode randomness."""
    return zlib.crc32(f"{qid}|{spawn}".encode())


def pose_key(p) -> tuple[float, float, int]:
    """A pose [x, y, heading] as a cache key (position rounded to 0.1 mm)."""
    return round(p[0], 4), round(p[1], 4), int(p[2]) % N_HEADINGS


class FeatureCache:
    """Features of rendered views of one house, keyed by pose (rounded to 0.1 mm)."""

    def __init__(self, renderer: Renderer, encoder: torch.nn.Module):
        """Render with ``renderer`` (its house loaded), encode with ``encoder``."""
        self.r, self.enc = renderer, encoder
        self.cache: dict[tuple, torch.Tensor] = {}
        self.rendered = 0

    def __call__(self, poses: list) -> torch.Tensor:
        """Features (len(poses), D) of the views from ``poses`` ([x, y, heading])."""
        keys = [pose_key(p) for p in poses]
        missing = list(dict.fromkeys(k for k in keys if k not in self.cache))
        if missing:
            imgs = np.stack(
                [
                    self.r.render(
                        x, y, h * 2 * math.pi / N_HEADINGS, depth=False, semantic=False
                    ).rgb
                    for x, y, h in missing
                ]
            )
            for k, f in zip(missing, encode_rgb(self.enc, imgs), strict=True):
                self.cache[k] = f
            self.rendered += len(missing)
        return torch.stack([self.cache[k] for k in keys])


class RolloutWorker:
    """Everything one process needs to run episodes: dataset, renderer, encoder, models."""

    def __init__(
        self,
        data_dir,
        cnn_ckpt,
        vqa_ckpt,
        navigators: dict[str, str],
        kinds: dict | None = None,
        nav_vqa_ckpt: str | None = None,
        blind_ckpt: str | None = None,
        colour_answer: bool = False,
        relation_answer: bool = False,
    ):
        """Load the dataset, the encoder, the answerer, a renderer and ``navigators`` (by row).

        ``kinds``: per row, the navigator its checkpoint must hold ("pacman-rl", ...).
        ``nav_vqa_ckpt``: an answerer trained on navigators' own frames ("vqa-nav"); when given
        it answers for every row but ShortestPath+VQA, which keeps the paper's VQA.
        ``blind_ckpt``: the question-only model, which answers for the Question-only row.
        ``colour_answer``: colour questions are answered from the object's pixels that the
        perception network beside ``cnn_ckpt`` masks in the answer frames, or where they show
        too few, on the agent's way, where it masks enough (:mod:`eqa.rollout.colour`), for
        every row but ShortestPath+VQA and Question-only.
        ``relation_answer``: preposition questions' scores are weighed by the categories that
        the same network marks beside the object in the answer frames
        (:mod:`eqa.rollout.relation`), for the same rows.
        """
        self.data_dir = Path(data_dir)
        self.dataset = load_dataset(data_dir, check_houses=False)
        enc, ck = load_encoder(cnn_ckpt)
        self.size = ck["config"]["size"]
        self.encoder = inference_encoder(enc)
        dim = Encoder.feature_dim(self.size)
        self.vqa, _ = load_answerer(vqa_ckpt, self.dataset, dim, kind="vqa")
        self.nav_vqa = (
            load_answerer(nav_vqa_ckpt, self.dataset, dim, kind="vqa-nav")[0]
            if nav_vqa_ckpt
            else None
        )
        self.blind = (
            load_answerer(blind_ckpt, self.dataset, dim, kind="blind")[0] if blind_ckpt else None
        )
        self.renderer = Renderer(self.size)
        self.cnn_ckpt = cnn_ckpt
        self._perceptions: dict[str, Any] = {}
        self._affinity: np.ndarray | None = None
        self._room_prior: np.ndarray | None = None
        self._colours: np.ndarray | None = None
        self.colour_answer = colour_answer
        self.relation_answer = relation_answer
        self._colour_reader: ColourReader | None = None
        kinds = kinds or {}
        self.models = {
            row: load_navigator(p, self.dataset, kinds.get(row))[0] for row, p in navigators.items()
        }
        self.margin = target_margin(self.dataset)
        self.houses: dict[str, tuple[House, OccupancyGrid, Collider, Mesh]] = {}

    def close(self) -> None:
        """Release the renderer (its GL context)."""
        self.renderer.release()

    def house(self, hid: str) -> tuple[House, OccupancyGrid, Collider, Mesh]:
        """House, grid, collider and mesh of ``hid``, kept for the most recent houses."""
        if hid not in self.houses:
            if len(self.houses) >= HOUSE_CACHE:
                self.houses.pop(next(iter(self.houses)))
            house = load_house(house_path(self.data_dir, self.dataset, hid))
            self.houses[hid] = (house, OccupancyGrid(house), Collider(house), house_mesh(house))
        return self.houses[hid]

    def perception(self, row: str):
        """The perception of a modular row, made on first use."""
        if row not in self._perceptions:
            if row == "Modular-True":
                self._perceptions[row] = TruePerception()
            else:
                path = Path(self.cnn_ckpt).with_name(PERCEPTION_CKPT)
                self._perceptions[row] = CnnPerception(load_perception(path))
        return self._perceptions[row]

    def _count_train_houses(self) -> None:
        """The train houses' room affinity and room prior, in one pass over their files."""
        train = self.dataset["splits"]["train"]
        houses = [load_house(house_path(self.data_dir, self.dataset, h)) for h in train]
        self._affinity, self._room_prior = room_affinity(houses), room_prior(houses)

    def affinity(self) -> np.ndarray:
        """:func:`~eqa.rollout.modular.room_affinity` of the train houses, made on first use."""
        if self._affinity is None:
            self._count_train_houses()
        assert self._affinity is not None
        return self._affinity

    def rooms(self) -> tuple[np.ndarray | None, np.ndarray | None]:
        """The room knobs' colour table and room prior (:mod:`eqa.rollout.rooms`), if one is on."""
        if not modular.rooms_on():
            return None, None
        if self._room_prior is None:
            self._count_train_houses()
        if self._colours is None:
            self._colours = room_colours(self.data_dir, self.dataset)
        return self._colours, self._room_prior

    def run_bundle(self, bundle: dict) -> list[tuple[list[Episode], dict]]:
        """Several house jobs sharing ``bundle["weights"]`` (sent once per worker, not per job)."""
        for row, state in bundle.get("weights", {}).items():
            self.models[row].load_state_dict(state)
        return [self.run_house(j) for j in bundle["jobs"]]

    def run_house(self, job: HouseJob) -> tuple[list[Episode], dict]:
        """Run every (question, spawn, row) episode of one house; episodes and counters."""
        house, grid, collider, mesh = self.house(job.house)
        self.renderer.load(mesh)
        feats = FeatureCache(self.renderer, self.encoder)
        runs, skipped = self._plan(job)
        agents = self._start_agents(job, runs)
        by_row = {row: [e for e in runs if e.row == row] for row in job.rows}
        self._warm_up(agents, by_row, feats, job.record)
        stops = None
        if any(r.endswith(ANSWER_STOP_SUFFIX) for r in job.rows):
            hists: dict = {}  # this house's colour histograms by (pose, category)
            stops = lambda sub: self._answer_stops(sub, feats, hists)  # noqa: E731
        self._act(agents, runs, feats, collider, job, self.renderer, stops)
        episodes = self._answer(runs, agents, feats, house, grid, job.record, job.diagnostics)
        steps = sum(len(e.actions) for e in runs)
        return episodes, {"rendered": feats.rendered, "steps": steps, "skipped": skipped}

    # -- phases ----------------------------------------------------------------------------------

    def _plan(self, job: HouseJob) -> tuple[list[_Running], dict[str, int]]:
        """The episodes, in (question, spawn, row) order, and the questions skipped per spawn."""
        by_id = {q["id"]: q for q in self.dataset["questions"][job.house]}
        runs = []
        skipped = {str(sp): 0 for sp in job.spawns}
        for qid in job.questions:
            q = by_id[qid]
            for sp in job.spawns:
                start = spawn_index(q, sp)
                if start is None:
                    skipped[str(sp)] += 1
                    continue
                x, y, h = q["expert"]["poses"][start]
                for row in job.rows:
                    for _ in range(job.repeats):
                        e = _Running(q=q, spawn=sp, row=row, start=start, pose=Pose(x, y, int(h)))
                        e.poses = [[x, y, int(h)]]
                        e.warmup = min(WARMUP, start) if row in self.models else 0
                        k = start - e.warmup - 1  # the action before the first the agent sees
                        e.first_prev = q["expert"]["actions"][k] if k >= 0 else START
                        runs.append(e)
        return runs, skipped

    def _start_agents(self, job: HouseJob, runs: list[_Running]) -> dict[str, Agent]:
        """One agent per row, started on that row's episodes."""
        qv = self.dataset["vocab"]["questions"]
        agents = {}
        for row in job.rows:
            members = [e for e in runs if e.row == row]
            search = row.endswith(SEARCH_SUFFIX)  # its modular navigator has the room lure too
            nav = answer_stop_base(row)  # an answer-stop row runs that row's navigator
            colours, prior = self.rooms() if nav in MODULAR_ROWS or search else (None, None)
            ag = (
                ModularAgent(self.perception(nav), affinity=self.affinity(), colours=colours)
                if nav in MODULAR_ROWS
                else row_agent(self._driver(row), self.models, job.seed, job.sample)
            )
            if base_row(row) != row:  # a look (or search) row wraps its navigator
                seer = self.perception("Modular-CNN")
                then = (
                    ModularAgent(seer, affinity=self.affinity(), colours=colours)
                    if search
                    else None
                )
                ag = LookAgent(ag, seer, then)
            tokens = torch.from_numpy(question_tokens([e.q["question"] for e in members], qv))
            first = [e.first_prev for e in members]
            if isinstance(ag, RandomAgent):
                seeds = [[job.seed, hash_id(e.q["id"], e.spawn)] for e in members]
                ag.start(tokens, first, seeds)
            elif isinstance(ag, ReplayAgent):
                plans = [
                    job.replays.get((e.q["id"], e.spawn, row), [])
                    if row == "HumanNav"
                    else e.q["expert"]["actions"][e.start :]
                    for e in members
                ]
                ag.start(tokens, first, actions=plans)
            elif isinstance(ag, (ModularAgent, LookAgent)):
                programs = [e.q["program"] for e in members]
                relations = [question_relation(p) is not None for p in programs]
                cats = category_ids(programs)
                if prior is not None:
                    wanted = wanted_rooms(programs, prior)
                    ag.start(tokens, first, categories=cats, relations=relations, wanted=wanted)
                else:
                    ag.start(tokens, first, categories=cats, relations=relations)
                if isinstance(ag, LookAgent):
                    ag.viewer = self._viewer(members, depth=ag.then is not None)
            else:
                ag.start(tokens, first)
            for slot, e in enumerate(members):
                e.slot = slot
            agents[row] = ag
        return agents

    def _driver(self, row: str) -> str:
        """The row whose agent ``row`` runs: itself, or a look row's baseline without a checkpoint.

        A look row drives its own checkpoint (loaded under the look row's name) where it has one;
        else only Forward-only and Question-only, whose agents start like any other, can be
        wrapped.
        """
        base = base_row(row)
        if row in self.models or base == row:
            return row
        if base not in ("Forward-only", QUESTION_ONLY):
            raise ValueError(
                f"row {row!r}: load its navigator under that name, or wrap Forward-only or "
                f"{QUESTION_ONLY}"
            )
        return base

    def _viewer(self, members: list[_Running], depth: bool):
        """Episode slots -> their frames now and poses: a LookAgent's viewer.

        RGB, and the depth where ``depth`` (the modular navigator of a search row maps it).
        """

        def frames(slots) -> tuple[list, list]:
            runs = [members[s] for s in slots]
            return _views(self.renderer, runs, depth=depth), [e.poses[-1] for e in runs]

        return frames

    @staticmethod
    def _warm_up(agents: dict[str, Agent], by_row: dict, feats: FeatureCache, record: bool):
        """Teacher-force the looking agents on the expert steps before their spawn."""
        for w in range(WARMUP, 0, -1):
            for row, ag in agents.items():
                if not ag.needs_features:
                    continue
                sub = [e for e in by_row[row] if e.start - w >= 0]
                if not sub:
                    continue
                f = feats([e.q["expert"]["poses"][e.start - w] for e in sub])
                acts = [e.q["expert"]["actions"][e.start - w] for e in sub]
                ag.step(np.array([e.slot for e in sub]), f, forced=np.array(acts))
                if record:
                    for e, fe, a in zip(sub, f, acts, strict=True):
                        e.frames.append(fe)
                        e.warm_actions.append(a)

    @staticmethod
    def _act(agents: dict[str, Agent], runs: list[_Running], feats, collider, job, renderer, stops):
        """Lockstep: every still-running episode takes one action per iteration.

        ``stops``: for the answer-stop rows, their episodes -> which of them stop now
        (:meth:`_answer_stops`), or None.
        """
        for _ in range(job.max_actions):
            active = [e for e in runs if not e.done]
            if not active:
                break
            for row, ag in agents.items():
                sub = [e for e in active if e.row == row]
                if not sub:
                    continue
                slots = np.array([e.slot for e in sub])
                reads = ag.reads_features(slots)
                f = _features(feats, sub, reads) if reads.any() else None
                if isinstance(ag, ModularAgent):
                    views = _views(renderer, sub, semantic=ag.perception.needs_semantic)
                    ag.observe(slots, views, [e.poses[-1] for e in sub])
                acts = ag.step(slots, f)
                if stops is not None and row.endswith(ANSWER_STOP_SUFFIX):
                    acts = np.where(stops(sub), STOP, acts)
                for k, (e, a) in enumerate(zip(sub, acts, strict=True)):
                    a = int(a)
                    if job.record and f is not None and reads[k]:
                        e.frames.append(f[k])
                    e.actions.append(a)
                    e.pose, bumped = step_pose(e.pose, a, collider)
                    if bumped and isinstance(ag, (ModularAgent, LookAgent)):
                        ag.bumped(e.slot)
                    e.poses.append([e.pose.x, e.pose.y, e.pose.heading])
                    if a == STOP:
                        e.stopped = e.done = True
                    elif len(e.actions) >= job.max_actions:
                        e.done = True

    def object_shares(self, objects: list, frames: list[list]) -> list[float]:
        """Per entry, the largest pixel share of object ``objects[k]`` in the views ``frames[k]``.

        ``frames[k]`` lists poses [x, y, heading] in the house the renderer holds; NaN where
        the object is None (a question about a room). The semantic render of every distinct
        pose is drawn once per call.
        """
        shares: dict[tuple, np.ndarray] = {}
        out = []
        for obj, poses in zip(objects, frames, strict=True):
            if obj is None:
                out.append(float("nan"))
                continue
            best = 0.0
            for pose in poses:
                key = pose_key(pose)
                if key not in shares:
                    x, y, h = key
                    inst = self.renderer.render(
                        x, y, h * 2 * math.pi / N_HEADINGS, depth=False
                    ).instance
                    ids, counts = np.unique(inst, return_counts=True)
                    shares[key] = np.stack([ids, counts / inst.size])
                ids, frac = shares[key]
                hit = frac[ids == obj + 1]
                best = max(best, float(hit[0]) if len(hit) else 0.0)
            out.append(best)
        return out

    def _read_colours(
        self,
        runs: list[_Running],
        last: list,
        scores: np.ndarray,
        ways: list | None = None,
        hists: dict | None = None,
    ) -> None:
        """Overwrite the scores of colour questions whose frames show the object.

        The object's pixels are those the perception network gives the question's category at
        the weak target's probability; with at least :data:`~eqa.rollout.colour.MIN_PIXELS` of
        them in the answer frames, :class:`~eqa.rollout.colour.ColourReader` names the colour.
        Where those frames hold fewer, it reads every
        :data:`~eqa.rollout.colour.WAY_STRIDE`-th pose of the way instead, back from the last
        (the agent's memory of its own camera); where the way holds fewer too, the VQA's answer
        stands. The episode keeps the VQA's attention over the answer frames.

        ``ways``: per run, the poses read as its way (default: its own, back from the last);
        ``hists``: a cache of each pose's masked pixels by (pose, category), filled as poses are
        read (an answer-stop row reads them every step; the way only where the answer frames
        show too little, as without it).
        """
        own = [
            k
            for k, e in enumerate(runs)
            if e.q["type"] in COLOUR_TYPES and e.row not in (PAPER_ANSWERER_ROW, QUESTION_ONLY)
        ]
        if not own:
            return
        if self._colour_reader is None:
            self._colour_reader = object_colours(self.data_dir, self.dataset, self.size)
        net = self.perception("Modular-CNN")
        answers = self.dataset["vocab"]["answers"]

        def masked(poses: list, cat: int) -> np.ndarray:
            if hists is None:
                views = render_poses(self.renderer, poses, depth=False)
                weak = net(views, [cat] * len(views))[4]
                return histogram(np.stack([v.rgb for v in views]), weak)
            need = list({pose_key(p): p for p in poses if (pose_key(p), cat) not in hists}.values())
            if need:  # only the poses not masked yet, each kept on its own
                views = render_poses(self.renderer, need, depth=False)
                weak = net(views, [cat] * len(views))[4]
                for p, v, m in zip(need, views, weak, strict=True):
                    hists[pose_key(p), cat] = histogram(v.rgb[None], m[None])
            return np.sum([hists[pose_key(p), cat] for p in poses], 0)

        for k in own:
            name = question_category(runs[k].q["program"])
            if name not in SEMANTIC_ID:
                continue
            cat = SEMANTIC_ID[name]
            way = ways[k] if ways is not None else runs[k].poses[::-1][::WAY_STRIDE]
            h = masked(last[k], cat)
            if h.sum() < COLOUR_MIN_PIXELS:
                h = np.sum([masked(way[i : i + 50], cat) for i in range(0, len(way), 50)], 0)
            if h.sum() >= COLOUR_MIN_PIXELS:
                scores[k] = self._colour_reader.answer_scores(h, answers, scores.shape[1])

    def _answer_stops(self, runs: list[_Running], feats, hists: dict) -> np.ndarray:
        """Which of an answer-stop row's episodes stop now (:mod:`eqa.rollout.answer_stop`).

        Each is answered as it would be had it stopped here: the row's answerer over the last 5
        frames, colour questions read off the object's pixels with the colour answerer (in
        those frames, else on the way a stop now would leave; ``hists`` keeps each pose's
        masked pixels). The answer is kept per prefix for the rule's history.
        """
        out = np.zeros(len(runs), dtype=bool)
        now = [k for k, e in enumerate(runs) if watching(len(e.poses))]
        if not now:
            return out
        sub = [runs[k] for k in now]
        last = [answer_poses(e.q, e.start, e.poses) for e in sub]
        f = feats([p for fr in last for p in fr]).reshape(len(sub), N_FRAMES, -1)
        qv = self.dataset["vocab"]["questions"]
        tokens = torch.from_numpy(question_tokens([e.q["question"] for e in sub], qv))
        answerer = self.nav_vqa if self.nav_vqa is not None else self.vqa
        with torch.no_grad():
            scores = answerer(tokens, f)[0].numpy()
        if self.colour_answer:
            ways = [[*e.poses, e.poses[-1]][::-1][::WAY_STRIDE] for e in sub]
            self._read_colours(sub, last, scores, ways, hists)
        probs = torch.from_numpy(scores).softmax(-1).numpy()
        for k, e, p in zip(now, sub, probs, strict=True):
            t = len(e.poses)
            e.said[t] = int(p.argmax())
            out[k] = settled(e.said, t, float(p.max()))
        return out

    def _read_relations(self, runs: list[_Running], last: list, scores: np.ndarray) -> None:
        """Weigh the scores of preposition questions by what is marked beside the object.

        :func:`~eqa.rollout.relation.neighbour_counts` of the perception network's depth,
        target mask and argmax over the answer frames, added to the answerer's log-probabilities
        by :func:`~eqa.rollout.relation.fused_scores`; where no frame marks the object they
        count nothing and the scores keep their order.
        """
        own = [
            k
            for k, e in enumerate(runs)
            if e.q["type"] in RELATION_TYPES and e.row not in (PAPER_ANSWERER_ROW, QUESTION_ONLY)
        ]
        if not own:
            return
        net = self.perception("Modular-CNN")
        to_answer = answer_ids(self.dataset["vocab"]["answers"])
        for k in own:
            program = runs[k].q["program"]
            name, relation = question_category(program), question_relation(program)
            if name not in SEMANTIC_ID or relation is None:
                continue
            cat = SEMANTIC_ID[name]
            views = render_poses(self.renderer, last[k], depth=False)
            depth, target, _, labels, _ = net(views, [cat] * len(views))
            counts = neighbour_counts(depth, target, labels, relation, cat)
            scores[k] = fused_scores(scores[k], counts, to_answer)

    def _answer(
        self, runs, agents, feats, house, grid, record: bool, diagnostics: bool = True
    ) -> list[Episode]:
        """Answer from the last 5 frames seen (expert frames before the spawn fill in)."""
        if not runs:
            return []
        ds = self.dataset
        last = [answer_poses(e.q, e.start, e.poses[:-1] if e.stopped else e.poses) for e in runs]
        f = feats([p for fr in last for p in fr]).reshape(len(runs), N_FRAMES, -1)
        qv = ds["vocab"]["questions"]
        tokens = torch.from_numpy(question_tokens([e.q["question"] for e in runs], qv))
        with torch.no_grad():
            logits, att = self.vqa(tokens, f)
            scores, attention = logits.numpy(), att.numpy()
            if self.nav_vqa is not None:
                own = np.array([e.row not in (PAPER_ANSWERER_ROW, QUESTION_ONLY) for e in runs])
                if own.any():
                    sel = torch.from_numpy(np.flatnonzero(own))
                    logits, att = self.nav_vqa(tokens[sel], f[sel])
                    scores[own], attention[own] = logits.numpy(), att.numpy()
            blind = np.array([e.row == QUESTION_ONLY for e in runs])
            if blind.any():
                if self.blind is None:
                    raise ValueError(f"row {QUESTION_ONLY} needs the worker's blind_ckpt")
                sel = torch.from_numpy(np.flatnonzero(blind))
                scores[blind] = self.blind(tokens[sel], f[sel])[0].numpy()
                attention[blind] = 0.0  # it reads no frame
        if self.colour_answer:
            self._read_colours(runs, last, scores)
        if self.relation_answer:
            self._read_relations(runs, last, scores)
        fields, centres = {}, {}
        # The question-only model sees no frame: the object is in view in none of its frames.
        seen = [[] if e.row == QUESTION_ONLY else fr for e, fr in zip(runs, last, strict=True)]
        objects = [e.q["target"].get("object") for e in runs]
        shares = self.object_shares(objects, seen) if diagnostics else [float("nan")] * len(runs)
        out = []
        for k, (e, sc, vis) in enumerate(zip(runs, scores, shares, strict=True)):
            q = e.q
            if q["id"] not in fields:
                fields[q["id"]] = grid.distance_to(question_region(grid, house, q, self.margin))
                if diagnostics:
                    entry = question_region(grid, house, q, GOAL_ENTRY_MARGIN)
                    centres[q["id"]] = grid.distance_to_point(*goal_center(house, q), entry)
            end = e.poses[-1]
            goal = distance_at(centres[q["id"]], grid, end[0], end[1]) if diagnostics else math.nan
            ep = Episode(
                question=q["id"],
                spawn=str(e.spawn),
                row=e.row,
                poses=e.poses,
                actions=e.actions,
                stopped=e.stopped,
                distances=[distance_at(fields[q["id"]], grid, p[0], p[1]) for p in e.poses],
                rooms=[grid.room_at(p[0], p[1]) for p in e.poses],
                target_room=int(q["target"]["room"]),
                goal_distance=goal,
                scores=sc,
                answer=ds["vocab"]["answers"][q["answer"]],
                visible=vis,
                answer_poses=last[k],
                attention=attention[k],
            )
            if record:
                ag = agents[e.row]
                ep.record = {
                    # numpy, not tensors: a tensor crosses a process boundary as a file
                    # descriptor, and thousands of episodes exhaust them.
                    "frames": torch.stack(e.frames).numpy() if e.frames else None,
                    "actions": e.warm_actions + e.actions,
                    "first_prev": e.first_prev,
                    "warmup": e.warmup,
                    "hierarchy": ag.hierarchy(e.slot) if hasattr(ag, "hierarchy") else None,
                    "tokens": encode_question(q["question"], qv),
                    "answer_frames": f[k].numpy().astype(np.float16),
                }
            out.append(ep)
        return out


def _features(feats: FeatureCache, runs: list[_Running], reads: np.ndarray) -> torch.Tensor:
    """Features (len(runs), D) of the runs' current views where ``reads``, zeros elsewhere."""
    got = feats([e.poses[-1] for e, r in zip(runs, reads, strict=True) if r])
    if reads.all():
        return got
    out = got.new_zeros((len(runs), got.shape[1]))
    out[torch.from_numpy(reads)] = got
    return out


def _views(
    renderer: Renderer, runs: list[_Running], semantic: bool = False, depth: bool = True
) -> list:
    """The frames from the runs' current poses (:func:`render_poses`)."""
    return render_poses(renderer, [e.poses[-1] for e in runs], semantic=semantic, depth=depth)


def run_pool(
    run_dir,
    data_dir,
    navigators: dict[str, str],
    kinds: dict[str, str] | None = None,
    workers: int | None = None,
    factory: type = RolloutWorker,
    nav_vqa: bool = False,
) -> WorkerPool:
    """A pool of ``factory`` workers (a :class:`RolloutWorker` or a subclass) for a training run.

    They read ``data_dir`` and answer with the run's ``cnn.pt`` and ``vqa.pt`` (with
    ``nav_vqa``, its ``vqa-nav.pt``); ``navigators`` maps rows to checkpoint files (of the model
    ``kinds[row]`` where given).
    """
    run_dir = Path(run_dir)
    worker: dict[str, Any] = {
        "data_dir": str(data_dir),
        "cnn_ckpt": str(run_dir / "cnn.pt"),
        "vqa_ckpt": str(run_dir / "vqa.pt"),
        "navigators": {r: str(f) for r, f in navigators.items()},
    }
    if kinds is not None:
        worker["kinds"] = kinds
    if nav_vqa:
        worker["nav_vqa_ckpt"] = str(run_dir / "vqa-nav.pt")
    return WorkerPool(workers or default_workers(), factory, **worker)


def job_cost(job: HouseJob) -> int:
    """A job's size for dealing: its episodes times the longest spawn's distance in actions."""
    ks = [int(str(sp).lstrip("T")) for sp in job.spawns]
    return len(job.questions) * len(job.rows) * job.repeats * (max(ks, default=0) + WARMUP)


def deal(pool, method, jobs: list[HouseJob], weights: dict[str, dict]) -> list:
    """``method(bundle)`` for each job alone, in a pool of workers; the results in job order.

    Jobs go out one at a time, the largest (:func:`job_cost`) first, each to the next free
    worker, so that the workers finish together (dealt round-robin, one bundle per worker, one
    worker waited for the other: PPO ran 5% slower, docs/BENCHMARKS.md). Every job carries the
    weights (1.6 MB for LSTM+Q) and its own seed, so the results are the same whatever the
    number of workers (DAgger's aggregate followed it when a worker's jobs went as one bundle).
    """
    order = sorted(range(len(jobs)), key=lambda k: -job_cost(jobs[k]))
    bundles = [{"weights": weights, "jobs": [jobs[k]]} for k in order]
    done: list = [None] * len(jobs)
    for k, res in zip(order, pool.imap(method, bundles), strict=True):
        done[k] = res
    return done


def run_jobs(pool, jobs: list[HouseJob], weights: dict[str, dict]) -> list[Episode]:
    """Run ``jobs`` in a pool of :class:`RolloutWorker` s with the rows' current ``weights``.

    The episodes come in job order, the same whatever the number of workers (:func:`deal`).
    """
    return [e for res in deal(pool, RolloutWorker.run_bundle, jobs, weights) for e in res[0][0]]
