"""Running navigation episodes with live rendering, many at once, house by house.

An episode is (question, spawn, navigator). The agent starts ``k`` actions before the end of the
question's expert path (T-k), first warms up on the (at most) 5 expert steps before the spawn
(teacher-forced), then acts for at most ``max_actions`` actions or until it stops. Every step
renders the frame each agent that looks sees, encodes all of them in one batch with the frozen
CNN (features are cached per house by pose: navigators often see the same views), and moves the
agents with the simulator's own motion model and collisions. At the end the VQA model answers
from the last 5 frames (expert frames before the spawn fill in when the agent saw fewer).

The work is split by house over worker processes (:mod:`eqa.parallel`); each worker holds a
renderer, the encoder, the answerer and the navigators.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import torch

from eqa.data.format import house_path, load_dataset
from eqa.evaluate.agents import (
    ForwardAgent,
    RandomAgent,
    ReplayAgent,
    load_navigator,
    make_agent,
)
from eqa.house.grid import OccupancyGrid, object_region
from eqa.house.mesh import house_mesh
from eqa.house.model import load_house
from eqa.models.nav import N_FRAMES, START, STOP
from eqa.params import AGENT
from eqa.questions.vocab import encode_question
from eqa.sim.agent import N_HEADINGS, Collider, Pose, step_pose
from eqa.sim.env import QUESTION_LENGTH, TARGET_MARGIN

HOUSE_CACHE = 64  # houses a worker keeps loaded (about 6 MB each)
WARMUP = 5  # expert steps before the spawn that recurrent agents are teacher-forced on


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
    scores: np.ndarray | None = None  # answer scores
    answer: int = -1
    record: dict[str, Any] = field(default_factory=dict)  # RL: features and decisions


def distance_at(field: np.ndarray, grid: OccupancyGrid, x: float, y: float) -> float:
    """Geodesic distance at a continuous position: its cell, or the nearest finite neighbour.

    The collider (exact disc) admits positions whose grid cell centre is blocked; those take the
    smallest distance of the cells around them.
    """
    j, i = grid.world_to_cell(x, y)
    d = field[i, j]
    if np.isfinite(d):
        return float(d)
    for r in (1, 2):
        win = field[max(0, i - r) : i + r + 1, max(0, j - r) : j + r + 1]
        fin = win[np.isfinite(win)]
        if fin.size:
            return float(fin.min())
    return float("inf")


def target_region(grid: OccupancyGrid, house, q: dict) -> np.ndarray:
    """The question's target region: near its object (in its room), else its whole room."""
    t = q["target"]
    if t.get("object") is not None:
        region = object_region(grid, house, t["object"], TARGET_MARGIN)
        if region.any():
            return region
    return grid.free & (grid.room_id == t["room"])


# -- worker state -------------------------------------------------------------------------------

_W: dict[str, Any] = {}


def init_worker(data_dir, cnn_ckpt, vqa_ckpt, navigators: dict[str, str]) -> None:
    """Load the dataset, encoder, answerer, renderer and navigators (by row name) once."""
    from eqa.evaluate.vqa import load_answerer
    from eqa.models.cnn import inference_encoder
    from eqa.sim.render import Renderer
    from eqa.train.vqa import load_encoder

    dataset = load_dataset(data_dir, check_houses=False)
    enc, ck = load_encoder(cnn_ckpt)
    size = ck["config"]["size"]
    from eqa.models.cnn import Encoder

    vqa, _ = load_answerer(vqa_ckpt, dataset, Encoder.feature_dim(size))
    _W.clear()
    _W.update(
        data_dir=data_dir,
        dataset=dataset,
        encoder=inference_encoder(enc),
        size=size,
        vqa=vqa,
        renderer=Renderer(size),
        models={row: load_navigator(p, dataset)[0] for row, p in navigators.items()},
    )


class FeatureCache:
    """Features of rendered views of one house, keyed by pose (rounded to 0.1 mm)."""

    def __init__(self, renderer, encoder):
        """Render with ``renderer`` (its house loaded), encode with ``encoder``."""
        self.r, self.enc, self.cache = renderer, encoder, {}
        self.rendered = 0

    def __call__(self, poses: list) -> torch.Tensor:
        """Features (len(poses), D) of the views from ``poses`` ([x, y, heading])."""
        from eqa.models.cnn import encode_rgb

        keys = [(round(p[0], 4), round(p[1], 4), int(p[2]) % N_HEADINGS) for p in poses]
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


def _house(hid: str):
    """House, grid, collider and mesh of ``hid``, kept for the worker's most recent houses."""
    cache = _W.setdefault("houses", {})
    if hid not in cache:
        if len(cache) >= HOUSE_CACHE:
            cache.pop(next(iter(cache)))
        house = load_house(house_path(_W["data_dir"], _W["dataset"], hid))
        cache[hid] = (house, OccupancyGrid(house), Collider(house), house_mesh(house))
    return cache[hid]


def run_bundle(bundle: dict) -> list[tuple[list[Episode], dict]]:
    """Several house jobs sharing ``bundle["weights"]`` (sent once per worker, not per house)."""
    for row, state in bundle.get("weights", {}).items():
        _W["models"][row].load_state_dict(state)
    return [run_house(j) for j in bundle["jobs"]]


def make_row_agent(row: str, seed: int, sample: bool):
    """The agent of an evaluation row (a loaded navigator or a baseline)."""
    if row == "Forward-only":
        return ForwardAgent()
    if row == "Random":
        return RandomAgent()
    if row in ("ShortestPath+VQA", "HumanNav"):
        return ReplayAgent()
    return make_agent(_W["models"][row], seed=seed, sample=sample)


def run_house(job: dict) -> tuple[list[Episode], dict]:
    """Run every (question, spawn, row) episode of one house; returns episodes and counters.

    ``job``: ``house``, ``questions`` (ids), ``spawns`` (names like "T10" or integers k),
    ``rows``, optional ``seed``, ``sample`` (draw actions), ``record`` (keep features and
    decisions for RL), ``max_actions``, ``replays`` ({(question, spawn, row): actions}, for
    HumanNav).
    """
    ds = _W["dataset"]
    hid = job["house"]
    house, grid, collider, mesh = _house(hid)
    _W["renderer"].load(mesh)
    feats = FeatureCache(_W["renderer"], _W["encoder"])
    by_id = {q["id"]: q for q in ds["questions"][hid]}
    qv = ds["vocab"]["questions"]
    max_actions = job.get("max_actions", AGENT.max_actions)
    seed = job.get("seed", 0)
    fields_ = {}
    eps: list[dict] = []
    for qid in job["questions"]:
        q = by_id[qid]
        fields_[qid] = grid.distance_to(target_region(grid, house, q))
        n = len(q["expert"]["actions"])
        for sp in job["spawns"]:
            k = int(str(sp).lstrip("T"))
            s = max(0, n - k)
            for row in job["rows"]:
                eps.append({"q": q, "spawn": sp, "row": row, "s": s})
    # Warm-up length and the action before it, fixed before any agent starts.
    for e in eps:
        looks = e["row"] in _W["models"]
        e["warmup"] = min(WARMUP, e["s"]) if looks else 0
        k = e["s"] - e["warmup"] - 1
        e["first_prev"] = e["q"]["expert"]["actions"][k] if k >= 0 else START
    # One agent per row, over that row's episodes.
    agents, members = {}, {}
    for row in job["rows"]:
        members[row] = [e for e in eps if e["row"] == row]
        ag = make_row_agent(row, seed, job.get("sample", False))
        tokens = torch.tensor([encode_question(e["q"]["question"], qv, QUESTION_LENGTH)
                               for e in members[row]])  # fmt: skip
        first = [e["first_prev"] for e in members[row]]
        if isinstance(ag, RandomAgent):
            ag.start(
                tokens, first, [[seed, hash_id(e["q"]["id"], e["spawn"])] for e in members[row]]
            )
        elif isinstance(ag, ReplayAgent):
            plans = []
            for e in members[row]:
                if row == "HumanNav":
                    plans.append(job["replays"].get((e["q"]["id"], e["spawn"], row), []))
                else:
                    plans.append(e["q"]["expert"]["actions"][e["s"] :])
            ag.start(tokens, first, actions=plans)
        else:
            ag.start(tokens, first)
        agents[row] = ag
        for i, e in enumerate(members[row]):
            e["i"] = i
            e["agent"] = ag
    record = job.get("record", False)
    for e in eps:
        x, y, h = e["q"]["expert"]["poses"][e["s"]]
        e["pose"] = Pose(x, y, int(h))
        e["poses"] = [[x, y, int(h)]]
        e["actions"], e["stopped"], e["done"] = [], False, False
        e["frames"] = []  # features seen (RL records)
    # Warm-up: teacher-force looking agents on the expert steps before the spawn.
    for w in range(WARMUP, 0, -1):
        for row, ag in agents.items():
            if not ag.needs_features:
                continue
            sub = [e for e in members[row] if e["s"] - w >= 0]
            if not sub:
                continue
            poses = [e["q"]["expert"]["poses"][e["s"] - w] for e in sub]
            f = feats(poses)
            acts = [e["q"]["expert"]["actions"][e["s"] - w] for e in sub]
            ag.step(np.array([e["i"] for e in sub]), f, forced=np.array(acts))
            if record:
                for e, fe, a in zip(sub, f, acts, strict=True):
                    e["frames"].append(fe)
                    e.setdefault("warm_actions", []).append(a)
    # Lockstep: every still-running episode takes one action per iteration.
    for _ in range(max_actions):
        active = [e for e in eps if not e["done"]]
        if not active:
            break
        for row, ag in agents.items():
            sub = [e for e in active if e["row"] == row]
            if not sub:
                continue
            f = feats([e["poses"][-1] for e in sub]) if ag.needs_features else None
            acts = ag.step(np.array([e["i"] for e in sub]), f)
            for k, (e, a) in enumerate(zip(sub, acts, strict=True)):
                a = int(a)
                if record and f is not None:
                    e["frames"].append(f[k])
                e["actions"].append(a)
                e["pose"], _ = step_pose(e["pose"], a, collider)
                e["poses"].append([e["pose"].x, e["pose"].y, e["pose"].heading])
                if a == STOP:
                    e["stopped"] = e["done"] = True
                elif len(e["actions"]) >= max_actions:
                    e["done"] = True
    # Answer from the last 5 frames seen (expert frames before the spawn fill in).
    last = []
    for e in eps:
        seen = e["poses"][:-1] if e["stopped"] else e["poses"]
        before = e["q"]["expert"]["poses"][max(0, e["s"] - N_FRAMES) : e["s"]]
        frames = (before + seen)[-N_FRAMES:]
        last.append([frames[0]] * (N_FRAMES - len(frames)) + frames)
    out = []
    if eps:
        f = feats([p for fr in last for p in fr]).reshape(len(eps), N_FRAMES, -1)
        tokens = torch.tensor([encode_question(e["q"]["question"], qv, QUESTION_LENGTH)
                               for e in eps])  # fmt: skip
        with torch.no_grad():
            scores = _W["vqa"](tokens, f)[0].numpy()
        for e, sc in zip(eps, scores, strict=True):
            q = e["q"]
            dist = fields_[q["id"]]
            ep = Episode(
                question=q["id"],
                spawn=str(e["spawn"]),
                row=e["row"],
                poses=e["poses"],
                actions=e["actions"],
                stopped=e["stopped"],
                distances=[distance_at(dist, grid, p[0], p[1]) for p in e["poses"]],
                rooms=[grid.room_at(p[0], p[1]) for p in e["poses"]],
                target_room=int(q["target"]["room"]),
                scores=sc,
                answer=ds["vocab"]["answers"][q["answer"]],
            )
            if record:
                ag = e["agent"]
                ep.record = {
                    "frames": torch.stack(e["frames"]) if e["frames"] else None,
                    "actions": e.get("warm_actions", []) + e["actions"],
                    "first_prev": e["first_prev"],
                    "warmup": e["warmup"],
                    "hierarchy": ag.hierarchy(e["i"]) if hasattr(ag, "hierarchy") else None,
                    "tokens": encode_question(q["question"], qv, QUESTION_LENGTH),
                }
            out.append(ep)
    return out, {"rendered": feats.rendered, "steps": sum(len(e["actions"]) for e in eps)}


def hash_id(qid: str, spawn) -> int:
    """A stable integer for (question, spawn), to seed per-episode randomness."""
    import zlib

    return zlib.crc32(f"{qid}|{spawn}".encode())
