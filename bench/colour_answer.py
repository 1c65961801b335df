"""Colour questions answered from the object's own pixels, as the perception network masks them.

Usage (from the repository root, after `make demo` or `make test` made .venv):

    .venv/bin/python bench/colour_answer.py --data D --houses 0:27 \
        --rows Modular-CNN,LSTM+Q-PPO+Look,Forward-only,ShortestPath+VQA

A colour question ("what color is the sofa?", "... in the bedroom?") asks for the colour of an
object the agent may have in view. Instead of the VQA's answer from the CNN's features, this
answerer takes the pixels of the 5 answer frames that the modular navigator's perception network
gives the question's category (by default the weak target, probability 0.2; ``--mask target``:
``--confidence``, 0.5) and names their colour with :mod:`eqa.rollout.colour`'s reader (fit on
the target's true pixels in the train houses' expert views; ``--fit-on net``: a regression fit
here on the network's own masks of those views). Where the frames hold fewer than
``--min-pixels`` such pixels it keeps the VQA's answer. ``eqa eval nav --colour-answerer`` is the
default variant.

Prints (for ``--fit-on net``) the classifier's accuracy on held-out train houses, then per row
and spawn of the val houses ``A:B`` the accuracy over all questions with the VQA alone and with
colours answered so (and with ``--nav-vqa``, the same for that answerer), the accuracy on colour
questions alone, and the share of colour episodes whose frames were masked enough to answer.
One core.
"""

from __future__ import annotations

import pickle
import time
from pathlib import Path

import numpy as np
import torch

from eqa.evaluate.nav import aggregate
from eqa.house.catalog import SEMANTIC_ID
from eqa.models.checkpoint import load_answerer, load_perception
from eqa.models.cnn import Encoder
from eqa.models.vqa import predict_answers
from eqa.rollout import colour
from eqa.rollout.colour import COLOUR_TYPES, NAMES, features, histogram
from eqa.rollout.episodes import HouseJob, render_poses
from eqa.rollout.modular import PERCEPTION_CKPT, CnnPerception, question_category
from eqa.train.vqa_nav import stack_episodes
from modular_common import parser, val_houses, worker

LEARNED = {"LSTM+Q-PPO": "lstm-q-ppo", "LSTM+Q-PPO+Look": "lstm-q-ppo", "LSTM+Q": "lstm-q"}
MASKS = ("target", "weak")


def fit(x: torch.Tensor, y: torch.Tensor, steps: int = 600) -> torch.nn.Linear:
    """A multinomial logistic regression, full-batch Adam with a little weight decay (the
    network's-mask variant; the true-pixel one is eqa.rollout.colour's own fit)."""
    torch.manual_seed(0)
    lin = torch.nn.Linear(x.shape[1], len(NAMES))
    opt = torch.optim.Adam(lin.parameters(), lr=0.05, weight_decay=1e-4)
    for _ in range(steps):
        opt.zero_grad()
        torch.nn.functional.cross_entropy(lin(x), y).backward()
        opt.step()
    return lin


def hist(frames: list, mask: np.ndarray) -> np.ndarray:
    """:func:`eqa.rollout.colour.histogram` of frames (render results)."""
    return histogram(np.stack([f.rgb for f in frames]), mask)


def main() -> None:
    ap = parser(__doc__, "0:27")
    ap.add_argument("--rows", default="Modular-CNN,LSTM+Q-PPO+Look,Forward-only")
    ap.add_argument("--spawns", default="T10,T30,T50")
    ap.add_argument("--train-houses", type=int, default=150, help="train houses to fit on")
    ap.add_argument("--min-pixels", type=int, default=12)
    ap.add_argument("--confidence", type=float, default=0.5, help="a pixel's category probability")
    ap.add_argument(
        "--mask",
        choices=MASKS,
        default="weak",
        help="the pixels read: the target (--confidence) or the weak target (probability 0.2)",
    )
    ap.add_argument("--nav-vqa", help="a vqa-nav.pt: the same episodes answered by it too")
    ap.add_argument(
        "--fit-on",
        choices=("net", "true"),
        default="true",
        help="fit on the network's mask of the category, or the target object's true pixels",
    )
    ap.add_argument("--save", help="pickle the val episodes and their histograms here")
    ap.add_argument("--load", help="... and read them back instead of rolling out")
    args = ap.parse_args()
    rows = args.rows.split(",")
    navs = {r: str(Path(args.ckpt) / f"nav_{LEARNED[r]}.pt") for r in rows if r in LEARNED}
    w = worker(args, navs)
    ds = w.dataset
    answers = ds["vocab"]["answers"]
    net = CnnPerception(load_perception(Path(args.ckpt) / PERCEPTION_CKPT), args.confidence)

    # 1. the colour reader: eqa.rollout.colour's (true pixels), or one fit here on the
    # network's masks of the expert's last views of train colour questions (each of the last 10
    # poses alone, and the last 5 together, as the answerer reads them)
    t0 = time.perf_counter()
    if args.fit_on == "true":
        reader = colour.object_colours(args.data, ds, w.size)
        print(f"eqa.rollout.colour's reader ({time.perf_counter() - t0:.0f} s)")

        def name(h: np.ndarray) -> str:
            return NAMES[int(reader.log_probs(h[None]).argmax())]
    else:
        xs, ys, groups = [], [], []
        for hid in sorted(ds["splits"]["train"])[: args.train_houses]:
            qs = [q for q in ds["questions"].get(hid, []) if q["type"] in COLOUR_TYPES]
            if not qs:
                continue
            w.renderer.load(w.house(hid)[3])
            for q in qs:
                cat = SEMANTIC_ID[question_category(q["program"])]
                frames = render_poses(w.renderer, q["expert"]["poses"][-10:], depth=False)
                mask = net(frames, [cat] * len(frames))[1 if args.mask == "target" else 4]
                per = [hist([f], m[None]) for f, m in zip(frames, mask, strict=True)]
                for h in [*per, np.sum(per[-5:], axis=0)]:
                    if h.sum() >= args.min_pixels:
                        xs.append(h)
                        ys.append(NAMES.index(q["answer"]))
                        groups.append(hid)
        x, y = features(np.stack(xs)), torch.tensor(ys)
        held = np.isin(groups, sorted(set(groups))[::5])  # every fifth house held out
        lin = fit(x[~held], y[~held])
        with torch.no_grad():
            acc = (lin(x[held]).argmax(1) == y[held]).float().mean().item()
        lin = fit(x, y)
        print(
            f"fit on {len(xs)} masked views of {len(set(groups))} train houses"
            f" ({time.perf_counter() - t0:.0f} s); held-out houses' accuracy {100 * acc:.1f}%"
        )

        def name(h: np.ndarray) -> str:
            with torch.no_grad():
                return NAMES[int(lin(features(h[None])).argmax())]

    # 2. val episodes, answered both ways
    nav = None
    if args.nav_vqa:
        nav = load_answerer(args.nav_vqa, ds, Encoder.feature_dim(w.size), kind="vqa-nav")[0]
    by_id = {q["id"]: q for qs in ds["questions"].values() for q in qs}
    types = {q: by_id[q]["type"] for q in by_id}
    eps, hists = [], {}  # the answer frames' masked histogram per colour episode (index)
    t0 = time.perf_counter()
    if args.load:
        with open(args.load, "rb") as f:
            eps, hists, nav_scores = pickle.load(f)
    for hid in val_houses(ds, args.houses) if not args.load else []:
        qs = [q["id"] for q in ds["questions"].get(hid, [])]
        if not qs:
            continue
        got = w.run_house(HouseJob(hid, qs, args.spawns.split(","), rows, record=nav is not None))
        for e in got[0]:
            q = by_id[e.question]
            if q["type"] in COLOUR_TYPES and e.answer_poses:
                frames = render_poses(w.renderer, e.answer_poses, depth=False)
                cat = SEMANTIC_ID[question_category(q["program"])]
                out = net(frames, [cat] * len(frames))
                hists[len(eps)] = (hist(frames, out[1]), hist(frames, out[4]))
            eps.append(e)
    print(f"val houses {args.houses}: {len(eps)} episodes ({time.perf_counter() - t0:.0f} s)")
    if nav is not None and not args.load:
        stacks = stack_episodes(eps)
        with torch.no_grad():
            nav_scores = np.asarray(predict_answers(nav, stacks["tokens"], stacks["frames"]))
    if args.save:
        for e in eps:
            e.record = {}
        with open(args.save, "wb") as f:
            pickle.dump((eps, hists, nav_scores if nav is not None else None), f)
    read = {}  # episode -> the colour's answer index
    for k, both in hists.items():
        h = both[MASKS.index(args.mask)]
        if h.sum() >= args.min_pixels:
            read[id(eps[k])] = answers[name(h)]
    answerers = [("paper VQA", [e.scores for e in eps])]
    if nav is not None:
        answerers.append((args.nav_vqa, list(nav_scores)))
    for name, scores in answerers:
        print(f"answered by {name}:")
        for e, s in zip(eps, scores, strict=True):
            e.scores = np.asarray(s)
        before = aggregate(eps, types)
        for e in eps:
            if id(e) in read:
                e.scores = np.full_like(e.scores, -1e9)
                e.scores[read[id(e)]] = 0.0
        after = aggregate(eps, types)
        for r in rows:
            cells = []
            for sp in args.spawns.split(","):
                mine = [e for e in eps if e.row == r and e.spawn == sp]
                col = [e for e in mine if types[e.question] in COLOUR_TYPES]
                share = np.mean([id(e) in read for e in col]) if col else float("nan")
                acc = [100 * t["rows"][r][sp]["accuracy"] for t in (before, after)]
                per = [
                    "/".join(
                        f"{100 * t['by_type'][r][c][sp]['accuracy']:.0f}" for c in COLOUR_TYPES
                    )
                    for t in (before, after)
                ]
                cells.append(
                    f"{sp}: {acc[0]:.1f} -> {acc[1]:.1f} (colour {per[0]} -> {per[1]},"
                    f" masked {100 * share:.0f}%)"
                )
            print(f"  {r:18s} " + "  ".join(cells))


if __name__ == "__main__":
    main()
