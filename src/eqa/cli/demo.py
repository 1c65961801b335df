"""``eqa demo``: the main job on an embedded default, no arguments, no downloads."""

from __future__ import annotations

from pathlib import Path

import typer
from rich.console import Console
from rich.table import Table

from eqa.cli.common import console, out_folder, progress_bar


def demo(
    out: Path = typer.Option(
        Path("demo_out"), "--out", callback=out_folder, help="Folder for everything it writes."
    ),
) -> None:
    """Generate a few houses, draw their maps and meshes, and walk an agent through one."""
    from eqa.demo import answer_questions, make_houses, navigate, random_walk

    seed = 0
    made = make_houses(out, 4, seed, progress_bar)
    for h in made["summary"]:
        rooms = ", ".join(h["rooms"])
        console.print(
            f"[bold]{h['id']}[/]: {len(h['rooms'])} rooms ({rooms}), {h['objects']} objects"
        )
    s = made["stats"]
    console.print(
        f"{s['houses']} houses, {len(s['object_categories'])} object categories, "
        f"disconnected {s['disconnected']}, overlapping objects {s['overlapping_objects']}"
    )
    walk = random_walk(out, made["houses"][0], 60, seed, progress_bar)
    console.print(
        f"walked {walk['actions']} actions, ending in the {walk['room']}, "
        f"{walk['distance']:.2f} m (geodesic) from the target, a {walk['target']}"
    )
    console.print(
        f"maps: {out}/*_map.png   meshes: {out}/*.glb   egocentric view: {out}/view.png   "
        f"walk: {out}/walk.gif (.mp4), {out}/walk_map.png   houses: {made['folder']}/"
    )
    console.print(f"a tiny EQA dataset on houses of seed {seed + 1} (never seen in training)")
    qa = answer_questions(out, seed + 1, progress=progress_bar)
    if qa is None:
        console.print("no shipped checkpoints: skipping question answering")
        return
    table = Table(title="questions on unseen houses, answered from the last 5 expert frames")
    for col in ("question", "answer", "VQA says", "blind says"):
        table.add_column(col)
    for r in qa["rows"]:
        table.add_row(r["question"], r["answer"], r["vqa"], r["blind"])
    console.print(table)
    acc = qa["accuracy"]
    console.print(
        f"{qa['questions']} questions: VQA {100 * acc['vqa']:.0f}% correct, question-only (blind) "
        f"{100 * acc['blind']:.0f}%; answer a dataset with `eqa eval vqa --data {qa['data']}`"
    )
    console.print("the shipped navigators on the same unseen houses (test split)")
    nav = navigate(out, qa["data"], progress=progress_bar)
    if nav is None:
        console.print("no shipped navigators: skipping navigation")
        return
    print_short_table(nav["table"])
    paths = ", ".join(str(p) for p in nav["animations"])
    console.print(f"animations ({nav['animated_row']}, T-30): {paths}")


def print_short_table(res: dict) -> None:
    """d_T, d_Δ, %stop, MR and accuracy per row at T-10 / T-30 / T-50."""
    from eqa.evaluate.nav import SPAWNS

    t = Table(title=f"navigation + answering, {res['questions']} questions, T-10 / T-30 / T-50")
    for col in ("row", "d_T (m)", "d_Δ (m)", "%stop", "MR", "accuracy"):
        t.add_column(col, justify="left" if col == "row" else "right")
    cols = (
        ("d_T", "{:.2f}".format),
        ("d_delta", "{:+.2f}".format),
        ("stop", lambda v: f"{100 * v:.0f}%"),
        ("mean_rank", "{:.2f}".format),
        ("accuracy", lambda v: f"{100 * v:.0f}%"),
    )
    for row, cells in res["rows"].items():
        t.add_row(
            row,
            *(
                " / ".join(fmt(cells[s][k]) if s in cells else "-" for s in SPAWNS)
                for k, fmt in cols
            ),
        )
    Console(width=max(console.width, 160)).print(t)
