"""The ``eqa`` command: one sub-command per stage of the pipeline."""

from __future__ import annotations

from pathlib import Path

import typer

from eqa.cli import bench, dataset, demo, evaluate, houses, sim, train, web
from eqa.cli.common import choice, out_folder, ray_option, train_presets

app = typer.Typer(
    help="Embodied Question Answering on procedurally generated houses, on a CPU.",
    no_args_is_help=True,
    pretty_exceptions_enable=False,
)


def _version(value: bool) -> None:
    if value:
        import eqa

        typer.echo(f"eqa {eqa.__version__}")
        raise typer.Exit()


@app.callback()
def main(
    version: bool = typer.Option(
        False, "--version", callback=_version, is_eager=True, help="Print the version and exit."
    ),
) -> None:
    """Embodied Question Answering on procedurally generated houses, on a CPU."""


app.add_typer(houses.app, name="houses")
app.add_typer(sim.app, name="sim")
app.add_typer(dataset.app, name="dataset")
app.add_typer(train.app, name="train")
app.add_typer(evaluate.app, name="eval")
app.add_typer(bench.app, name="bench")
app.command(name="demo")(demo.demo)
app.command(name="web")(web.web)


@app.command()
def reproduce(
    preset: str = choice("cpu", "--preset", train_presets, "tiny, cpu or paper."),
    out: Path | None = typer.Option(
        None, "--out", callback=out_folder, help="Results folder (default results/PRESET)."
    ),
    data: Path | None = typer.Option(
        None, "--data", help="Use (or build) the dataset here instead of OUT/data."
    ),
    seed: int = typer.Option(0, "--seed", min=0),
    houses: int | None = typer.Option(None, "--houses", min=3, help="Override the house count."),
    as_json: bool = typer.Option(False, "--json", help="Print the table's JSON on stdout."),
    headline: bool = typer.Option(
        False,
        "--headline",
        help="Then the headline table too (colours read off the object, vqa-nav for the rest; "
        "Modular-CNN, Modular-CNN+AnswerStop and the baselines) in OUT/headline/.",
    ),
    ray: str | None = ray_option(),
) -> None:
    """Every stage from houses to the paper's table, resumable; writes OUT/table.md and .json."""
    from eqa.cli.common import console, emit_json, fail, log, progress_bar, user_errors
    from eqa.cli.evaluate import print_nav_table
    from eqa.reproduce import reproduce as run

    out = out or Path("results") / preset
    try:
        result = run(
            preset, out, data, seed, houses, progress=progress_bar, log=log.print, headline=headline
        )
    except user_errors() as e:
        raise fail(str(e)) from None
    if as_json:
        emit_json(result)
        return
    print_nav_table(result)
    console.print(f"table: {out}/table.md, {out}/table.json; configs: {out}/configs.json")
    if headline:
        console.print(f"headline table: {out}/headline/table.md, {out}/headline/table.json")


if __name__ == "__main__":
    app()
