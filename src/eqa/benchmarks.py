"""Benchmarks behind ``eqa bench ...``; each returns one JSON-ready dict with the machine."""

from __future__ import annotations

import json
import os
import platform
import subprocess
import sys
import tempfile
import time
from typing import Any

import numpy as np


def machine() -> dict[str, Any]:
    """What the numbers were measured on."""
    cpu = platform.processor() or platform.machine()
    try:
        with open("/proc/cpuinfo") as f:
            for line in f:
                if line.startswith("model name"):
                    cpu = line.split(":", 1)[1].strip()
                    break
    except OSError:
        pass
    return {"cpu": cpu, "cores": os.cpu_count(), "python": platform.python_version()}


def bench_houses(n: int = 767, seed: int = 0, workers: int = 2) -> dict[str, Any]:
    """Generate ``n`` houses to JSON files with ``workers`` processes; time it end to end."""
    from eqa.house.generate import generate_house, write_houses
    from eqa.house.grid import OccupancyGrid

    with tempfile.TemporaryDirectory() as tmp:
        t0 = time.perf_counter()
        write_houses(seed, n, tmp, workers=workers, force=True)
        total = time.perf_counter() - t0
        size = sum(f.stat().st_size for f in os.scandir(tmp))
    k = min(n, 50)
    t0 = time.perf_counter()
    houses = [generate_house(seed, i) for i in range(k)]
    gen_ms = (time.perf_counter() - t0) / k * 1e3
    t0 = time.perf_counter()
    for h in houses:
        OccupancyGrid(h)
    grid_ms = (time.perf_counter() - t0) / k * 1e3
    return {
        "houses": n,
        "workers": workers,
        "seconds": round(total, 2),
        "houses_per_second": round(n / total, 1),
        "single_process_ms_per_house": round(gen_ms, 1),
        "occupancy_grid_ms_per_house": round(grid_ms, 1),
        "json_kb_per_house": round(size / n / 1024, 1),
        "target_seconds": 60,
        "machine": machine(),
    }


# ---------------------------------------------------------------------------------------------
# Simulator

MINIWORLD_SCENES = ("MiniWorld-ThreeRooms-v0", "MiniWorld-FourRooms-v0", "MiniWorld-Maze-v0")

_MINIWORLD_SCRIPT = """
import json, sys, time
import pyglet
pyglet.options["headless"] = True
import gymnasium as gym
import miniworld  # noqa: F401  (registers the MiniWorld envs)
sizes, scenes, frames = json.loads(sys.argv[1])
out = {}
for size in sizes:
    out[str(size)] = {}
    for name in scenes:
        env = gym.make(name, obs_width=size, obs_height=size)
        env.reset(seed=0)
        u = env.unwrapped
        for _ in range(10):
            u.render_obs()
        t = time.perf_counter()
        for _ in range(frames):
            u.render_obs()
        render_fps = frames / (time.perf_counter() - t)
        t = time.perf_counter()
        for _ in range(frames):
            _, _, term, trunc, _ = env.step(env.action_space.sample())
            if term or trunc:
                env.reset()
        step_fps = frames / (time.perf_counter() - t)
        out[str(size)][name] = {"render_fps": render_fps, "step_fps": step_fps}
        env.close()
print(json.dumps(out))
"""

_RSS_SCRIPT = """
import json, sys
from eqa.house.generate import generate_house
from eqa.house.grid import OccupancyGrid
from eqa.house.mesh import house_mesh
from eqa.sim.agent import Collider
from eqa.sim.render import Renderer

def rss_mb():
    with open("/proc/self/status") as f:
        for line in f:
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) / 1024

n = int(sys.argv[1])
r = Renderer(224)
r.load(house_mesh(generate_house(99, 0)))
r.render(1.0, 1.0, 0.0)
base = rss_mb()
keep = []
for i in range(n):
    h = generate_house(0, i)
    g = OccupancyGrid(h)
    g.graph  # the geodesic graph, as used by every episode with a target
    m = house_mesh(h)
    rr = Renderer(224, ctx=r.ctx)
    rr.load(m)
    rr.render(1.0, 1.0, 0.0)
    keep.append((h, g, Collider(h), m, rr))
print(json.dumps({"per_house_mb": (rss_mb() - base) / n, "base_mb": base}))
"""


def _free_poses(house, n: int, rng) -> list[tuple[float, float, float]]:
    from eqa.house.grid import OccupancyGrid

    g = OccupancyGrid(house)
    cells = np.argwhere(g.free)
    picks = cells[rng.integers(len(cells), size=n)]
    return [(*g.cell_to_world(int(i), int(j)), float(rng.uniform(0, 2 * np.pi))) for i, j in picks]


def bench_sim(
    sizes: tuple[int, ...] = (128, 224),
    n_houses: int = 5,
    frames: int = 200,
    seed: int = 0,
    miniworld: bool = True,
) -> dict[str, Any]:
    """Frames per second of RGB + depth + semantic rendering, beside MiniWorld's, and memory."""
    from eqa.env import EmbodiedQAEnv
    from eqa.house.generate import generate_house
    from eqa.house.mesh import house_mesh
    from eqa.sim.render import Renderer

    rng = np.random.default_rng(seed)
    houses = [generate_house(seed, i) for i in range(n_houses)]
    poses = [_free_poses(h, frames, rng) for h in houses]
    meshes = [house_mesh(h) for h in houses]
    result: dict[str, Any] = {"sizes": {}, "houses": n_houses, "frames_per_house": frames}
    for size in sizes:
        with Renderer(size) as r:
            elapsed = 0.0
            for m, ps in zip(meshes, poses, strict=True):
                r.load(m)
                r.render(*ps[0])
                t = time.perf_counter()
                for p in ps:
                    r.render(*p)
                elapsed += time.perf_counter() - t
        env = EmbodiedQAEnv(houses=houses, size=size, sensors=("rgb", "depth", "semantic"))
        env.reset(seed=seed)
        actions = rng.integers(0, 3, size=frames * n_houses)
        t = time.perf_counter()
        for a in actions:
            _, _, term, trunc, _ = env.step(int(a))
            if term or trunc:
                env.reset()
        env_fps = len(actions) / (time.perf_counter() - t)
        env.close()
        result["sizes"][str(size)] = {
            "eqa_fps": round(n_houses * frames / elapsed, 1),
            "eqa_env_step_fps": round(env_fps, 1),
        }
    if miniworld:
        # MiniWorld gets the better of Mesa's default threading and inline rasterisation.
        args = json.dumps([list(sizes), MINIWORLD_SCENES, frames])
        runs = [_run_json(_MINIWORLD_SCRIPT, args, {"LP_NUM_THREADS": t}) for t in (None, "0")]
        runs = [r for r in runs if r is not None]
        mw = None
        if runs:
            mw = {
                size: {
                    scene: {k: max(r[size][scene][k] for r in runs) for k in runs[0][size][scene]}
                    for scene in runs[0][size]
                }
                for size in runs[0]
            }
        for size in sizes:
            entry = result["sizes"][str(size)]
            if mw is None:
                entry.update(miniworld_fps=None, ratio=None)
                continue
            scenes = mw[str(size)]
            fps = float(np.mean([s["render_fps"] for s in scenes.values()]))
            entry["miniworld_fps"] = round(fps, 1)
            entry["miniworld_step_fps"] = round(
                float(np.mean([s["step_fps"] for s in scenes.values()])), 1
            )
            entry["miniworld_scenes"] = {
                k: {kk: round(vv, 1) for kk, vv in v.items()} for k, v in scenes.items()
            }
            entry["ratio"] = round(entry["eqa_fps"] / fps, 2)
        if mw is None:
            result["miniworld_note"] = "miniworld is not installed: pip install -e '.[bench]'"
    rss = _run_json(_RSS_SCRIPT, "10")
    result["house_rss_mb"] = None if rss is None else round(rss["per_house_mb"], 2)
    result["sensors"] = ["rgb", "depth", "semantic"]
    result["machine"] = machine()
    return result


def _run_json(script: str, arg: str, env: dict[str, str | None] | None = None) -> dict | None:
    """Run ``script`` in a fresh interpreter (clean GL state and memory); parse its JSON."""
    environ = dict(os.environ)
    for k, v in (env or {}).items():
        if v is None:
            environ.pop(k, None)
        else:
            environ[k] = v
    proc = subprocess.run(
        [sys.executable, "-c", script, arg],
        capture_output=True,
        text=True,
        timeout=900,
        env=environ,
    )
    if proc.returncode != 0:
        return None
    return json.loads(proc.stdout.strip().splitlines()[-1])


def bench_rl(
    data, iterations: int = 3, workers: int | None = None, preset: str = "cpu"
) -> dict[str, Any]:
    """PPO's environment steps per second (rollouts and updates), and where the time goes.

    Runs ``eqa train ppo`` (``preset``'s iteration size, ``iterations`` iterations; the figures
    in docs/BENCHMARKS.md are the cpu preset's; tiny runs far fewer episodes an iteration, for
    a quick check, and its speed is not comparable) in a temporary run folder
    from the shipped CNN, VQA and LSTM+Q-DAgger on the train questions of ``data``, then times
    the parts of one rollout step alone: rendering a 160 px RGB frame and encoding it with the
    CNN (one core each), the share of steps that need a new frame, the LSTM step.
    """
    import shutil
    from pathlib import Path

    import torch

    from eqa.models.checkpoint import SHIPPED, load_encoder
    from eqa.models.cnn import encode_rgb, inference_encoder
    from eqa.sim.render import Renderer
    from eqa.train.common import make_config
    from eqa.train.ppo import PPOConfig, train_ppo

    with tempfile.TemporaryDirectory() as tmp:
        run = Path(tmp)
        for f in ("cnn.pt", "vqa.pt", "nav_lstm-q-dagger.pt"):
            shutil.copy(SHIPPED / f, run / f)
        cfg = make_config(PPOConfig, preset, "ppo", iterations=iterations)
        m = train_ppo(cfg, data, run, workers=workers)
        log = (run / "tb_ppo" / "log.txt").read_text().splitlines()
    speeds = [float(x.split("\t")[2]) for x in log if "\tspeed/steps_per_second\t" in x]
    shares = [float(x.split("\t")[2]) for x in log if "\tspeed/rollout_share\t" in x]
    threads = torch.get_num_threads()
    torch.set_num_threads(1)  # one core's cost; the caller's thread count is given back
    try:
        enc, ck = load_encoder(SHIPPED / "cnn.pt")
        size = ck["config"]["size"]
        fast = inference_encoder(enc)
        frames = torch.randint(0, 256, (64, size, size, 3), dtype=torch.uint8)
        encode_rgb(fast, frames[:8])
        t = time.perf_counter()
        encode_rgb(fast, frames)
        cnn_ms = (time.perf_counter() - t) / len(frames) * 1000
    finally:
        torch.set_num_threads(threads)
    from eqa.house.generate import generate_house
    from eqa.house.mesh import house_mesh

    rng = np.random.default_rng(0)
    house = generate_house(0, 0)
    poses = _free_poses(house, 200, rng)
    with Renderer(size) as r:
        r.load(house_mesh(house))
        r.render(*poses[0], depth=False, semantic=False)
        t = time.perf_counter()
        for p in poses:
            r.render(*p, depth=False, semantic=False)
        render_ms = (time.perf_counter() - t) / len(poses) * 1000
    return {
        "preset": preset,
        "iterations": m["iterations"],
        "steps": m["rollout_steps"],
        "steps_per_second": m["steps_per_second"],
        "steps_per_second_by_iteration": [round(s, 1) for s in speeds],
        "rollout_share": round(float(np.mean(shares)), 3),
        "workers": workers or os.cpu_count(),
        "one_core": {
            "render_rgb_ms": round(render_ms, 2),
            "cnn_ms_per_frame": round(cnn_ms, 2),
            "image_size": size,
        },  # fmt: skip
        "machine": machine(),
    }


def bench_scaling(
    houses: int = 60, data=None, questions: int = 60, workers: int = 2
) -> dict[str, Any]:
    """Wall time of each parallel stage on the pool in effect (local processes, or Ray).

    In a temporary folder: ``houses`` eqa-10k houses generated, the dataset of those houses
    built (questions, then the expert stage), the path-end features of its train and val
    questions encoded with the shipped CNN; then ``eval nav`` of Forward-only and LSTM+Q with
    the shipped checkpoints on the first ``questions`` test questions of ``data`` (the dataset
    the checkpoints were trained on). Run once plainly and once with ``--ray`` to compare.
    """
    from eqa.data.build import build_dataset
    from eqa.data.config import load_config
    from eqa.data.format import load_dataset
    from eqa.data.pathfeats import path_features
    from eqa.evaluate.nav import eval_nav
    from eqa.house.generate import write_houses
    from eqa.models.checkpoint import SHIPPED
    from eqa.parallel import _ray_address

    stages: dict[str, dict[str, float]] = {}

    def timed(name: str, items: int, unit: str, fn) -> Any:
        t0 = time.perf_counter()
        out = fn()
        s = time.perf_counter() - t0
        stages[name] = {"seconds": round(s, 2), unit: items, f"{unit}_per_second": items / s}
        return out

    cfg = load_config("eqa-10k", 0, houses)
    with tempfile.TemporaryDirectory() as tmp:
        timed("houses generate", houses, "houses",
              lambda: write_houses(0, houses, f"{tmp}/h", workers=workers))  # fmt: skip
        timed("dataset build", houses, "houses",
              lambda: build_dataset(cfg, f"{tmp}/d", workers=workers))  # fmt: skip
        d = load_dataset(f"{tmp}/d", check_houses=False)
        n = sum(len(d["questions"].get(h, [])) for s in ("train", "val") for h in d["splits"][s])
        timed("path-feature cache", n, "questions",
              lambda: path_features(f"{tmp}/d", SHIPPED / "cnn.pt"))  # fmt: skip
    if data is not None:
        r = timed("eval nav", questions, "questions",
                  lambda: eval_nav(data, None, "test", questions, ["Forward-only", "LSTM+Q"],
                                   workers))  # fmt: skip
        stages["eval nav"]["agent_steps_per_second"] = r["throughput"]["steps_per_s"]
    return {
        "machine": machine(),
        "backend": f"ray {_ray_address}" if _ray_address else f"{workers} local processes",
        "stages": stages,
    }
