"""Tune the modular navigator on a slice of the val split (what docs/NAVIGATION.md quotes).

Usage (from the repository root, after `make demo` or `make test` made .venv):

    .venv/bin/python bench/modular_val.py --row Modular-True --houses 3:8 \
        --set '{}' --set '{"FRONTIER_MIN": 1.5}'
    .venv/bin/python bench/modular_val.py --row Modular-CNN --houses 3:8 --confidence 0.5 0.7
    .venv/bin/python bench/modular_val.py --row Modular-CNN --houses 8:13 --seg B/perception.pt
    .venv/bin/python bench/modular_val.py --row Modular-CNN --houses 3:8 --thresholds thr.json

Each ``--set`` patches constants of eqa.rollout.modular for one run; each ``--confidence`` is a run
of Modular-CNN at that target probability (for the categories without a threshold of their own);
``--seg`` makes Modular-CNN take its segmentation from another perception network and its depth
from ``--ckpt``'s; ``--depth-from`` and ``--floor-from`` swap in the render's depth (everywhere, at
its target pixels or elsewhere, under or from 2 m) and floor mask (what their errors cost);
``--depth-error K`` gives it the render's depth plus K times the network's error (what a network K
times as wrong would cost); ``--thresholds`` gives Modular-CNN per-category target thresholds (a
JSON file of category names, from ``bench/perception_detect.py --calibrate``); ``--nav-vqa`` (a
``vqa-nav.pt`` from ``eqa train vqa-nav``) prints the same episodes once more, answered by that
answerer; ``--colour-answerer`` answers colour questions as ``eqa eval nav --colour-answerer`` does
(with ``--nav-vqa`` for the rest, in one report); ``--spawns`` picks the spawns (T10,T30,T50);
``--save`` keeps every episode's metrics of a single run (one ``--set``; answered by ``--nav-vqa``
where it is given without ``--colour-answerer``) as JSON, and ``--against`` such a file (the same
houses) adds each run's paired difference to it, question by question, with a 95% bootstrap
interval; ``--compare A.json B.json`` prints B's paired difference to A and exits, running nothing.
Prints accuracy, d_T, %stop, %vis, %r_T and %r_e per spawn for the houses ``A:B`` of the sorted val
split, answered by the shipped VQA, then the accuracy per question type. One process, one core (two
runs side by side do not slow each other): about 90 s per run of 5 houses for Modular-True, about 3
minutes for Modular-CNN (houses 0:27, 305 questions: 11 minutes on this workplace's machine).
"""

from __future__ import annotations

import json
import time
from pathlib import Path

import numpy as np
import torch

from eqa.evaluate.nav import aggregate, episode_metrics, paired_difference
from eqa.fileio import atomic_write_text
from eqa.house.catalog import SEMANTIC_ID
from eqa.models.checkpoint import load_answerer, load_perception
from eqa.models.cnn import Encoder
from eqa.models.perception import FlipAverage
from eqa.models.vqa import predict_answers
from eqa.rollout import modular
from eqa.rollout.answer_stop import ANSWER_STOP_ROWS
from eqa.rollout.episodes import HouseJob
from eqa.train.vqa_nav import stack_episodes
from modular_common import parser, patch, val_houses, worker

NEAR_FAR = 2.0  # m: where --depth-from true-near ends and true-far begins


class _Hybrid:
    """Modular-CNN's perception with parts swapped: another network's segmentation, or the
    render's depth or floor.

    ``net``: the network whose depth and floor (unless swapped) are used, and its target mask
    and labels unless ``seg_from`` (another network) gives them; ``depth``: the render's depth
    at every pixel (``true``), at the target pixels only (``true-target``), at all others
    (``true-rest``) or where the render's depth is under or from NEAR_FAR (``true-near``,
    ``true-far``), else the network's (``net``); ``floor``: the floor mask from the render
    (``true``) or the network (``net``); ``error``: the depth's error (against the render's)
    scaled by this factor, to tell what a network K times as wrong would cost.
    """

    name, min_pixels = "hybrid", modular.TARGET_PIXELS

    def __init__(
        self,
        net: modular.CnnPerception,
        seg_from: modular.CnnPerception | None = None,
        depth: str = "net",
        floor: str = "net",
        error: float = 1.0,
    ):
        self.net, self.seg_from, self.depth, self.floor = net, seg_from, depth, floor
        self.error = error
        self.truth = modular.TruePerception()
        self.needs_semantic = depth != "net" or floor != "net" or error != 1.0

    @property
    def _seg(self) -> modular.CnnPerception:
        return self.seg_from or self.net

    @property
    def confidence(self) -> float:
        return self._seg.confidence

    @confidence.setter
    def confidence(self, value: float) -> None:
        self._seg.confidence = value

    @property
    def thresholds(self) -> dict[int, float]:
        return self._seg.thresholds

    @thresholds.setter
    def thresholds(self, value: dict[int, float]) -> None:
        self._seg.thresholds = value

    def __call__(self, frames: list, categories: list[int]):
        depth, mask, floor, cats, weak = self.net(frames, categories)
        if self.seg_from is not None:
            _, mask, _, cats, weak = self.seg_from(frames, categories)
        if self.needs_semantic:
            true_depth, _, true_floor, _, _ = self.truth(frames, categories)
            if self.depth == "true":
                depth = true_depth
            elif self.depth == "true-target":
                depth = np.where(mask, true_depth, depth)
            elif self.depth == "true-rest":
                depth = np.where(mask, depth, true_depth)
            elif self.depth in ("true-near", "true-far"):  # by the true distance
                near = true_depth < NEAR_FAR
                depth = np.where(near == (self.depth == "true-near"), true_depth, depth)
            if self.error != 1.0:  # the network's error scaled: true + K (net - true)
                depth = true_depth + self.error * (depth - true_depth)
            if self.floor == "true":
                floor = true_floor
        return depth, mask, floor, cats, weak


def main() -> None:
    ap = parser(__doc__, "3:8", rows=(*modular.MODULAR_ROWS, *ANSWER_STOP_ROWS))
    ap.add_argument("--set", action="append", default=[], help="JSON of constants to patch")
    ap.add_argument("--confidence", type=float, nargs="*", default=[])
    ap.add_argument("--seg", help="a perception.pt whose segmentation Modular-CNN uses")
    ap.add_argument(
        "--depth-from",
        choices=("net", "true", "true-target", "true-rest", "true-near", "true-far"),
        default="net",
        help="Modular-CNN's depth: its network's, or the render's at every pixel, at the"
        " network's target pixels only, at all others, or where the render's is under (near)"
        " or from (far) 2 m",
    )
    ap.add_argument(
        "--floor-from",
        choices=("net", "true"),
        default="net",
        help="Modular-CNN's floor mask (never an obstacle): its network's or the render's",
    )
    ap.add_argument(
        "--depth-error",
        type=float,
        default=1.0,
        help="Modular-CNN's depth: the render's plus this times the network's error (1: the"
        " network's own; 0: the render's)",
    )
    ap.add_argument(
        "--thresholds",
        help="JSON {category: probability}: Modular-CNN's per-category target thresholds"
        " (bench/perception_detect.py --calibrate)",
    )
    ap.add_argument("--nav-vqa", help="a vqa-nav.pt: the same episodes answered by it too")
    ap.add_argument(
        "--flip",
        action="store_true",
        help="Modular-CNN's network averaged over each frame and its mirror (FlipAverage)",
    )
    ap.add_argument(
        "--colour-answerer",
        action="store_true",
        help="answer colours as eqa eval nav --colour-answerer (with --nav-vqa, in the worker)",
    )
    ap.add_argument("--spawns", default="T10,T30,T50")
    ap.add_argument("--save", help="write this run's metrics per episode to this JSON")
    ap.add_argument("--against", help="a --save of the same houses: paired differences to it")
    ap.add_argument("--compare", nargs=2, metavar=("A", "B"), help="two --save files: B - A")
    args = ap.parse_args()
    if args.compare:
        a, b = (json.loads(Path(f).read_text()) for f in args.compare)
        print(paired_line(b, a))
        return
    if args.save and len(args.set) + len(args.confidence) > 1:
        raise SystemExit("--save keeps one run: give one --set (or none), no --confidence")
    earlier = json.loads(Path(args.against).read_text()) if args.against else None
    w = worker(args)
    ds = w.dataset
    dim = Encoder.feature_dim(w.size)
    nav = None
    if args.nav_vqa and not args.colour_answerer:
        nav = load_answerer(args.nav_vqa, ds, dim, kind="vqa-nav")[0]
    types = {q["id"]: q["type"] for qs in ds["questions"].values() for q in qs}
    houses = val_houses(ds, args.houses)
    runs = [("set", json.loads(s)) for s in args.set or ["{}"]]
    runs += [("confidence", c) for c in args.confidence]
    for kind, v in runs:
        before = patch(v) if kind == "set" else {}
        w._perceptions.pop(args.row, None)
        if args.flip and args.row == "Modular-CNN":
            net = w.perception(args.row)
            if not isinstance(net.model, FlipAverage):
                net.model = FlipAverage(net.model)
        swapped = args.seg or args.depth_from != "net" or args.floor_from != "net"
        swapped = swapped or args.depth_error != 1.0
        if swapped and args.row == "Modular-CNN":
            seg = modular.CnnPerception(load_perception(args.seg)) if args.seg else None
            net = w.perception(args.row)
            hybrid = _Hybrid(net, seg, args.depth_from, args.floor_from, args.depth_error)
            w._perceptions[args.row] = hybrid
        if args.thresholds and args.row == "Modular-CNN":
            named = json.loads(Path(args.thresholds).read_text())
            w.perception(args.row).thresholds = {SEMANTIC_ID[k]: t for k, t in named.items()}
        if kind == "confidence":
            w.perception(args.row).confidence = v
        elif "CNN_CONFIDENCE" in v:  # the perception object took the default when made
            w.perception(args.row).confidence = v["CNN_CONFIDENCE"]
        t0, eps = time.perf_counter(), []
        for hid in houses:
            qs = [q["id"] for q in ds["questions"].get(hid, [])]
            job = HouseJob(hid, qs, args.spawns.split(","), [args.row], record=nav is not None)
            eps += w.run_house(job)[0]
        label = f"{kind} {json.dumps(v)} ({time.perf_counter() - t0:.0f} s)"
        report(label, aggregate(eps, types), args.row)
        if nav is not None:
            stacks = stack_episodes(eps)
            with torch.no_grad():
                scores = predict_answers(nav, stacks["tokens"], stacks["frames"])
            for e, sc in zip(eps, scores, strict=True):
                e.scores = sc
            report(f"  answered by {args.nav_vqa}", aggregate(eps, types), args.row)
        if args.save or earlier is not None:  # the last answers: --nav-vqa's where given
            per: dict[str, dict] = {}
            for e in eps:
                per.setdefault(e.spawn, {})[e.question] = episode_metrics(e)
            if args.save:
                atomic_write_text(args.save, json.dumps(per))
            if earlier is not None:
                print(f"  against {args.against}: {paired_line(per, earlier)}", flush=True)
        patch(before)


def paired_line(mine: dict, theirs: dict) -> str:
    """Per spawn, ``mine`` - ``theirs`` (``{spawn: {question: metrics}}``): accuracy in
    points and d_T in metres, with 95% bootstrap intervals, and the change in %stop."""
    out = []
    for sp in mine:
        d = paired_difference(mine[sp], theirs[sp])
        lo, hi = (100 * x for x in d["ci95"]["accuracy"])
        dlo, dhi = d["ci95"]["d_T"]
        stop = 100 * np.mean([m["stop"] for m in mine[sp].values()]) - 100 * np.mean(
            [m["stop"] for m in theirs[sp].values()]
        )
        out.append(
            f"{sp}: acc {100 * d['accuracy']:+.1f} ({lo:+.1f} to {hi:+.1f}) d_T {d['d_T']:+.2f}"
            f" ({dlo:+.2f} to {dhi:+.2f}) stop {stop:+.0f}"
        )
    return "  ".join(out)


def report(label: str, table: dict, row: str) -> None:
    """One line of accuracy, d_T, %stop and %vis per spawn, then accuracy per question type."""
    cells = table["rows"][row]
    line = "  ".join(
        f"{sp}: acc {c['accuracy'] * 100:4.1f} dT {c['d_T']:.2f} stop {c['stop'] * 100:3.0f}"
        f" vis {c['visible'] * 100:3.0f} rT {c['r_T'] * 100:3.0f} re {c['r_e'] * 100:3.0f}"
        for sp, c in cells.items()
    )
    print(f"{label}  {line}", flush=True)
    for qtype, by_spawn in sorted(table["by_type"][row].items()):
        accs = " / ".join(f"{c['accuracy'] * 100:4.1f}" for c in by_spawn.values())
        print(f"    {qtype}: acc {accs}", flush=True)


if __name__ == "__main__":
    main()
