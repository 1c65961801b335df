"""``eqa dataset ...``: build EQA datasets and look at them."""

from __future__ import annotations

import os
from pathlib import Path

import typer
from rich.table import Table

from eqa.cli.common import (
    SPLITS,
    choice,
    console,
    dataset_presets,
    emit_json,
    fail,
    finite,
    log,
    out_file,
    out_folder,
    progress_bar,
    ray_option,
    user_errors,
)

app = typer.Typer(
    help="EQA datasets: questions, entropy filter, expert paths.", no_args_is_help=True
)


@app.command()
def build(
    out: Path = typer.Option(
        ..., "--out", callback=out_folder, help="Folder for houses/, work/ and dataset.json."
    ),
    preset: str = choice(
        "eqa-v1", "--preset", dataset_presets, "tiny, eqa-v1, eqa-full or eqa-10k."
    ),
    seed: int = typer.Option(
        0, "--seed", min=0, help="Seed of houses, questions and expert sources."
    ),
    houses: int | None = typer.Option(
        None, "--houses", min=3, help="Override the preset's house count (splits in proportion)."
    ),
    target_margin: float | None = typer.Option(
        None,
        "--target-margin",
        callback=finite,
        help="Target region around the object, metres (preset's).",
    ),
    workers: int = typer.Option(min(2, os.cpu_count() or 1), "--workers", min=1),
    ray: str | None = ray_option(),
) -> None:
    """Build (or resume) a dataset; a rerun reuses every finished stage."""
    from eqa.data.build import build_dataset
    from eqa.data.config import load_config

    try:
        cfg = load_config(preset, seed, houses, target_margin)
    except ValueError as e:
        raise fail(str(e)) from None
    log.print(
        f"building {cfg.preset}: {cfg.houses} houses {cfg.splits}, types {cfg.types}, seed {seed}"
    )
    try:
        s = build_dataset(cfg, out, workers=workers, progress=progress_bar)
    except user_errors() as e:
        raise fail(str(e)) from None
    if s["houses_regenerated"]:
        log.print(
            f"{s['houses_regenerated']} house files differed from what seed {seed} gives "
            "(edited?): regenerated from the seed"
        )
    console.print(
        f"{s['questions']} questions ({', '.join(f'{k} {v}' for k, v in s['by_type'].items())}) "
        f"written to {out}/dataset.json; see `eqa dataset stats {out}`"
    )


@app.command()
def stats(
    folder: Path = typer.Argument(..., help="A dataset folder (holding dataset.json)."),
    as_json: bool = typer.Option(False, "--json", help="Print one JSON object on stdout."),
) -> None:
    """The paper's Figure 2 table, a type breakdown, filters and the blind prior."""
    from eqa.data.format import DatasetFormatError, load_dataset
    from eqa.data.stats import dataset_stats

    try:
        d = load_dataset(folder)
    except DatasetFormatError as e:
        raise fail(str(e)) from None
    s = dataset_stats(d)
    if as_json:
        emit_json(s)
        return
    t = Table(title=f"EQA dataset {folder} ({s['config']['preset']}, seed {s['config']['seed']})")
    for col in ("split", "houses", "unique questions", "total questions"):
        t.add_column(col, justify="left" if col == "split" else "right")
    for split, v in s["splits"].items():
        t.add_row(split, str(v["houses"]), str(v["unique_questions"]), str(v["questions"]))
    console.print(t)
    t = Table(title="question types")
    t.add_column("type")
    for split in s["splits"]:
        t.add_column(split, justify="right")
    t.add_column("blind prior (test)", justify="right")
    for qtype in s["by_type"]:
        row = [str(s["splits"][sp]["by_type"].get(qtype, 0)) for sp in s["splits"]]
        prior = s["blind_prior_by_type"].get(qtype)
        t.add_row(qtype, *row, "-" if prior is None else f"{100 * prior:.1f}%")
    console.print(t)
    console.print(
        f"{s['questions']} questions about {s['objects']} object categories and {s['rooms']} room "
        f"types; {s['answers']} answers; blind prior accuracy on test "
        f"{100 * s['blind_prior_accuracy']:.1f}%; expert paths {s['expert_actions']} actions"
    )
    console.print("removed by filters: " + ", ".join(f"{k} {v}" for k, v in s["filters"].items()))


@app.command()
def show(
    folder: Path = typer.Argument(..., help="A dataset folder (holding dataset.json)."),
    out: Path = typer.Option(
        Path("questions.png"), "--out", callback=out_file, help="PNG to write."
    ),
    n: int = typer.Option(
        3, "--n", min=1, max=12, help="How many questions (one of each type first)."
    ),
    split: str = choice("test", "--split", SPLITS, "train, val or test."),
    qid: list[str] = typer.Option([], "--id", help="Question ids to show (repeatable)."),
) -> None:
    """Draw questions: the view at the end of the expert path, and the path on the map."""
    from eqa.data.format import DatasetFormatError, load_dataset
    from eqa.data.views import save_examples

    try:
        d = load_dataset(folder)
    except DatasetFormatError as e:
        raise fail(str(e)) from None
    if split not in d["splits"]:
        raise fail(f"unknown split {split!r}: use train, val or test")
    try:
        chosen = save_examples(folder, d, out, n=n, split=split, ids=qid)
    except ValueError as e:
        raise fail(str(e)) from None
    console.print(f"{len(chosen)} questions ({', '.join(chosen)}) drawn to {out}")


@app.command()
def export(
    folder: Path = typer.Argument(..., help="A dataset folder (holding dataset.json)."),
    fmt: str = typer.Option(
        ..., "--format", help="habitat: habitat-lab's EQA episodes and the scenes as GLB."
    ),
    out: Path = typer.Option(..., "--out", callback=out_folder, help="Folder to write."),
    as_json: bool = typer.Option(False, "--json", help="Print one JSON object on stdout."),
) -> None:
    """Export a dataset for another framework (habitat-lab); see docs/FORMATS.md."""
    from eqa.data.export import FORMATS, export_habitat

    if fmt not in FORMATS:
        raise fail(f"unknown format {fmt!r}: use {', '.join(FORMATS)}")
    try:
        r = export_habitat(folder, out, progress=progress_bar)
    except user_errors() as e:
        raise fail(str(e)) from None
    if as_json:
        emit_json(r)
        return
    counts = ", ".join(f"{s} {n}" for s, n in r["episodes"].items())
    console.print(
        f"{r['scenes']} scenes and episodes ({counts}) written to {out}: "
        f"habitat data_path {out}/episodes/{{split}}.json.gz, scenes_dir {out}/scene_datasets"
    )
