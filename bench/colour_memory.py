"""Colour questions read off the object's pixels anywhere on the way, not only in the answer frames.

Usage (from the repository root, after `make demo` or `make test` made .venv; VAL.pkl from
`bench/colour_answer.py --save VAL.pkl`, the same --data and --houses):

    .venv/bin/python bench/colour_memory.py --data D --load VAL.pkl --save WAY.pkl
    .venv/bin/python bench/colour_memory.py --data D --load VAL.pkl --way WAY.pkl

The colour answerer (``eqa eval nav --colour-answerer``, :mod:`eqa.rollout.colour`) reads the
colour off the pixels that the perception network gives the question's category in the 5
answer frames; where those frames hold too few, the VQA's answer stands. Most of those misses
are from far spawns, where the agent ends away from the object, yet some of them passed a view
of it on the way (docs/NAVIGATION.md item 11). This script renders every pose of every colour
episode of the saved val episodes (own-camera rows only), runs the perception network on each
(weak target, probability 0.2) and prints, per row and spawn, the accuracy over all questions
when the frames that the answer frames lack are filled in from the way, several ways:

- ``answer``: the answer frames only (eqa eval nav --colour-answerer, the baseline);
- ``+all``: where the answer frames hold too few pixels, the sum over every frame of the way;
- ``+topK``: ... the K frames of the way with the most masked pixels;
- ``+lastK``: ... the K most recent frames of the way with at least --min-frame pixels;
- ``+everyK``: ... every Kth frame of the way, back from the last (a cheaper ``+all``;
  ``every2`` is what eqa eval nav --colour-answerer reads, :data:`~eqa.rollout.colour.WAY_STRIDE`).

One core; the first run (``--save``) renders and masks every pose (minutes), later ones
(``--way``) only count.
"""

from __future__ import annotations

import time

import numpy as np

from eqa.evaluate.nav import aggregate
from eqa.house.catalog import SEMANTIC_ID
from eqa.rollout import colour
from eqa.rollout.colour import COLOUR_TYPES, NAMES, histogram
from eqa.rollout.episodes import render_poses
from eqa.rollout.modular import question_category
from modular_common import parser, saved_way, worker

OWN = ("Modular-CNN", "LSTM+Q-PPO+Look", "LSTM+Q-PPO", "Forward-only", "Random")


def way_histograms(w, net, eps, by_id, house_of) -> dict[int, np.ndarray]:
    """Per own-camera colour episode (index): (poses, LEVELS^3) weak-mask histograms, uint16."""
    out = {}
    loaded = None
    todo = [
        k
        for k, e in enumerate(eps)
        if e.row in OWN and by_id[e.question]["type"] in COLOUR_TYPES
        and question_category(by_id[e.question]["program"]) in SEMANTIC_ID
    ]  # fmt: skip
    todo.sort(key=lambda k: house_of[eps[k].question])
    t0 = time.perf_counter()
    for n, k in enumerate(todo):
        e = eps[k]
        hid = house_of[e.question]
        if hid != loaded:
            w.renderer.load(w.house(hid)[3])
            loaded = hid
        cat = SEMANTIC_ID[question_category(by_id[e.question]["program"])]
        rows = []
        for i in range(0, len(e.poses), 25):
            frames = render_poses(w.renderer, e.poses[i : i + 25], depth=False)
            weak = net(frames, [cat] * len(frames))[4]
            rgb = np.stack([f.rgb for f in frames])
            rows += [histogram(rgb[j : j + 1], weak[j : j + 1]) for j in range(len(frames))]
        out[k] = np.stack(rows).astype(np.uint16)
        if n % 100 == 0:
            print(f"  {n}/{len(todo)} episodes ({time.perf_counter() - t0:.0f} s)", flush=True)
    return out


def fill(way: np.ndarray, how: str, min_frame: int) -> np.ndarray:
    """The way's histogram that ``how`` (all, topK, lastK, everyK) reads."""
    counts = way.sum(1).astype(np.int64)  # (unsigned sums would not negate)
    if how == "all":
        return way.sum(0)
    if how.startswith("every"):
        return way[::-1][:: int(how[5:])].sum(0)  # every Kth frame, back from the last
    k = int(how[3:]) if how.startswith("top") else int(how[4:])
    if how.startswith("top"):
        pick = np.argsort(-counts, kind="stable")[:k]
    else:
        pick = np.flatnonzero(counts >= min_frame)[-k:]
    return way[pick].sum(0)


def main() -> None:
    ap = parser(__doc__, "0:27")
    ap.add_argument("--load", required=True, help="bench/colour_answer.py --save's pickle")
    ap.add_argument("--save", help="pickle the way's histograms here")
    ap.add_argument("--way", help="... and read them back instead of rendering")
    ap.add_argument("--min-pixels", type=int, default=colour.MIN_PIXELS)
    ap.add_argument("--min-frame", type=int, default=4, help="pixels a frame needs for lastK")
    ap.add_argument("--ways", default="every2,all,top1,top3,top5,last1,last3,last5,every3,every4")
    args = ap.parse_args()
    w = worker(args)
    ds = w.dataset
    answers = ds["vocab"]["answers"]
    by_id, house_of, (eps, hists, _), ways = saved_way(w, args, way_histograms)
    types = {q: by_id[q]["type"] for q in by_id}
    reader = colour.object_colours(args.data, ds, w.size)
    vqa = [np.asarray(e.scores) for e in eps]
    rows = [r for r in OWN if any(e.row == r for e in eps)]
    spawns = sorted({e.spawn for e in eps}, key=lambda s: int(s[1:]))

    def table(how: str) -> None:
        read = {}
        for k, (_, weak) in hists.items():
            h = weak
            if h.sum() < args.min_pixels and how != "answer" and k in ways:
                h = fill(ways[k], how, args.min_frame)
            if h.sum() >= args.min_pixels:
                read[k] = answers[NAMES[int(reader.log_probs(h[None]).argmax())]]
        for k, e in enumerate(eps):
            e.scores = vqa[k]
            if k in read and e.row in OWN:
                e.scores = np.full_like(vqa[k], -1e9)
                e.scores[read[k]] = 0.0
        agg = aggregate(eps, types)
        cells = []
        for r in rows:
            acc = " / ".join(f"{100 * agg['rows'][r][s]['accuracy']:.1f}" for s in spawns)
            col = [k for k, e in enumerate(eps) if e.row == r and k in hists]
            share = " / ".join(
                f"{100 * np.mean([k in read for k in col if eps[k].spawn == s]):.0f}"
                for s in spawns
            )
            cells.append(f"{r} {acc} (read {share}%)")
        print(f"{how:7s} " + " | ".join(cells))

    print(f"accuracy {' / '.join(spawns)}, all questions; the paper's VQA for the rest")
    for how in ["answer", *args.ways.split(",")]:
        table(how)


if __name__ == "__main__":
    main()
