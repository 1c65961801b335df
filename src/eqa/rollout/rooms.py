"""Which room type the agent sees, from the floor's colour, and which one the question wants.

The modular navigator's room lure (:data:`eqa.rollout.modular.ROOM_LURE`): every room type has
its own floor (:data:`eqa.house.catalog.ROOM_STYLE`, jittered per house, under baked
lighting), so the colour of the floor the camera sees says which type of room it lies in. The
lookup table is learned, not read from the catalogue: :func:`fit_room_colours` counts, over
frames rendered in the train houses, how often the floor pixels of each quantised colour lie in
each room type. At run time the agent's own RGB frame and its perception's floor mask are all
it needs (row Modular-CNN stays on its own camera).

What the question wants (:func:`wanted_rooms`): a question that names its room ("what color is
the car in the garage?") wants that type; any other, the types its object stands in across the
train houses (:func:`room_prior`: a car stands in a garage, a sofa mostly in a living room).
"""

from __future__ import annotations

import json
import math
from collections.abc import Iterable
from pathlib import Path

import numpy as np
from scipy import ndimage

from eqa.data.cache import frame_poses
from eqa.data.format import DatasetRecord, house_path
from eqa.fileio import cached_arrays
from eqa.house.catalog import ROOM_TYPES, SEMANTIC_ID, SEMANTIC_NAMES
from eqa.house.mesh import house_mesh
from eqa.house.model import House, load_house
from eqa.sim.agent import N_HEADINGS
from eqa.sim.render import Renderer

LEVELS = 16  # quantisation per colour channel (16^3 bins)
FIT_FRAMES = 2000  # train frames the colour table is counted on
FIT_SIZE = 64  # px: the frames' size (the floor's colour, not its detail, matters)
FIT_SEED = 0
BLUR = 1.0  # bins: the counts are spread over neighbouring colours (a house's jitter) ...
BACK_OFF = 0.1  # ... with this weight beside a colour's own counts
SMOOTH = 1.0  # counts added to every (bin, type): an unseen colour says nothing
COLOURS_FILE = "room_colours.npz"


def colour_bins(rgb: np.ndarray, levels: int = LEVELS) -> np.ndarray:
    """Bin index (``levels``^3) of each uint8 RGB triple (``(..., 3)`` -> ``(...)``)."""
    q = rgb.astype(np.int64) * levels // 256
    return (q[..., 0] * levels + q[..., 1]) * levels + q[..., 2]


def room_type_ids(house: House) -> np.ndarray:
    """Per render room id (room id + 1; 0 outside), its type's index in ROOM_TYPES (-1: none)."""
    types = np.full(len(house.rooms) + 1, -1, np.int64)
    for r in house.rooms:  # room ids are their indices (eqa.house.model checks it)
        types[r.id + 1] = ROOM_TYPES.index(r.type)
    return types


def room_prior(houses: Iterable[House]) -> np.ndarray:
    """(K, R): over semantic ids, the share of a category's objects standing in each room type."""
    counts = np.zeros((len(SEMANTIC_NAMES), len(ROOM_TYPES)))
    for house in houses:
        types = room_type_ids(house)
        for o in house.objects:
            counts[SEMANTIC_ID[o.category], types[o.room + 1]] += 1
    return counts / np.maximum(counts.sum(1, keepdims=True), 1.0)


def wanted_rooms(programs: list[list[dict]], prior: np.ndarray) -> np.ndarray:
    """(N, R): per question, how likely its object stands in each room type.

    The room it names (``filter_room_type``) where it names one, else its category's row of
    ``prior`` (:func:`room_prior`); zeros for a question about no object.
    """
    out = np.zeros((len(programs), len(ROOM_TYPES)))
    for n, program in enumerate(programs):
        named = [op["args"][0] for op in program if op.get("op") == "filter_room_type"]
        cats = [op["args"][0] for op in program if op.get("op") == "filter_category"]
        if named and named[0] in ROOM_TYPES:
            out[n, ROOM_TYPES.index(named[0])] = 1.0
        elif cats and cats[0] in SEMANTIC_ID:
            out[n] = prior[SEMANTIC_ID[cats[0]]]
    return out


def fit_room_colours(
    data_dir, dataset: DatasetRecord, n: int = FIT_FRAMES, seed: int = FIT_SEED
) -> np.ndarray:
    """(LEVELS^3, R) float32: p(room type | floor colour bin), counted on train frames.

    ``n`` random free poses over the train houses (:func:`eqa.data.cache.frame_poses`), each
    rendered at :data:`FIT_SIZE` px; every floor pixel (the semantic render's) inside a room
    counts for that room's type.
    """
    counts = np.zeros((LEVELS**3, len(ROOM_TYPES)))
    floor = SEMANTIC_ID["floor"]
    current, types = None, np.zeros(1, np.int64)
    with Renderer(FIT_SIZE) as r:
        for hid, x, y, heading, _ in frame_poses(data_dir, dataset, "train", n, seed):
            if hid != current:
                house = load_house(house_path(data_dir, dataset, hid))
                r.load(house_mesh(house))
                types = room_type_ids(house)
                current = hid
            f = r.render(x, y, heading * 2 * math.pi / N_HEADINGS)
            t = types[f.room]
            ok = (f.category == floor) & (t >= 0)
            np.add.at(counts, (colour_bins(f.rgb[ok]), t[ok]), 1.0)
    # Each house jitters its floor colour a little, so a colour next to a counted one is
    # likely of the same type: where a colour itself was seldom counted, its neighbours' counts
    # decide (a Gaussian over the colour cube, weighted BACK_OFF, under the colour's own).
    cube = counts.reshape(LEVELS, LEVELS, LEVELS, -1)
    near = ndimage.gaussian_filter(cube, sigma=(BLUR, BLUR, BLUR, 0), mode="constant")
    counts = counts + BACK_OFF * near.reshape(LEVELS**3, -1) + SMOOTH
    return (counts / counts.sum(1, keepdims=True)).astype(np.float32)


def room_colours(data_dir, dataset: DatasetRecord) -> np.ndarray:
    """:func:`fit_room_colours` of the dataset, cached in its ``cache/`` (made on first use)."""
    path = Path(data_dir) / "cache" / COLOURS_FILE
    key = json.dumps(
        {
            "dataset": dataset["fingerprint"],
            "n": FIT_FRAMES,
            "size": FIT_SIZE,
            "seed": FIT_SEED,
            "levels": LEVELS,
            "smooth": SMOOTH,
            "blur": [BLUR, BACK_OFF],
        },
        sort_keys=True,
    )
    made = cached_arrays(
        path, key, lambda: {"table": fit_room_colours(data_dir, dataset, FIT_FRAMES, FIT_SEED)}
    )
    return made["table"]


def floor_room_scores(
    rgb: np.ndarray, floor: np.ndarray, table: np.ndarray, wanted: np.ndarray
) -> np.ndarray:
    """Per pixel, how likely the floor it shows lies in a room the question wants.

    ``rgb`` (h, w, 3) uint8 at the floor mask's (h, w); ``table``: :func:`room_colours`;
    ``wanted``: one row of :func:`wanted_rooms`. Zero off the floor.
    """
    p = table[colour_bins(rgb)] @ wanted.astype(np.float32)
    return np.where(floor, p, 0.0)


__all__ = [
    "colour_bins",
    "fit_room_colours",
    "floor_room_scores",
    "room_colours",
    "room_prior",
    "room_type_ids",
    "wanted_rooms",
]
