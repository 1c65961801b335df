"""``eqa bench ...``: the benchmarks recorded in docs/BENCHMARKS.md."""

from __future__ import annotations

import os

import typer

from eqa.cli.common import console, emit_json

app = typer.Typer(help="Benchmarks (results go to docs/BENCHMARKS.md).", no_args_is_help=True)


@app.command()
def houses(
    n: int = typer.Option(767, "--n", min=1, help="Houses to generate (767: the paper's count)."),
    seed: int = typer.Option(0, "--seed", help="Seed."),
    workers: int = typer.Option(min(2, os.cpu_count() or 1), "--workers", min=1),
    as_json: bool = typer.Option(False, "--json", help="Print one JSON object on stdout."),
) -> None:
    """Time generating N houses (floor plan, furniture, JSON files) with all cores."""
    from eqa.benchmarks import bench_houses

    r = bench_houses(n, seed, workers)
    if as_json:
        emit_json(r)
    else:
        console.print(r)
