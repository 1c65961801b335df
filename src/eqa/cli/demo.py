"""``eqa demo``: the main job on an embedded default, no arguments, no downloads."""

from __future__ import annotations

from pathlib import Path

import typer

from eqa.cli.common import console, progress_bar


def demo(
    out: Path = typer.Option(Path("demo_out"), "--out", help="Folder for everything it writes."),
) -> None:
    """Generate a few houses and draw their maps and meshes."""
    from eqa.house.generate import house_filename, write_houses
    from eqa.house.mesh import export_glb
    from eqa.house.model import load_house
    from eqa.house.stats import house_stats
    from eqa.house.topdown import save_map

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
    console.print(f"maps: {out}/*_map.png   meshes: {out}/*.glb   houses: {folder}/")
