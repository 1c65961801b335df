"""A perception network's depth error by true distance, on val frames (docs/NAVIGATION.md).

Usage (from the repository root, after `make demo` or `make test` made .venv):

    .venv/bin/python bench/perception_depth.py src/eqa/checkpoints/cpu/perception.pt
    .venv/bin/python bench/perception_depth.py --near A/perception.pt B/perception.pt
    .venv/bin/python bench/perception_depth.py --near --by-prediction A/perception.pt

Renders (or reads) 1,000 val frames of ``--data``, drawn with seed 1 (``data/eqa-v1/cache/
depth_val_160_1000``: open views, as the training's val frames are; with ``--near``,
``depth_val_160_1000_near``: every frame keeps its random heading, walls up close included, as
an agent sees them) and prints, per band of true distance, the share of pixels in it, the mean
signed error (prediction minus truth: above zero, too far), the mean absolute error and the
mean error relative to the distance; for all pixels and for those of objects. The truth is the
render's depth at the pixel the head predicts for (not pooled over the stride).
``--by-prediction`` also prints, per 0.25 m band of predicted distance, the share of pixels and
the true distance's median and 10th / 90th percentiles (what a prediction there means). One
core, about a minute a network.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np
import torch

from eqa.data.cache import build_frames
from eqa.data.format import load_dataset
from eqa.models.checkpoint import load_perception
from eqa.models.cnn import OUTPUT_STRIDE
from eqa.models.perception import FlipAverage
from eqa.rollout.modular import FIRST_OBJECT
from eqa.train.cnn import DEPTH_CLIP

BANDS = ((0, 1), (1, 2), (2, 3), (3, 4), (4, 6))  # metres
BATCH = 50


def errors(model: torch.nn.Module, arrays: dict) -> tuple[np.ndarray, ...]:
    """Per pixel at the heads' resolution: signed error, true depth, whether an object."""
    k = OUTPUT_STRIDE
    out = []
    with torch.no_grad():
        for s in range(0, len(arrays["rgb"]), BATCH):
            rgb = torch.from_numpy(np.ascontiguousarray(arrays["rgb"][s : s + BATCH]))
            pred = model(rgb.permute(0, 3, 1, 2).float() / 255)["depth"].numpy()
            true = arrays["depth"][s : s + BATCH, k // 2 :: k, k // 2 :: k].astype(np.float32)
            true = np.minimum(true, DEPTH_CLIP)
            obj = arrays["seg"][s : s + BATCH, k // 2 :: k, k // 2 :: k] >= FIRST_OBJECT
            out.append((pred - true, true, obj))
    return tuple(np.concatenate([o[i].ravel() for o in out]) for i in range(3))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("ckpt", nargs="+", help="perception.pt files")
    ap.add_argument("--data", default="data/eqa-v1")
    ap.add_argument("--near", action="store_true", help="frames that keep their random heading")
    ap.add_argument("--by-prediction", action="store_true", help="truth per predicted band too")
    ap.add_argument(
        "--flip", action="store_true", help="also each network averaged with the mirrored frame"
    )
    args = ap.parse_args()
    torch.set_num_threads(1)
    data = Path(args.data)
    ds = load_dataset(data)
    name = "depth_val_160_1000" + ("_near" if args.near else "")  # not a training run's cache
    arrays = build_frames(data, ds, "val", 1000, 160, 1, data / "cache" / name, None, 0.0,
                          1.0 if args.near else 0.0)  # fmt: skip
    nets = [(ck, load_perception(ck).eval()) for ck in args.ckpt]
    nets += [(f"{ck} (flip)", FlipAverage(n)) for ck, n in nets if args.flip]
    for ck, net in nets:
        err, true, obj = errors(net, arrays)
        print(f"{ck} on {name}")
        print(f"  {'band':8s} {'pixels':>8s} {'bias':>7s} {'abs':>6s} {'rel':>7s}"
              f" | objects {'pixels':>7s} {'bias':>7s} {'abs':>6s} {'rel':>7s}")  # fmt: skip
        for lo, hi in BANDS:
            cells = []
            for sel in (np.ones_like(obj), obj):
                m = sel & (true >= lo) & (true < hi)
                e = err[m]
                cells.append(
                    f"{100 * m.sum() / sel.sum():7.1f}% {e.mean():+7.2f} {np.abs(e).mean():6.2f}"
                    f" {(e / true[m]).mean():+7.2f}"
                )
            print(f"  {lo}-{hi} m    {cells[0]} |         {cells[1]}")
        if args.by_prediction:
            pred = err + true
            print(f"  {'predicted':12s} {'pixels':>7s} {'median':>7s} {'p10':>6s} {'p90':>6s}")
            for lo in np.arange(0.0, 6.0, 0.25):
                t = true[(pred >= lo) & (pred < lo + 0.25)]
                if len(t) < 100:
                    continue
                p10, p50, p90 = np.percentile(t, [10, 50, 90])
                share = 100 * len(t) / len(true)
                band = f"{lo:4.2f}-{lo + 0.25:4.2f} m"
                print(f"  {band}  {share:6.1f}% {p50:7.2f} {p10:6.2f} {p90:6.2f}")


if __name__ == "__main__":
    main()
