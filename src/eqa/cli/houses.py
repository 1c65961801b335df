"""``eqa houses ...``: generate, inspect, draw and export procedural houses."""

from __future__ import annotations

import os
from pathlib import Path

import typer
from rich.table import Table

from eqa.cli.common import (
    console,
    emit_json,
    fail,
    out_file,
    out_folder,
    progress_bar,
    ray_option,
    user_errors,
)
from eqa.house.model import HouseFormatError, load_house

app = typer.Typer(
    help="Procedural houses: the license-free stand-in for SUNCG.", no_args_is_help=True
)


def _load(path: Path):
    try:
        return load_house(path)
    except HouseFormatError as e:
        raise fail(str(e)) from None


@app.command()
def generate(
    out: Path = typer.Option(
        ..., "--out", callback=out_folder, help="Folder to write one JSON file per house into."
    ),
    n: int = typer.Option(10, "--n", min=1, help="Number of houses."),
    seed: int = typer.Option(0, "--seed", min=0, help="Seed; house i of a seed never changes."),
    workers: int = typer.Option(
        min(2, os.cpu_count() or 1), "--workers", min=1, help="Worker processes."
    ),
    force: bool = typer.Option(False, "--force", help="Regenerate files that already exist."),
    ray: str | None = ray_option(),
) -> None:
    """Generate N houses; a rerun keeps finished files and writes only the missing ones."""
    from eqa.house.generate import write_houses

    try:
        with progress_bar("generating houses", n) as advance:
            counts = write_houses(seed, n, out, workers=workers, force=force, progress=advance)
    except user_errors() as e:
        raise fail(str(e)) from None
    console.print(
        f"{counts['written']} houses written, {counts['kept']} kept, "
        f"{counts['regenerated']} regenerated (differed from their seed), in {out} "
        f"(show one with `eqa houses show {out}/s{seed}_00000.json --out map.png`)"
    )


@app.command()
def stats(
    folder: Path = typer.Argument(..., help="Folder of house JSON files."),
    as_json: bool = typer.Option(False, "--json", help="Print one JSON object on stdout."),
) -> None:
    """Room and object counts over a folder, plus connectivity and overlap checks."""
    from eqa.house.stats import house_stats

    files = sorted(folder.glob("*.json")) if folder.is_dir() else []
    if not files:
        raise fail(f"{folder}: no house JSON files here. Make some with `eqa houses generate`.")

    def houses():
        with progress_bar("checking houses", len(files)) as advance:
            for f in files:
                yield _load(f)
                advance()

    s = house_stats(houses())
    if as_json:
        emit_json(s)
        return
    t = Table(title=f"{s['houses']} houses in {folder}")
    t.add_column("room type")
    t.add_column("rooms", justify="right")
    for k, v in s["room_types"].items():
        t.add_row(k, str(v))
    console.print(t)
    t = Table(title="object categories")
    for col in ("category", "objects", "category", "objects", "category", "objects"):
        t.add_column(col, justify="right" if col == "objects" else "left")
    items = list(s["object_categories"].items())
    third = (len(items) + 2) // 3
    for i in range(third):
        row = []
        for k, v in items[i::third][:3]:
            row += [k, str(v)]
        t.add_row(*row)
    console.print(t)
    console.print(
        f"objects per house {s['objects_per_house']}, categories per house "
        f"{s['categories_per_house']}, disconnected houses {s['disconnected']}, "
        f"overlapping object pairs {s['overlapping_objects']}"
    )


@app.command()
def show(
    file: Path = typer.Argument(..., help="A house JSON file."),
    out: Path = typer.Option(Path("map.png"), "--out", callback=out_file, help="PNG to write."),
    free: bool = typer.Option(False, "--free", help="Shade cells the agent cannot stand in."),
) -> None:
    """Draw a top-down map: rooms named, walls, doors, objects drawn and labelled."""
    from eqa.house.grid import OccupancyGrid
    from eqa.house.topdown import save_map

    house = _load(file)
    save_map(house, out, OccupancyGrid(house) if free else None)
    console.print(f"map of {house.id} written to {out}")


@app.command()
def export(
    file: Path = typer.Argument(..., help="A house JSON file."),
    out: Path = typer.Option(
        Path("house.glb"), "--out", callback=out_file, help="GLB file to write."
    ),
    ceiling: bool = typer.Option(False, "--ceiling", help="Include ceilings (hide the inside)."),
) -> None:
    """Export the house mesh as binary glTF with vertex colours and semantic ids."""
    from eqa.house.gltf import export_glb

    house = _load(file)
    n = export_glb(house, out, ceiling=ceiling)
    console.print(f"{house.id}: {n} triangles written to {out}")
