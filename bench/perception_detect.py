"""How well a perception network finds the questions' objects in val frames (README's numbers).

Usage (from the repository root, after `make demo` or `make test` made .venv, and after an
`eqa train perception --data data/eqa-v1 ...` rendered the val frame cache):

    .venv/bin/python bench/perception_detect.py src/eqa/checkpoints/cpu/perception.pt
    .venv/bin/python bench/perception_detect.py A.pt B.pt --confidence 0.5 --per-category

A frame *shows* a category when it covers at least 1% of the frame in the semantic render; the
network *detects* it when at least ``--pixels`` pixels (the modular navigator's TARGET_PIXELS)
get the category with a probability of at least ``--confidence``. Printed per network: over the
categories the dataset's questions name, frame-level precision and recall, the macro recall
(each question category counts once), the number of question categories found in at least
half the frames that show them, and, with ``--per-category``, each category's recall.
"""

from __future__ import annotations

import argparse
import collections
import glob
import json

import numpy as np
import torch

from eqa.house.catalog import SEMANTIC_ID, SEMANTIC_NAMES
from eqa.models.checkpoint import load_checkpoint
from eqa.models.cnn import OUTPUT_STRIDE
from eqa.models.perception import PerceptionNet
from eqa.rollout.modular import TARGET_PIXELS, question_category

SHOWN = 0.01  # share of the frame that counts as the category being in view


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("checkpoints", nargs="+")
    ap.add_argument("--data", default="data/eqa-v1")
    ap.add_argument("--confidence", type=float, default=0.5)
    ap.add_argument("--pixels", type=int, default=TARGET_PIXELS)
    ap.add_argument("--per-category", action="store_true")
    args = ap.parse_args()
    found = sorted(glob.glob(f"{args.data}/cache/frames_val_*"))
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
    shown = np.stack([(seg == c).mean((1, 2)) >= SHOWN for c in cats], 1)  # (N, C)
    print(f"{found[0]}: {len(rgb)} frames, {len(cats)} question categories")
    for path in args.checkpoints:
        net = PerceptionNet(len(SEMANTIC_NAMES))
        net.load_state_dict(load_checkpoint(path)["model"])
        net.eval()
        hits = []
        with torch.inference_mode():
            for i in range(0, len(rgb), 100):
                x = torch.from_numpy(np.array(rgb[i : i + 100])).permute(0, 3, 1, 2)
                prob = net(x.float() / 255)["seg"].softmax(1)[:, cats]
                hits.append(((prob >= args.confidence).sum((2, 3)) >= args.pixels).numpy())
        det = np.concatenate(hits)
        tp, fp, fn = (det & shown).sum(), (det & ~shown).sum(), (~det & shown).sum()
        recall = (det & shown).sum(0) / np.maximum(shown.sum(0), 1)
        seen = shown.sum(0) > 0
        print(
            f"{path}: precision {tp / max(tp + fp, 1):.2f} recall {tp / max(tp + fn, 1):.2f}"
            f"  macro recall {recall[seen].mean():.2f}"
            f"  categories found in >= half their frames {(recall[seen] >= 0.5).sum()} of"
            f" {seen.sum()}"
        )
        if args.per_category:
            for c, r, n in zip(cats, recall, shown.sum(0), strict=True):
                print(f"    {SEMANTIC_NAMES[c]:16s} frames {n:4d} recall {r:.2f}")


if __name__ == "__main__":
    main()
