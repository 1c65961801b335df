"""Location questions answered from the floor under the object, as the perception network sees it.

Usage (from the repository root, after `bench/colour_answer.py ... --save val.pkl` saved a val
run's episodes):

    .venv/bin/python bench/location_answer.py --data D --load val.pkl

A location question ("what room is the dryer located in?") asks for the type of the room the
object stands in. Every room type has its own floor colour (the room lure's table,
:func:`eqa.rollout.rooms.room_colours`), so this answerer takes, in each of the 5 answer frames,
the columns where the perception network marks the question's category (the weak target,
probability 0.2), the floor pixels (the network's floor mask) in the ``--rows`` rows under the
object's lowest pixel in each such column, and answers the room type whose floor colours they
most likely are (summed log-probabilities over those pixels). With fewer than
``--min-pixels`` such floor pixels it keeps the VQA's answer. Prints per row and spawn the
accuracy on location questions with the VQA alone and with the floor's answer, and the share
of location episodes it answered. A measurement, not in the runner. One core.
"""

from __future__ import annotations

import argparse
import pickle

import numpy as np
import torch

from eqa.data.format import load_dataset
from eqa.house.catalog import ROOM_TYPES, SEMANTIC_ID
from eqa.models.checkpoint import SHIPPED, load_perception
from eqa.models.cnn import OUTPUT_STRIDE
from eqa.rollout.episodes import RolloutWorker, render_poses
from eqa.rollout.modular import PERCEPTION_CKPT, CnnPerception, question_category
from eqa.rollout.rooms import colour_bins, room_colours


def floor_under(rgb: np.ndarray, floor: np.ndarray, target: np.ndarray, rows: int) -> np.ndarray:
    """(P, 3) RGB of the floor pixels in the ``rows`` rows under the target in each column."""
    k = OUTPUT_STRIDE
    small = rgb[k // 2 :: k, k // 2 :: k]
    out = []
    for c in np.flatnonzero(target.any(0)):
        low = np.flatnonzero(target[:, c]).max()
        below = np.arange(low + 1, min(low + 1 + rows, target.shape[0]))
        below = below[floor[below, c]]
        out.append(small[below, c])
    return np.concatenate(out) if out else np.zeros((0, 3), np.uint8)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data", default="data/eqa-v1")
    ap.add_argument("--load", required=True, help="bench/colour_answer.py --save's pickle")
    ap.add_argument("--rows", type=int, default=6, help="floor rows under the object read")
    ap.add_argument("--min-pixels", type=int, default=12)
    args = ap.parse_args()
    torch.set_num_threads(1)
    ds = load_dataset(args.data, check_houses=False)
    by_id = {q["id"]: q for qs in ds["questions"].values() for q in qs}
    answers = ds["vocab"]["answers"]
    table = np.log(room_colours(args.data, ds))  # (bins, room types)
    rooms = [t for t in ROOM_TYPES if t in answers]
    cols = [ROOM_TYPES.index(t) for t in rooms]
    w = RolloutWorker(args.data, str(SHIPPED / "cnn.pt"), str(SHIPPED / "vqa.pt"), {})
    net = CnnPerception(load_perception(SHIPPED / PERCEPTION_CKPT))
    with open(args.load, "rb") as f:
        eps = pickle.load(f)[0]
    got: dict[tuple[str, str], list] = {}
    loaded = None
    for e in sorted(eps, key=lambda e: by_id[e.question]["house"]):
        q = by_id[e.question]
        if q["type"] != "location" or not e.answer_poses:
            continue
        if q["house"] != loaded:
            w.renderer.load(w.house(q["house"])[3])
            loaded = q["house"]
        frames = render_poses(w.renderer, e.answer_poses, depth=False)
        cat = SEMANTIC_ID[question_category(q["program"])]
        out = net(frames, [cat] * len(frames))
        floor, weak = out[2], out[4]
        pix = np.concatenate(
            [
                floor_under(f.rgb, fl, wk, args.rows)
                for f, fl, wk in zip(frames, floor, weak, strict=True)
            ]
        )
        vqa = int(np.argmax(e.scores)) == e.answer
        if len(pix) >= args.min_pixels:
            score = table[colour_bins(pix)][:, cols].sum(0)
            mine = answers[rooms[int(np.argmax(score))]] == e.answer
            got.setdefault((e.row, e.spawn), []).append((vqa, mine, True))
        else:
            got.setdefault((e.row, e.spawn), []).append((vqa, vqa, False))
    for (row, spawn), v in sorted(got.items()):
        a = np.array(v, dtype=float)
        read = a[:, 2] > 0
        print(
            f"{row:18s} {spawn}: location {100 * a[:, 0].mean():.1f} -> {100 * a[:, 1].mean():.1f}%"
            f" ({len(a)} episodes, answered from the floor {100 * read.mean():.0f}%;"
            f" there the VQA {100 * a[read, 0].mean() if read.any() else float('nan'):.1f}% and"
            f" the floor {100 * a[read, 1].mean() if read.any() else float('nan'):.1f}%)"
        )


if __name__ == "__main__":
    main()
