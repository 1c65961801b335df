"""``eqa eval ...``: the paper's metrics on trained (or shipped) checkpoints."""

from __future__ import annotations

from pathlib import Path

import typer
from rich.table import Table

from eqa.cli.common import console, emit_json, fail, progress_bar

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
    split: str = typer.Option("test", "--split", help="train, val, test or all."),
    as_json: bool = typer.Option(False, "--json", help="Print one JSON object on stdout."),
) -> None:
    """ShortestPath+VQA: answering from the last 5 expert frames, beside the blind model."""
    from eqa.data.format import DatasetFormatError
    from eqa.evaluate.vqa import eval_vqa, mean_and_spread

    if split not in ("train", "val", "test", "all"):
        raise fail(f"unknown split {split!r}: use train, val, test or all")
    runs = ckpt or [None]
    try:
        results = [eval_vqa(data, r, split, progress=progress_bar) for r in runs]
    except (ValueError, FileNotFoundError, DatasetFormatError) as e:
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
