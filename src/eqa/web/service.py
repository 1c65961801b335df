"""What the web app does, without HTTP: hand out episodes, move the agent, record, replay.

:class:`DriveService` is the tele-operation: it hands a person an episode (a question and one of
its T-10 / T-30 / T-50 spawns), renders the egocentric frame with the project's renderer at the
agents' resolution and camera, moves the agent with the simulator's motion model and
collisions, and commits every action to ``DATA/demos.sqlite`` before acknowledging it
(:mod:`eqa.data.demos`). State lives in the database only, so a restarted server (even after
``kill -9``) continues every unfinished episode where its last acknowledged action left it.

:class:`WatchService` replays an episode of any row (a navigator, a baseline, the expert, a
recorded person) with the evaluation's runner, and returns its frames, map, answer distribution
and the VQA's attention over the last 5 frames.

All OpenGL work runs on one thread of its own (an EGL context is current in one thread at a
time); HTTP handlers call in from a pool of threads.
"""

from __future__ import annotations

import base64
import hashlib
import hmac
import io
import math
import secrets
import threading
import zlib
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path
from typing import Any

import numpy as np
from PIL import Image, ImageDraw

from eqa.data.demos import SPAWNS, connect, now, read_demonstrations
from eqa.data.format import house_path, load_dataset, target_margin
from eqa.evaluate.nav import HUMAN_DB, LEARNED, nav_kind, resolve_checkpoints
from eqa.house.grid import OccupancyGrid
from eqa.house.mesh import house_mesh
from eqa.house.model import House, load_house
from eqa.models.checkpoint import SHIPPED, load_encoder
from eqa.params import AGENT
from eqa.rollout.episodes import HouseJob, RolloutWorker, distance_at, question_region, spawn_index
from eqa.rollout.modular import MODULAR_ROWS, PERCEPTION_CKPT
from eqa.sim.agent import N_HEADINGS, STOP, Collider, Pose, step_pose
from eqa.sim.render import Renderer
from eqa.sim.views import topdown_frame

ACTIONS = {"forward": 0, "left": 1, "right": 2, "stop": 3}
ACTION_NAMES = {v: k for k, v in ACTIONS.items()}
MAP_PX = 420


class EpisodeError(Exception):
    """A request the service refuses; ``status`` is the HTTP status it maps to."""

    def __init__(self, status: int, message: str):
        """``status``: 401, 403, 404, 409 or 422."""
        super().__init__(message)
        self.status = status


def png_data_url(img: np.ndarray) -> str:
    """An RGB array as a ``data:image/png;base64`` URL."""
    buf = io.BytesIO()
    Image.fromarray(img).save(buf, format="PNG", compress_level=3)
    return "data:image/png;base64," + base64.b64encode(buf.getvalue()).decode()


def token_hash(token: str) -> str:
    """What the database keeps of an episode's bearer token."""
    return hashlib.sha256(token.encode()).hexdigest()


class _Houses:
    """Houses, grids, colliders and meshes of one dataset, loaded on first use."""

    def __init__(self, data_dir: Path, dataset):
        self.data_dir, self.dataset = data_dir, dataset
        self.cache: dict[str, tuple[House, OccupancyGrid, Collider]] = {}
        self.lock = threading.Lock()

    def get(self, hid: str) -> tuple[House, OccupancyGrid, Collider]:
        with self.lock:
            if hid not in self.cache:
                house = load_house(house_path(self.data_dir, self.dataset, hid))
                self.cache[hid] = (house, OccupancyGrid(house), Collider(house))
            return self.cache[hid]


def map_with_paths(
    house: House, paths: list[tuple[list, tuple[int, int, int]]], target=None
) -> np.ndarray:
    """The top-down map with several paths ([(x, y), ...], RGB colour) drawn over it."""
    img = topdown_frame(house, None, None, target, MAP_PX)
    bx0, by0, bx1, by1 = house.bounds
    h, w = img.shape[:2]
    sx, sy = w / (bx1 - bx0 + 1), h / (by1 - by0 + 1)
    pil = Image.fromarray(img)
    draw = ImageDraw.Draw(pil)
    for points, colour in paths:
        px = [((x - bx0 + 0.5) * sx, h - (y - by0 + 0.5) * sy) for x, y in points]
        if len(px) > 1:
            draw.line(px, fill=colour, width=3, joint="curve")
        if px:
            x, y = px[-1]
            draw.ellipse((x - 4, y - 4, x + 4, y + 4), fill=colour)
    return np.asarray(pil)


def map_transform(house: House, img: np.ndarray) -> dict[str, float]:
    """World metres to map pixels, for a page: px = (x - x0) sx, py = height - (y - y0) sy."""
    bx0, by0, bx1, by1 = house.bounds
    h, w = img.shape[:2]
    return {"x0": bx0 - 0.5, "y0": by0 - 0.5, "sx": w / (bx1 - bx0 + 1),
            "sy": h / (by1 - by0 + 1), "width": w, "height": h}  # fmt: skip


class DriveService:
    """Tele-operation episodes recorded in ``DATA/demos.sqlite`` (see the module docstring)."""

    def __init__(self, data_dir, ckpt_dir=None, test_mode: bool = False):
        """Serve ``data_dir``'s questions at the resolution of ``ckpt_dir``'s CNN.

        ``test_mode``: flag every episode as recorded by a test (never counted by eval).
        """
        self.data_dir = Path(data_dir)
        self.ckpt_dir = Path(ckpt_dir) if ckpt_dir is not None else SHIPPED
        self.dataset = load_dataset(self.data_dir)
        self.size = int(load_encoder(self.ckpt_dir / "cnn.pt")[1]["config"]["size"])
        self.test_mode = test_mode
        self.houses = _Houses(self.data_dir, self.dataset)
        self.questions = {q["id"]: q for qs in self.dataset["questions"].values() for q in qs}
        self.split_of = {h: s for s, hs in self.dataset["splits"].items() for h in hs}
        by_type: dict[str, set[str]] = {}
        for q in self.questions.values():
            by_type.setdefault(q["type"], set()).add(q["answer"])
        self.answers_by_type = {t: sorted(a) for t, a in by_type.items()}
        self.margin = target_margin(self.dataset)
        self.db_path = self.data_dir / HUMAN_DB
        self.db = connect(self.db_path)
        self.db_lock = threading.Lock()  # one writer at a time on the shared connection
        self.episode_locks: dict[str, threading.Lock] = {}
        self.gl = ThreadPoolExecutor(1, thread_name_prefix="eqa-gl")
        self.renderer: Renderer | None = None
        self.mesh_of: str | None = None

    def close(self) -> None:
        """Release the renderer and the database."""

        def release():
            if self.renderer is not None:
                self.renderer.release()

        self.gl.submit(release).result()
        self.gl.shutdown()
        self.db.close()

    # -- rendering (on the GL thread) ------------------------------------------------------------

    def _render(self, hid: str, x: float, y: float, heading: int) -> np.ndarray:
        def draw():
            if self.renderer is None:
                self.renderer = Renderer(self.size)
            if self.mesh_of != hid:
                self.renderer.load(house_mesh(self.houses.get(hid)[0]))
                self.mesh_of = hid
            yaw = heading * 2 * math.pi / N_HEADINGS
            return self.renderer.render(x, y, yaw, depth=False, semantic=False).rgb

        return self.gl.submit(draw).result()

    def frame(self, hid: str, pose: list) -> str:
        """The egocentric RGB frame at ``pose`` [x, y, heading], as a PNG data URL."""
        return png_data_url(self._render(hid, pose[0], pose[1], int(pose[2])))

    # -- episodes --------------------------------------------------------------------------------

    def tasks(self, split: str) -> list[tuple[str, str]]:
        """Every (question, spawn) of ``split`` whose path has that spawn."""
        if split not in self.dataset["splits"]:
            raise EpisodeError(
                422, f"no split {split!r}; choose one of {', '.join(self.dataset['splits'])}"
            )
        out = []
        for hid in sorted(self.dataset["splits"][split]):
            for q in self.dataset["questions"].get(hid, []):
                out += [(q["id"], sp) for sp in SPAWNS if spawn_index(q, sp) is not None]
        return out

    def _assign(self, operator: str, split: str) -> tuple[str, str]:
        """The least-covered (question, spawn) this operator has not had; ties by a fixed hash."""
        tasks = self.tasks(split)
        counts = dict.fromkeys(tasks, 0)
        for q, sp, n in self.db.execute(
            "SELECT question, spawn, COUNT(*) FROM episodes WHERE split = ? AND test = ? "
            "GROUP BY question, spawn",
            (split, int(self.test_mode)),
        ):
            if (q, sp) in counts:
                counts[(q, sp)] = n
        had = set(
            self.db.execute(
                "SELECT question, spawn FROM episodes WHERE operator = ?", (operator,)
            ).fetchall()
        )
        free = [t for t in tasks if t not in had]
        if not free:
            raise EpisodeError(
                409, f"operator {operator!r} has driven every episode of the {split} split"
            )
        return min(free, key=lambda t: (counts[t], zlib.crc32(f"{t[0]}|{t[1]}".encode())))

    def start(self, operator: str, split: str, client: str = "") -> dict[str, Any]:
        """A new episode for ``operator``: id, token (shown once), question, spawn, frame."""
        with self.db_lock:
            qid, spawn = self._assign(operator, split)
            episode = secrets.token_hex(8)
            token = secrets.token_urlsafe(24)
            self.db.execute(
                "INSERT INTO episodes (id, token_sha256, operator, question, spawn, split, "
                "started, client, test) VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?)",
                (episode, token_hash(token), operator, qid, spawn, split, now(), client[:300],
                 int(self.test_mode)),
            )  # fmt: skip
        return {"episode_id": episode, "token": token, **self.state(episode, token)}

    def _episode(self, episode: str, token: str | None) -> dict[str, Any]:
        row = self.db.execute(
            "SELECT token_sha256, operator, question, spawn, ended, answer FROM episodes "
            "WHERE id = ?",
            (episode,),
        ).fetchone()
        if token is None:
            raise EpisodeError(401, "missing bearer token (Authorization: Bearer <token>)")
        if row is None:
            raise EpisodeError(404, f"no episode {episode!r}")
        if not hmac.compare_digest(row[0], token_hash(token)):
            raise EpisodeError(403, "this token does not belong to this episode")
        keys = ("operator", "question", "spawn", "ended", "answer")
        return {"id": episode, **dict(zip(keys, row[1:], strict=True))}

    def _pose(self, ep: dict) -> tuple[list, int]:
        """The agent's pose now (after the last acknowledged action) and the actions taken."""
        last = self.db.execute(
            "SELECT step, x, y, heading FROM actions WHERE episode = ? ORDER BY step DESC LIMIT 1",
            (ep["id"],),
        ).fetchone()
        if last is None:
            q = self.questions[ep["question"]]
            x, y, h = q["expert"]["poses"][spawn_index(q, ep["spawn"])]
            return [x, y, int(h)], 0
        return [last[1], last[2], int(last[3])], int(last[0]) + 1

    def state(self, episode: str, token: str | None) -> dict[str, Any]:
        """Where an episode stands (to continue it after a reload): question, frame, counts."""
        ep = self._episode(episode, token)
        q = self.questions[ep["question"]]
        pose, steps = self._pose(ep)
        out = {
            "episode_id": episode,
            "operator": ep["operator"],
            "question": q["question"],
            "question_id": q["id"],
            "spawn": ep["spawn"],
            "actions_left": AGENT.max_actions - steps,
            "done": ep["ended"] is not None,
            "answers": self.answers_by_type[q["type"]],
            "frame": self.frame(q["house"], pose),
        }
        if ep["answer"] is not None:
            out["result"] = self.result(ep)
        return out

    def act(self, episode: str, token: str | None, action: str) -> dict[str, Any]:
        """Take ``action``; it is committed before this returns. 409 once the episode is done."""
        if action not in ACTIONS:
            raise EpisodeError(422, f"action must be one of {', '.join(ACTIONS)}")
        lock = self.episode_locks.setdefault(episode, threading.Lock())
        with lock:
            ep = self._episode(episode, token)
            if ep["ended"] is not None:
                raise EpisodeError(409, "this episode is finished; answer it or start another")
            q = self.questions[ep["question"]]
            pose, steps = self._pose(ep)
            collider = self.houses.get(q["house"])[2]
            a = ACTIONS[action]
            nxt, hit = step_pose(Pose(pose[0], pose[1], int(pose[2])), a, collider)
            done = a == STOP or steps + 1 >= AGENT.max_actions
            t = now()
            with self.db_lock:
                self.db.execute("BEGIN IMMEDIATE")
                try:
                    self.db.execute(
                        "INSERT INTO actions (episode, step, action, x, y, heading, collision, t) "
                        "VALUES (?, ?, ?, ?, ?, ?, ?, ?)",
                        (episode, steps, a, nxt.x, nxt.y, nxt.heading, int(hit), t),
                    )
                    if done:
                        self.db.execute("UPDATE episodes SET ended = ? WHERE id = ?", (t, episode))
                    self.db.execute("COMMIT")
                except BaseException:
                    self.db.execute("ROLLBACK")
                    raise
        return {
            "frame": self.frame(q["house"], [nxt.x, nxt.y, nxt.heading]),
            "actions_left": AGENT.max_actions - steps - 1,
            "collision": bool(hit),
            "done": done,
        }

    def answer(self, episode: str, token: str | None, answer: str) -> dict[str, Any]:
        """Record the person's answer (once, after the episode ended); returns the result."""
        lock = self.episode_locks.setdefault(episode, threading.Lock())
        with lock:
            ep = self._episode(episode, token)
            q = self.questions[ep["question"]]
            if ep["ended"] is None:
                raise EpisodeError(409, "stop (or use up the actions) before answering")
            if ep["answer"] is not None:
                raise EpisodeError(409, "this episode is answered already")
            if answer not in self.answers_by_type[q["type"]]:
                raise EpisodeError(422, "answer must be one of the episode's answer list")
            with self.db_lock:
                self.db.execute(
                    "UPDATE episodes SET answer = ?, answered = ? WHERE id = ? AND answer IS NULL",
                    (answer, now(), episode),
                )
            ep["answer"] = answer
        return self.result(ep)

    def result(self, ep: dict) -> dict[str, Any]:
        """After answering: right or wrong, distance to the target, the map with both paths."""
        q = self.questions[ep["question"]]
        house, grid, _ = self.houses.get(q["house"])
        start = spawn_index(q, ep["spawn"])
        x, y, h = q["expert"]["poses"][start]
        path = [(x, y)] + [
            (r[0], r[1])
            for r in self.db.execute(
                "SELECT x, y FROM actions WHERE episode = ? ORDER BY step", (ep["id"],)
            )
        ]
        expert = [(p[0], p[1]) for p in q["expert"]["poses"][start:]]
        field = grid.distance_to(question_region(grid, house, q, self.margin))
        d_t = distance_at(field, grid, *path[-1])
        obj = q["target"].get("object")
        target = tuple(house.objects[obj].position[:2]) if obj is not None else None
        img = map_with_paths(house, [(expert, (31, 119, 180)), (path, (214, 39, 40))], target)
        return {
            "answer": ep["answer"],
            "truth": q["answer"],
            "correct": ep["answer"] == q["answer"],
            "d_T": round(float(d_t), 3) if math.isfinite(d_t) else None,
            "actions": len(path) - 1,
            "expert_actions": len(q["expert"]["actions"]) - start,
            "map": png_data_url(img),
        }


class WatchService:
    """Replays of any row's episode for the viewer (see the module docstring)."""

    def __init__(self, drive: DriveService):
        """Share the drive service's dataset, houses, database and GL thread."""
        self.drive = drive
        self.navs = resolve_checkpoints(drive.ckpt_dir)
        self.worker: RolloutWorker | None = None
        self.cache: dict[tuple, dict] = {}

    def rows(self) -> list[str]:
        """The rows a viewer can pick: the navigators, the modular ones, the baselines, HumanNav."""
        perception = (self.drive.ckpt_dir / PERCEPTION_CKPT).exists()
        modular = [r for r in MODULAR_ROWS if r != "Modular-CNN" or perception]
        return [*self.navs, *modular, "Forward-only", "Random", "ShortestPath+VQA", "HumanNav"]

    def human_episodes(self, qid: str) -> list[dict[str, Any]]:
        """The finished recorded episodes of ``qid`` (any operator; test ones included)."""
        rows = self.drive.db.execute(
            "SELECT id, operator, spawn, test FROM episodes WHERE question = ? AND ended IS NOT "
            "NULL ORDER BY started",
            (qid,),
        ).fetchall()
        return [{"episode": r[0], "operator": r[1], "spawn": r[2], "test": bool(r[3])}
                for r in rows]  # fmt: skip

    def _run(self, job: HouseJob):
        def run():
            if self.worker is None:
                self.worker = RolloutWorker(
                    self.drive.data_dir, self.drive.ckpt_dir / "cnn.pt",
                    self.drive.ckpt_dir / "vqa.pt", {r: str(p) for r, p in self.navs.items()},
                    {r: nav_kind(r) for r in self.navs if r in LEARNED},
                )  # fmt: skip
            eps, _ = self.worker.run_house(job)
            return eps

        return self.drive.gl.submit(run).result()

    def watch(self, qid: str, spawn: str, row: str, episode: str | None = None) -> dict[str, Any]:
        """One episode of ``row`` for question ``qid`` from ``spawn``, step by step."""
        d = self.drive
        if qid not in d.questions:
            raise EpisodeError(404, f"no question {qid!r} in this dataset")
        if spawn not in SPAWNS:
            raise EpisodeError(422, f"spawn must be one of {', '.join(SPAWNS)}")
        if row not in self.rows():
            raise EpisodeError(422, f"row must be one of {', '.join(self.rows())}")
        q = d.questions[qid]
        if spawn_index(q, spawn) is None:
            raise EpisodeError(404, f"question {qid} has no {spawn} spawn (its path is shorter)")
        key = (qid, spawn, row, episode)
        if key in self.cache:
            return self.cache[key]
        replays = {}
        operator = None
        if row == "HumanNav":
            # Any finished episode of this question and spawn; by default the first that is
            # not a test's (the viewer lists test episodes too, marked).
            demos = [
                x for x in read_demonstrations(d.db_path, include_tests=True)
                if x.question == qid and x.spawn == spawn
            ]  # fmt: skip
            demo = next(
                (x for x in demos if (x.episode == episode if episode else not x.test)), None
            )
            if demo is None:
                raise EpisodeError(404, "no such finished human episode for this question")
            episode, operator = demo.episode, demo.operator
            replays[(qid, spawn, "HumanNav")] = demo.actions
        job = HouseJob(q["house"], [qid], [spawn], [row], replays=replays)
        (e,) = self._run(job)
        house = d.houses.get(q["house"])[0]
        obj = q["target"].get("object")
        target = tuple(house.objects[obj].position[:2]) if obj is not None else None
        base = topdown_frame(house, None, None, target, MAP_PX)
        names = sorted(d.dataset["vocab"]["answers"], key=d.dataset["vocab"]["answers"].get)
        p = np.exp(e.scores - e.scores.max())
        p /= p.sum()
        top = np.argsort(-p)[:5]
        out = {
            "question": q["question"],
            "question_id": qid,
            "spawn": spawn,
            "row": row,
            "episode": episode,
            "operator": operator,
            "truth": q["answer"],
            "actions": [ACTION_NAMES[a] for a in e.actions],
            "poses": e.poses,
            "frames": [d.frame(q["house"], p_) for p_ in e.poses],
            "stopped": e.stopped,
            "d_T": round(float(e.distances[-1]), 3) if math.isfinite(e.distances[-1]) else None,
            "answer_distribution": [{"answer": names[i], "p": round(float(p[i]), 4)} for i in top],
            "attention": [round(float(a), 4) for a in e.attention] if e.attention is not None
            else None,
            "attention_frames": [d.frame(q["house"], p_) for p_ in e.answer_poses],
            "map": png_data_url(base),
            "map_transform": map_transform(house, base),
        }  # fmt: skip
        if len(self.cache) > 64:
            self.cache.pop(next(iter(self.cache)))
        self.cache[key] = out
        return out
