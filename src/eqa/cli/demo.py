"""``eqa demo``: the main job on an embedded default, no arguments, no downloads."""

from __future__ import annotations

from pathlib import Path

import typer

from eqa.cli.common import console, progress_bar


def demo(
    out: Path = typer.Option(Path("demo_out"), "--out", help="Folder for everything it writes."),
) -> None:
    """Generate a few houses, draw their maps and meshes, and walk an agent through one."""
    import imageio.v3 as iio
    import numpy as np

    from eqa.house.generate import house_filename, write_houses
    from eqa.house.mesh import export_glb
    from eqa.house.model import load_house
    from eqa.house.stats import house_stats
    from eqa.house.topdown import save_map
    from eqa.sim.env import EmbodiedQAEnv
    from eqa.sim.views import save_triple

    n, seed = 4, 0
    folder = out / "houses"
    with progress_bar("generating houses", n) as advance:
        write_houses(seed, n, folder, workers=1, progress=advance)
    houses = [load_house(folder / house_filename(seed, i)) for i in range(n)]
    for h in houses:
        save_map(h, out / f"{h.id}_map.png")
        export_glb(h, out / f"{h.id}.glb")
        rooms = ", ".join(r.type for r in h.rooms)
        console.print(f"[bold]{h.id}[/]: {len(h.rooms)} rooms ({rooms}), {len(h.objects)} objects")
    s = house_stats(houses)
    console.print(
        f"{s['houses']} houses, {len(s['object_categories'])} object categories, "
        f"disconnected {s['disconnected']}, overlapping objects {s['overlapping_objects']}"
    )

    # The simulator: a random walk (forward-biased) in the first house, from its own eyes.
    env = EmbodiedQAEnv(houses=houses[:1], size=224)
    obs, info = env.reset(seed=seed)
    rng = np.random.default_rng(seed)
    frames = [obs["rgb"]]
    with progress_bar("random walk", 60) as advance:
        for _ in range(60):
            action = int(rng.choice(3, p=[0.6, 0.2, 0.2]))
            obs, _, terminated, truncated, info = env.step(action)
            frames.append(obs["rgb"])
            advance()
            if terminated or truncated:
                break
    save_triple(
        env.last_frame, out / "view.png", f"{info['house']} after the walk, in the {info['room']}"
    )
    iio.imwrite(out / "walk.gif", np.stack(frames), duration=100, loop=0)
    iio.imwrite(out / "walk_map.png", env.topdown())
    env.close()
    target = houses[0].objects[info["target_object"]].category
    console.print(
        f"walked {len(frames) - 1} actions, ending in the {info['room']}, "
        f"{info['distance']:.2f} m (geodesic) from the target, a {target}"
    )
    console.print(
        f"maps: {out}/*_map.png   meshes: {out}/*.glb   egocentric view: {out}/view.png   "
        f"walk: {out}/walk.gif, {out}/walk_map.png   houses: {folder}/"
    )
    _answer_questions(out, seed + 1)


def _answer_questions(out: Path, seed: int) -> None:
    """Build a tiny dataset on unseen houses and answer it with the shipped checkpoints."""
    from rich.table import Table

    from eqa.data.build import build_dataset
    from eqa.data.config import load_config
    from eqa.data.format import load_dataset
    from eqa.evaluate.vqa import SHIPPED, load_answerer
    from eqa.train.vqa import features_for, predict, question_table

    if not (SHIPPED / "vqa.pt").exists():
        console.print(f"no shipped checkpoints in {SHIPPED}: skipping question answering")
        return
    data = out / "data"
    console.print(f"a tiny EQA dataset on houses of seed {seed} (never seen in training)")
    build_dataset(load_config("tiny", seed=seed), data, workers=2, progress=progress_bar)
    d = load_dataset(data)
    feats, ids, _ = features_for(data, d, SHIPPED / "cnn.pt", progress_bar)
    t = question_table(d, ids)
    answers = {v: k for k, v in d["vocab"]["answers"].items()}
    scores = {}
    for name in ("vqa", "blind"):
        model, _ = load_answerer(SHIPPED / f"{name}.pt", d, feats.shape[-1])
        scores[name] = predict(model, t["tokens"], feats)
    truth = t["answers"].numpy()
    table = Table(title="questions on unseen houses, answered from the last 5 expert frames")
    for col in ("question", "answer", "VQA says", "blind says"):
        table.add_column(col)
    for i in range(min(8, len(ids))):
        table.add_row(
            t["questions"][i],
            answers[int(truth[i])],
            answers[int(scores["vqa"][i].argmax())],
            answers[int(scores["blind"][i].argmax())],
        )
    console.print(table)
    acc = {k: float((v.argmax(1) == truth).mean()) for k, v in scores.items()}
    console.print(
        f"{len(ids)} questions: VQA {100 * acc['vqa']:.0f}% correct, question-only (blind) "
        f"{100 * acc['blind']:.0f}%; answer a dataset with `eqa eval vqa --data {data}`"
    )
    _navigate(out, data)


def _navigate(out: Path, data: Path, episodes: int = 3) -> None:
    """Run the shipped navigators on the unseen houses; a small table and a few animations."""
    from rich.console import Console
    from rich.table import Table

    from eqa.data.format import house_path, load_dataset
    from eqa.evaluate.animate import episode_animation
    from eqa.evaluate.nav import SPAWNS, eval_nav
    from eqa.evaluate.vqa import SHIPPED
    from eqa.house.model import load_house

    if not (SHIPPED / "nav_pacman.pt").exists():
        console.print(f"no shipped navigators in {SHIPPED}: skipping navigation")
        return
    console.print("the shipped navigators on the same unseen houses (test split)")
    res = eval_nav(data, None, "test", progress=progress_bar, keep_episodes=True)
    t = Table(title=f"navigation + answering, {res['questions']} questions, T-10 / T-30 / T-50")
    for col in ("row", "d_T (m)", "d_Δ (m)", "%stop", "MR", "accuracy"):
        t.add_column(col, justify="left" if col == "row" else "right")
    for row, cells in res["rows"].items():
        t.add_row(
            row,
            *(
                " / ".join(fmt(cells[s][k]) for s in SPAWNS)
                for k, fmt in (
                    ("d_T", "{:.2f}".format),
                    ("d_delta", "{:+.2f}".format),
                    ("stop", lambda v: f"{100 * v:.0f}%"),
                    ("mean_rank", "{:.2f}".format),
                    ("accuracy", lambda v: f"{100 * v:.0f}%"),
                )
            ),
        )
    Console(stderr=True, width=max(console.width, 160)).print(t)
    d = load_dataset(data)
    by_id = {q["id"]: q for qs in d["questions"].values() for q in qs}
    names = sorted(d["vocab"]["answers"], key=d["vocab"]["answers"].get)
    row = "PACMAN-RL+Q" if "PACMAN-RL+Q" in res["rows"] else "PACMAN+Q"
    chosen = [e for e in res["episodes"] if e.row == row and e.spawn == "T30"][:episodes]
    written = []
    for k, e in enumerate(chosen):
        q = by_id[e.question]
        house = load_house(house_path(data, d, q["house"]))
        target = q["target"].get("object")
        xy = house.objects[target].position[:2] if target is not None else e.poses[-1][:2]
        path = out / f"episode_{k}.gif"
        episode_animation(house, e, q["question"], names, tuple(xy), path)
        written.append(str(path))
    console.print(f"animations ({row}, T-30): {', '.join(written)}")
