"""``eqa sim ...``: look through the agent's camera."""

from __future__ import annotations

import math
from pathlib import Path

import typer

from eqa.cli.common import console, fail, finite, log, out_file
from eqa.house.model import HouseFormatError, load_house

app = typer.Typer(help="The simulator: egocentric RGB, depth and semantics.", no_args_is_help=True)


@app.command()
def snapshot(
    file: Path = typer.Argument(..., help="A house JSON file."),
    x: float = typer.Option(..., "--x", callback=finite, help="Camera x (m)."),
    y: float = typer.Option(..., "--y", callback=finite, help="Camera y (m)."),
    yaw: float = typer.Option(
        0.0, "--yaw", callback=finite, help="Heading in degrees, counter-clockwise from +x."
    ),
    size: int = typer.Option(224, "--size", min=8, max=4096, help="Image side in pixels."),
    out: Path = typer.Option(Path("view.png"), "--out", callback=out_file, help="PNG to write."),
) -> None:
    """Render the view from a pose: RGB, depth and semantic side by side, labelled."""
    from eqa.house.mesh import house_mesh
    from eqa.sim.agent import Collider
    from eqa.sim.render import Renderer, RendererUnavailable
    from eqa.sim.views import save_triple

    try:
        house = load_house(file)
    except HouseFormatError as e:
        raise fail(str(e)) from None
    x0, y0, x1, y1 = house.bounds
    if not (x0 <= x <= x1 and y0 <= y <= y1):
        raise fail(f"({x}, {y}) is outside house {house.id}, whose bounds are {house.bounds}")
    if not Collider(house).free(x, y):
        log.print(f"note: ({x}, {y}) is not a position the agent could stand in")
    try:
        with Renderer(size) as r:
            r.load(house_mesh(house))
            frame = r.render(x, y, math.radians(yaw))
    except RendererUnavailable as e:
        raise fail(str(e)) from None
    save_triple(frame, out, f"{house.id}  x={x:.2f} y={y:.2f} yaw={yaw:.0f} deg")
    console.print(f"view written to {out}")
