"""How well the floor's colour names the room type (what the room lure of docs/NAVIGATION.md
item 8 sees): the lookup table of ``eqa.rollout.rooms`` (counted on the train houses' frames,
cached in DATA/cache) scored on frames of the val houses, per floor pixel of the semantic
render.

Usage: .venv/bin/python bench/room_colours.py [--data data/eqa-v1] [--frames 500]

Prints the share of val floor pixels whose room type the table's likeliest type gets right, and
each type's recall and precision. A few seconds (about 10 on the 2-core machine, the table's fit
included when it is not cached yet).
"""

from __future__ import annotations

import argparse
import math

import numpy as np

from eqa.data.cache import frame_poses
from eqa.data.format import house_path, load_dataset
from eqa.house.catalog import ROOM_TYPES, SEMANTIC_ID
from eqa.house.mesh import house_mesh
from eqa.house.model import load_house
from eqa.rollout.rooms import FIT_SIZE, colour_bins, room_colours, room_type_ids
from eqa.sim.agent import N_HEADINGS
from eqa.sim.render import Renderer


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data", default="data/eqa-v1")
    ap.add_argument("--frames", type=int, default=500)
    args = ap.parse_args()
    ds = load_dataset(args.data, check_houses=False)
    table = room_colours(args.data, ds)
    n = len(ROOM_TYPES)
    conf = np.zeros((n, n))
    current, types = None, np.zeros(1, np.int64)
    with Renderer(FIT_SIZE) as r:
        for hid, x, y, heading, _ in frame_poses(args.data, ds, "val", args.frames, seed=1):
            if hid != current:
                house = load_house(house_path(args.data, ds, hid))
                r.load(house_mesh(house))
                types = room_type_ids(house)
                current = hid
            f = r.render(x, y, heading * 2 * math.pi / N_HEADINGS)
            t = types[f.room]
            ok = (f.category == SEMANTIC_ID["floor"]) & (t >= 0)
            np.add.at(conf, (t[ok], table[colour_bins(f.rgb[ok])].argmax(1)), 1.0)
    print(
        f"val floor pixels: {int(conf.sum()):,}, room type right: {conf.trace() / conf.sum():.1%}"
    )
    for k, name in enumerate(ROOM_TYPES):
        recall = conf[k, k] / max(conf[k].sum(), 1.0)
        precision = conf[k, k] / max(conf[:, k].sum(), 1.0)
        pixels = int(conf[k].sum())
        print(f"  {name:12s} recall {recall:.2f}  precision {precision:.2f}  pixels {pixels:,}")


if __name__ == "__main__":
    main()
