"""The ``eqa`` command: one sub-command per stage of the pipeline."""

from __future__ import annotations

import typer

from eqa.cli import bench, dataset, demo, evaluate, houses, sim, train

app = typer.Typer(
    help="Embodied Question Answering on procedurally generated houses, on a CPU.",
    no_args_is_help=True,
    pretty_exceptions_enable=False,
)
app.add_typer(houses.app, name="houses")
app.add_typer(sim.app, name="sim")
app.add_typer(dataset.app, name="dataset")
app.add_typer(train.app, name="train")
app.add_typer(evaluate.app, name="eval")
app.add_typer(bench.app, name="bench")
app.command(name="demo")(demo.demo)

if __name__ == "__main__":
    app()
