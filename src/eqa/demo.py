"""``eqa demo``: the main job on an embedded default, no arguments, no downloads.

Four steps, each returning what it made (the CLI prints it):

1. :func:`make_houses`: a few procedural houses, their maps and GLB meshes;
2. :func:`random_walk`: a forward-biased random walk through the first house, from the agent's
   own camera (a GIF, the last view, the map with the path);
3. :func:`answer_questions`: a tiny EQA dataset on houses of another seed (never seen in
   training), answered by the shipped VQA and question-only models from the expert's frames;
4. :func:`navigate`: the shipped navigators on the same houses, from T-10 / T-30 / T-50, and a
   few episode animations.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from eqa.data.build import build_dataset
from eqa.data.cache import question_features
from eqa.data.config import load_config
from eqa.data.format import house_path, load_dataset, question_table
from eqa.env import EmbodiedQAEnv
from eqa.evaluate.animate import episode_animation, save_animation
from eqa.evaluate.nav import eval_nav
from eqa.fileio import atomic_path
from eqa.house.generate import house_filename, write_houses
from eqa.house.gltf import export_glb
from eqa.house.model import House, load_house
from eqa.house.stats import house_stats
from eqa.house.topdown import save_map
from eqa.models.checkpoint import SHIPPED, load_answerer
from eqa.models.vqa import predict_answers
from eqa.progress import silent
from eqa.sim.views import save_triple


def make_houses(out: Path, n: int = 4, seed: int = 0, progress=None) -> dict[str, Any]:
    """``n`` houses of ``seed`` in ``out/houses``, with a map and a GLB of each in ``out``."""
    folder = out / "houses"
    with (progress or silent)("generating houses", n) as advance:
        write_houses(seed, n, folder, workers=1, progress=advance)
    houses = [load_house(folder / house_filename(seed, i)) for i in range(n)]
    for h in houses:
        save_map(h, out / f"{h.id}_map.png")
        export_glb(h, out / f"{h.id}.glb")
    return {
        "folder": folder,
        "houses": houses,
        "summary": [
            {"id": h.id, "rooms": [r.type for r in h.rooms], "objects": len(h.objects)}
            for h in houses
        ],
        "stats": house_stats(houses),
    }


def random_walk(out: Path, house: House, steps: int = 60, seed: int = 0, progress=None) -> dict:
    """A forward-biased random walk in ``house``; writes walk.gif / .mp4, view.png, walk_map.png."""
    import imageio.v3 as iio

    env = EmbodiedQAEnv(houses=[house], size=224, sensors=("rgb", "depth", "semantic"))
    try:
        obs, info = env.reset(seed=seed)
        rng = np.random.default_rng(seed)
        frames = [obs["rgb"]]
        with (progress or silent)("random walk", steps) as advance:
            for _ in range(steps):
                action = int(rng.choice(3, p=[0.6, 0.2, 0.2]))
                obs, _, terminated, truncated, info = env.step(action)
                frames.append(obs["rgb"])
                advance()
                if terminated or truncated:
                    break
        save_triple(
            env.last_frame,
            out / "view.png",
            f"{info['house']} after the walk, in the {info['room']}",
        )
        save_animation(frames, out / "walk.gif", frame_ms=100)
        with atomic_path(out / "walk_map.png") as tmp:
            iio.imwrite(tmp, env.topdown(), extension=".png")
    finally:
        env.close()
    return {
        "actions": len(frames) - 1,
        "room": info["room"],
        "distance": info["distance"],
        "target": house.objects[info["target_object"]].category,
    }


def answer_questions(out: Path, seed: int = 1, shown: int = 8, progress=None) -> dict | None:
    """Build a tiny dataset on unseen houses in ``out/data``; answer it with the shipped models.

    None when the package has no shipped checkpoints.
    """
    if not (SHIPPED / "vqa.pt").exists():
        return None
    data = out / "data"
    build_dataset(load_config("tiny", seed=seed), data, workers=2, progress=progress)
    d = load_dataset(data)
    feats, ids, _ = question_features(data, d, SHIPPED / "cnn.pt", progress)
    t = question_table(d, ids)
    answers = {v: k for k, v in d["vocab"]["answers"].items()}
    scores = {}
    for name in ("vqa", "blind"):
        model, _ = load_answerer(SHIPPED / f"{name}.pt", d, feats.shape[-1], kind=name)
        scores[name] = predict_answers(model, t["tokens"], feats)
    truth = t["answers"]
    rows = [
        {
            "question": t["questions"][i],
            "answer": answers[int(truth[i])],
            "vqa": answers[int(scores["vqa"][i].argmax())],
            "blind": answers[int(scores["blind"][i].argmax())],
        }
        for i in range(min(shown, len(ids)))
    ]
    accuracy = {k: float((v.argmax(1) == truth).mean()) for k, v in scores.items()}
    return {"data": data, "questions": len(ids), "rows": rows, "accuracy": accuracy}


def navigate(out: Path, data: Path, animations: int = 3, progress=None) -> dict | None:
    """The shipped navigators on ``data``'s test split, and GIFs of a few PACMAN episodes.

    None when the package has no shipped navigators.
    """
    if not (SHIPPED / "nav_pacman.pt").exists():
        return None
    res = eval_nav(data, None, "test", progress=progress, keep_episodes=True)
    d = load_dataset(data)
    by_id = {q["id"]: q for qs in d["questions"].values() for q in qs}
    names = sorted(d["vocab"]["answers"], key=d["vocab"]["answers"].get)
    row = "PACMAN-RL+Q" if "PACMAN-RL+Q" in res["rows"] else "PACMAN+Q"
    chosen = [e for e in res.pop("episodes") if e.row == row and e.spawn == "T30"][:animations]
    written = []
    for k, e in enumerate(chosen):
        q = by_id[e.question]
        house = load_house(house_path(data, d, q["house"]))
        target = q["target"].get("object")
        xy = house.objects[target].position[:2] if target is not None else e.poses[-1][:2]
        path = out / f"episode_{k}.gif"
        episode_animation(house, e, q["question"], names, tuple(xy), path)
        written.append(path)
    return {"table": res, "animated_row": row, "animations": written}
