"""``eqa bench ...``: the benchmarks recorded in docs/BENCHMARKS.md."""

from __future__ import annotations

import os

import typer

from eqa.cli.common import choice, console, emit_json, ray_option, train_presets

app = typer.Typer(help="Benchmarks (results go to docs/BENCHMARKS.md).", no_args_is_help=True)


@app.command()
def houses(
    n: int = typer.Option(767, "--n", min=1, help="Houses to generate (767: the paper's count)."),
    seed: int = typer.Option(0, "--seed", min=0, help="Seed."),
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


@app.command()
def sim(
    sizes: str = typer.Option("128,224", "--sizes", help="Comma-separated image sides."),
    houses: int = typer.Option(5, "--houses", min=1, help="Generated houses to render in."),
    frames: int = typer.Option(200, "--frames", min=10, help="Random free poses per house."),
    miniworld: bool = typer.Option(True, "--miniworld/--no-miniworld", help="Measure MiniWorld."),
    as_json: bool = typer.Option(False, "--json", help="Print one JSON object on stdout."),
) -> None:
    """Rendering FPS (RGB + depth + semantic), env step FPS, MiniWorld beside it, RSS per house."""
    from eqa.benchmarks import bench_sim

    r = bench_sim(tuple(int(s) for s in sizes.split(",")), houses, frames, miniworld=miniworld)
    if as_json:
        emit_json(r)
    else:
        console.print(r)


@app.command()
def web(
    operators: int = typer.Option(20, "--operators", min=1, help="Concurrent people."),
    actions: int = typer.Option(100, "--actions", min=1, max=100, help="Actions per person."),
    data: str | None = typer.Option(
        None, "--data", help="Dataset folder (default: the web app's embedded default)."
    ),
    as_json: bool = typer.Option(False, "--json", help="Print one JSON object on stdout."),
) -> None:
    """Load on `eqa web` over loopback, then SIGKILL half-way: latency, 5xx, lost actions."""
    from pathlib import Path

    from eqa.cli.web import default_data
    from eqa.web.load import bench_web

    r = bench_web(Path(data) if data else default_data(), operators, actions)
    if as_json:
        emit_json(r)
    else:
        console.print(r)


@app.command()
def rl(
    data: str = typer.Option(..., "--data", help="Dataset folder (its train split is used)."),
    iterations: int = typer.Option(3, "--iterations", min=1, help="PPO iterations to time."),
    workers: int | None = typer.Option(None, "--workers", min=1, help="Rollout processes."),
    preset: str = choice(
        "cpu", "--preset", train_presets, "PPO's iteration size: cpu (the one quoted), tiny, paper."
    ),
    as_json: bool = typer.Option(False, "--json", help="Print one JSON object on stdout."),
) -> None:
    """PPO's environment steps per second (rollouts + updates) and the cost of one step's parts."""
    from eqa.benchmarks import bench_rl

    r = bench_rl(data, iterations, workers, preset)
    if as_json:
        emit_json(r)
    else:
        console.print(r)


@app.command()
def scaling(
    houses: int = typer.Option(60, "--houses", min=3, help="eqa-10k houses to generate and build."),
    data: str | None = typer.Option(
        None, "--data", help="Dataset of the shipped checkpoints for `eval nav` (eqa-v1)."
    ),
    questions: int = typer.Option(60, "--questions", min=1, help="Test questions for eval nav."),
    workers: int = typer.Option(2, "--workers", min=1, help="Local processes (without --ray)."),
    ray: str | None = ray_option(),
    as_json: bool = typer.Option(False, "--json", help="Print one JSON object on stdout."),
) -> None:
    """Seconds per parallel stage on local processes or, with --ray, on a Ray cluster."""
    from eqa.benchmarks import bench_scaling

    r = bench_scaling(houses, data, questions, workers)
    if as_json:
        emit_json(r)
    else:
        console.print(r)
