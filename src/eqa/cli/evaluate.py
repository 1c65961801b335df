"""``eqa eval ...``: the paper's metrics on trained (or shipped) checkpoints."""

from __future__ import annotations

from pathlib import Path

import typer
from rich.console import Console
from rich.table import Table

from eqa.cli.common import (
    NAV_ROWS,
    SPLITS,
    choice,
    console,
    emit_json,
    fail,
    log,
    out_folder,
    progress_bar,
    ray_option,
    user_errors,
)

app = typer.Typer(help="Evaluate models with the paper's metrics.", no_args_is_help=True)


@app.command()
def vqa(
    data: Path = typer.Option(..., "--data", help="Dataset folder (from `eqa dataset build`)."),
    ckpt: list[Path] = typer.Option(
        [],
        "--ckpt",
        help="Run folder(s) with cnn.pt, vqa.pt, blind.pt; repeat for seeds. "
        "Default: the shipped cpu checkpoints.",
    ),
    split: str = choice("test", "--split", (*SPLITS, "all"), "train, val, test or all."),
    as_json: bool = typer.Option(False, "--json", help="Print one JSON object on stdout."),
) -> None:
    """ShortestPath+VQA: answering from the last 5 expert frames, beside the blind model."""
    from eqa.evaluate.vqa import eval_vqa, mean_and_spread

    if split not in ("train", "val", "test", "all"):
        raise fail(f"unknown split {split!r}: use train, val, test or all")
    runs = ckpt or [None]
    try:
        results = [eval_vqa(data, r, split, progress=progress_bar) for r in runs]
    except user_errors() as e:
        raise fail(str(e)) from None
    out = dict(results[0])
    if len(results) > 1:
        out["runs"] = results
        out["seeds"] = {
            k: mean_and_spread([r[k] for r in results]) for k in ("accuracy", "mean_rank", "mrr")
        }
        out["seeds"]["blind_accuracy"] = mean_and_spread([r["blind"]["accuracy"] for r in results])
    if as_json:
        emit_json(out)
        return
    t = Table(title=f"answering on expert frames ({split}, {out['questions']} questions)")
    for col in ("model", "accuracy", "95% CI", "MR", "MRR", *out["by_type"]):
        t.add_column(col, justify="left" if col == "model" else "right")
    for name, r in (("ShortestPath+VQA", out), ("blind (question only)", out["blind"])):
        lo, hi = r["accuracy_ci95"]
        t.add_row(
            name,
            f"{100 * r['accuracy']:.1f}%",
            f"{100 * lo:.1f}-{100 * hi:.1f}",
            f"{r['mean_rank']:.2f}",
            f"{r['mrr']:.3f}",
            *(f"{100 * r['by_type'][k]:.1f}%" for k in out["by_type"]),
        )
    console.print(t)
    if "seeds" in out:
        s = out["seeds"]
        console.print(
            f"over {s['accuracy']['seeds']} seeds: accuracy {100 * s['accuracy']['mean']:.1f} "
            f"+- {100 * s['accuracy']['std']:.1f}%, MR {s['mean_rank']['mean']:.2f} "
            f"+- {s['mean_rank']['std']:.2f}, blind {100 * s['blind_accuracy']['mean']:.1f}%"
        )


@app.command()
def nav(
    data: Path = typer.Option(..., "--data", help="Dataset folder (from `eqa dataset build`)."),
    ckpt: Path | None = typer.Option(
        None,
        "--ckpt",
        help="Run folder with cnn.pt, vqa.pt and nav_*.pt. Default: the shipped cpu checkpoints.",
    ),
    split: str = choice("test", "--split", SPLITS, "train, val or test."),
    max_questions: int | None = typer.Option(
        None, "--max-questions", min=1, help="Only the first N questions (houses in order)."
    ),
    row: list[str] = choice([], "--row", NAV_ROWS, "Only these rows (repeatable)."),
    workers: int | None = typer.Option(None, "--workers", min=1, help="Processes (one per core)."),
    out: Path | None = typer.Option(
        None,
        "--out",
        callback=out_folder,
        help="Also write table.md and table.json here; an interrupted run resumes from the"
        " houses it finished (kept here in .table_episodes/ until the table is written).",
    ),
    nav_answerer: bool = typer.Option(
        False,
        "--nav-answerer",
        help="Answer with CKPT/vqa-nav.pt (`eqa train vqa-nav`) for every row but the expert's"
        " and Question-only's.",
    ),
    colour_answerer: bool = typer.Option(
        False,
        "--colour-answerer",
        help="Answer colour questions from the object's pixels that CKPT/perception.pt masks in"
        " the answer frames (else on the agent's way), where it masks enough, for every row but"
        " the expert's and Question-only's.",
    ),
    relation_answerer: bool = typer.Option(
        False,
        "--relation-answerer",
        help="Weigh the answers to preposition questions by the categories that"
        " CKPT/perception.pt marks beside the object in the answer frames, for every row but"
        " the expert's and Question-only's.",
    ),
    update: bool = typer.Option(
        False,
        "--update",
        help="Run only the --row rows (and Forward-only and Question-only, which every row is"
        " paired against and which must come out as before) and replace their cells in the"
        " table already in --out, keeping the others.",
    ),
    as_json: bool = typer.Option(False, "--json", help="Print one JSON object on stdout."),
    ray: str | None = ray_option(),
) -> None:
    """The paper's table: navigate from T-10 / T-30 / T-50, then answer from the last 5 frames.

    Beside the navigators: Forward-only, Random, Question-only (no move, the question-only
    model, CKPT/blind.pt), ShortestPath+VQA (the expert's path) and HumanNav (DATA/demos.sqlite).
    """
    from contextlib import nullcontext

    from eqa.evaluate.nav import (
        check_same_run,
        eval_nav,
        partner_rows,
        read_table,
        table_answerers,
        update_rows,
        write_results,
    )
    from eqa.fileio import folder_lock
    from eqa.rollout.agents import QUESTION_ONLY

    table = None
    if update and (out is None or not (out / "table.json").is_file() or not row):
        raise fail(
            "--update replaces rows of a table made before: give --out DIR holding its"
            " table.json and the rows to run again with --row"
        )
    try:
        # One writer per folder: a second run (or --update) into it would lose rows.
        with folder_lock(out, "eqa eval nav") if out is not None else nullcontext():
            if update:
                table = read_table(out / "table.json")
            run_rows = [*row, *partner_rows(row, table)] if table is not None else row
            if table is not None:  # a forgotten flag is refused now, not after the run
                answerers = table_answerers(
                    QUESTION_ONLY in run_rows, nav_answerer, colour_answerer, relation_answerer
                )
                check_same_run(table, {"split": split, "answerers": answerers})
            result = eval_nav(
                data, ckpt, split, max_questions, run_rows or None, workers,
                progress=progress_bar, nav_answerer=nav_answerer, resume_dir=out,
                colour_answerer=colour_answerer, relation_answerer=relation_answerer,
            )  # fmt: skip
            if table is not None:
                result = update_rows(table, result, row)
            if out is not None:
                write_results(result, out)
    except user_errors() as e:
        raise fail(str(e)) from None
    if as_json:
        emit_json(result)
        return
    print_nav_table(result)


def print_nav_table(result: dict) -> None:
    """The paper's layout on the console, ours beside the paper's numbers."""
    from eqa.evaluate.nav import PAPER, SPAWNS
    from eqa.evaluate.nav import format_cell as fmt

    cols = (("d_0", "d_0", False), ("d_T", "d_T", False), ("d_delta", "d_Δ", False),
            ("d_min", "d_min", False),
            ("r_T", "%r_T", True), ("r_e", "%r_e", True), ("stop", "%stop", True),
            ("visible", "%vis", True), ("mean_rank", "MR", False),
            ("accuracy", "acc", True))  # fmt: skip
    t = Table(
        title=f"navigation + answering ({result['split']}, {result['questions']} questions; "
        "T-10 / T-30 / T-50; paper's numbers dim)"
    )
    t.add_column("row")
    for _, name, _ in cols:
        t.add_column(name, justify="right")

    for row, cells in result["rows"].items():
        t.add_row(row, *(" / ".join(fmt(cells[s][k] if s in cells else None, p) for s in SPAWNS)
                         for k, _, p in cols))  # fmt: skip
        if row in PAPER:
            t.add_row(
                "[dim]paper[/dim]",
                *(f"[dim]{' / '.join(fmt(v, p) for v in PAPER[row].get(k, (None,) * 3))}[/dim]"
                  for k, _, p in cols),
            )  # fmt: skip
    wide = Console(width=max(console.width, 200))
    wide.print(t)
    for note in result.get("notes", []):
        console.print(note)
    tp = result["throughput"]
    log.print(
        f"{result['seconds']:.0f} s: {tp['episodes_per_s']:.1f} episodes/s, "
        f"{tp['steps_per_s']:.0f} steps/s"
    )
