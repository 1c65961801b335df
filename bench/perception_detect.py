"""How well a perception network finds the questions' objects in val frames (README's numbers).

Usage (from the repository root, after `make demo` or `make test` made .venv, and after an
`eqa train perception --data data/eqa-v1 ...` rendered the val frame cache):

    .venv/bin/python bench/perception_detect.py src/eqa/checkpoints/cpu/perception.pt
    .venv/bin/python bench/perception_detect.py A.pt B.pt --confidence 0.5 --per-category
    .venv/bin/python bench/perception_detect.py A.pt --frames DATA/cache/frames_val_160_1000_1

A frame *shows* a category when it covers at least 1% of the frame in the semantic render; the
network *detects* it when at least the modular navigator's TARGET_PIXELS pixels get the
category with a probability of at least ``--confidence`` (or the category's own threshold from
``--thresholds FILE``). Printed per network: over the categories the dataset's questions name,
frame-level precision and recall, the macro recall (each question category counts once) and the
recall by questions (each category weighted by the questions of every split that name it), the
number of question categories found in at least half the frames that show them, and, with
``--per-category``, each category's threshold and recall. ``--calibrate OUT.json [--beta B]``
writes the per-category thresholds with the best F-beta on these frames (for
``bench/modular_val.py --thresholds``; measured on val navigation, docs/NAVIGATION.md item 5), and
reports the detector with them (an optimistic number: fit on the frames it is measured on).
"""

from __future__ import annotations

import argparse
import collections
import glob
import json

import numpy as np

from eqa.fileio import atomic_write_text
from eqa.house.catalog import SEMANTIC_ID, SEMANTIC_NAMES
from eqa.models.checkpoint import load_perception
from eqa.models.cnn import OUTPUT_STRIDE
from eqa.models.perception import FlipAverage
from eqa.rollout.modular import (
    CNN_CONFIDENCE,
    calibrate_thresholds,
    detection_scores,
    question_category,
    shown,
)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("checkpoints", nargs="+")
    ap.add_argument("--data", default="data/eqa-v1")
    ap.add_argument(
        "--frames",
        help="a val frame cache (DATA/cache/frames_val_*; default: the first by name). A run"
        " of seed S writes frames_val_SIZE_N_S and chooses its best epoch on it",
    )
    ap.add_argument("--confidence", type=float, default=CNN_CONFIDENCE)
    ap.add_argument("--thresholds", help="JSON {category: probability} of per-category ones")
    ap.add_argument("--calibrate", help="write the best F-beta thresholds here (JSON)")
    ap.add_argument("--beta", type=float, default=1.0)
    ap.add_argument("--per-category", action="store_true")
    ap.add_argument(
        "--flip", action="store_true", help="also each network averaged with the mirrored frame"
    )
    args = ap.parse_args()
    found = [args.frames] if args.frames else sorted(glob.glob(f"{args.data}/cache/frames_val_*"))
    if not found:
        raise SystemExit(f"no val frame cache in {args.data}/cache: run eqa train perception first")
    rgb = np.load(f"{found[0]}/rgb.npy", mmap_mode="r")
    k = OUTPUT_STRIDE
    seg = np.load(f"{found[0]}/seg.npy", mmap_mode="r")[:, k // 2 :: k, k // 2 :: k]
    ds = json.loads(open(f"{args.data}/dataset.json").read())
    asked = collections.Counter(
        question_category(q["program"]) for qs in ds["questions"].values() for q in qs
    )
    cats = [SEMANTIC_ID[c] for c in asked if c in SEMANTIC_ID]
    full = shown(np.asarray(seg), len(SEMANTIC_NAMES))  # (N, K)
    truth = full[:, cats]
    print(f"{found[0]}: {len(rgb)} frames, {len(cats)} question categories")
    named = json.loads(open(args.thresholds).read()) if args.thresholds else {}
    nets = [(p, load_perception(p)) for p in args.checkpoints]
    nets += [(f"{p} (flip)", FlipAverage(n)) for p, n in nets if args.flip]
    for path, net in nets:
        scores = detection_scores(net, rgb)
        thresholds = {SEMANTIC_ID[k]: t for k, t in named.items()}
        if args.calibrate:
            thresholds = calibrate_thresholds(scores, full, args.beta)
            out = {SEMANTIC_NAMES[c]: t for c, t in thresholds.items()}
            atomic_write_text(args.calibrate, json.dumps(out, indent=1) + "\n")
            print(f"wrote {args.calibrate}: {len(out)} categories, F-beta {args.beta}")
        thr = np.array([thresholds.get(c, args.confidence) for c in cats])
        det = scores[:, cats] >= thr
        tp, fp, fn = (det & truth).sum(), (det & ~truth).sum(), (~det & truth).sum()
        recall = (det & truth).sum(0) / np.maximum(truth.sum(0), 1)
        seen = truth.sum(0) > 0
        weight = np.array([asked[SEMANTIC_NAMES[c]] for c in cats], float) * seen
        print(
            f"{path}: precision {tp / max(tp + fp, 1):.2f} recall {tp / max(tp + fn, 1):.2f}"
            f"  macro recall {recall[seen].mean():.2f}"
            f"  by questions {(recall * weight).sum() / max(weight.sum(), 1):.2f}"
            f"  categories found in >= half their frames {(recall[seen] >= 0.5).sum()} of"
            f" {seen.sum()}  ({len(thresholds)} categories with their own threshold)"
        )
        if args.per_category:
            for c, t, r, n in zip(cats, thr, recall, truth.sum(0), strict=True):
                print(f"    {SEMANTIC_NAMES[c]:16s} frames {n:4d} threshold {t:.2f} recall {r:.2f}")


if __name__ == "__main__":
    main()
