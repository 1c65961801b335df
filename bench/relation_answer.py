"""Preposition questions weighed by what the perception network marks beside the object.

Usage (from the repository root, after `make demo` or `make test` made .venv; VAL.pkl from
`bench/colour_answer.py --save VAL.pkl --nav-vqa src/eqa/checkpoints/cpu/vqa-nav.pt`, the same
--data and --houses):

    .venv/bin/python bench/relation_answer.py --data D --load VAL.pkl [--way] [--fit-houses 643]

``eqa eval nav --relation-answerer``'s rule (:mod:`eqa.rollout.relation`) on saved val
episodes: in each answer frame where the network marks the question's object, the pixels of
every other category in the relation's region near the object's depth are counted, and the
answerer's log-softmax gets ``beta * log(1 + count)`` per category. Variants, each with the
paper's VQA and with vqa-nav for the answerer:

- ``net``: the shipped rule, on the network's argmax (``--betas``; 0 is the answerer alone);
- ``true``: the same rule on the simulator's semantic render and depth (the rule's ceiling);
- ``soft``: the network's probabilities summed over the region instead of its argmax;
- ``way`` (``--way``): where no answer frame marks the object, every 2nd pose of the agent's
  way, back from the last (the colour answerer's memory);
- ``fit`` (``--fit-houses N``): a regression from the counts (shared, and per relation) to
  the answer, fit on the network's counts in the expert's last 10 views (each alone, and the
  last 5 together) of the first N train houses' preposition questions; its log-probabilities
  times ``--gammas`` are added where anything is counted.

Prints per variant what share of each row's episodes it reads, how often the answer is among
the counted categories and is the most counted, then the preposition accuracy per row and spawn
and what the change is worth over all of the row's questions. One core.
"""

from __future__ import annotations

import argparse
import pickle
import time
from pathlib import Path

import numpy as np
import torch

from eqa.house.catalog import SEMANTIC_ID
from eqa.models.checkpoint import SHIPPED, load_perception
from eqa.rollout import relation
from eqa.rollout.episodes import render_poses
from eqa.rollout.modular import (
    PERCEPTION_CKPT,
    CnnPerception,
    TruePerception,
    question_category,
    question_relation,
)
from modular_common import worker

ROWS = ("Modular-CNN", "LSTM+Q-PPO+Look", "Forward-only", "ShortestPath+VQA")
SPAWNS = ("T10", "T30", "T50")
K = max(SEMANTIC_ID.values()) + 1


def soft_counts(model, frames, depth, target, rel: str, cat: int) -> np.ndarray:
    """The network's class probabilities summed over the relation's region near the object."""
    with torch.inference_mode():
        rgb = torch.from_numpy(np.stack([f.rgb for f in frames])).permute(0, 3, 1, 2)
        prob = model(rgb.float().div_(255.0))["seg"].softmax(1).numpy()
    out = np.zeros(K)
    for d, t, p in zip(depth, target, prob, strict=True):
        if t.sum() < relation.MIN_TARGET:
            continue
        reg = relation.region(rel, t) & (np.abs(d - np.median(d[t])) < relation.DEPTH_GAP)
        out += p[:, reg].sum(1)[:K]
    out[cat] = 0
    for name in relation.STRUCTURE:
        out[SEMANTIC_ID[name]] = 0
    return out


class FitReader:
    """``fit``: multinomial regression from log(1 + counts), shared and per relation."""

    def __init__(self, cat_ids: np.ndarray):
        self.cat_ids = cat_ids
        self.lin: torch.nn.Linear | None = None

    def features(self, c: np.ndarray, rel: str) -> np.ndarray:
        x = np.log1p(c[self.cat_ids].astype(np.float32))
        out = np.zeros((len(relation.RELATIONS) + 1) * len(x), np.float32)
        j = 1 + relation.RELATIONS.index(rel)
        out[: len(x)] = x
        out[j * len(x) : (j + 1) * len(x)] = x
        return out

    @staticmethod
    def _fit(x: torch.Tensor, y: torch.Tensor, n: int) -> torch.nn.Linear:
        torch.manual_seed(0)
        m = torch.nn.Linear(x.shape[1], n)
        opt = torch.optim.Adam(m.parameters(), lr=0.05, weight_decay=1e-3)
        for _ in range(500):
            opt.zero_grad()
            torch.nn.functional.cross_entropy(m(x), y).backward()
            opt.step()
        return m

    def fit(self, w, ds, net, houses: int) -> None:
        t0 = time.perf_counter()
        xs, ys, groups = [], [], []
        for hid in sorted(ds["splits"]["train"])[:houses]:
            qs = [
                q for q in ds["questions"].get(hid, [])
                if q["type"] in relation.RELATION_TYPES and q["answer"] in SEMANTIC_ID
                and question_category(q["program"]) in SEMANTIC_ID
            ]  # fmt: skip
            if not qs:
                continue
            w.renderer.load(w.house(hid)[3])
            for q in qs:
                cat = SEMANTIC_ID[question_category(q["program"])]
                rel = question_relation(q["program"])
                frames = render_poses(w.renderer, q["expert"]["poses"][-10:], depth=False)
                depth, mask, _, labels, _ = net(frames, [cat] * len(frames))
                per = [
                    relation.neighbour_counts(depth[i : i + 1], mask[i : i + 1],
                                              labels[i : i + 1], rel, cat)
                    for i in range(len(frames))
                ]  # fmt: skip
                for c in [*per, np.sum(per[-5:], axis=0)]:
                    if c[self.cat_ids].sum() > 0:
                        xs.append(self.features(c, rel))
                        ys.append(int(np.flatnonzero(self.cat_ids == SEMANTIC_ID[q["answer"]])[0]))
                        groups.append(hid)
        x, y, g = torch.tensor(np.stack(xs)), torch.tensor(ys), np.array(groups)
        held = torch.from_numpy(np.isin(g, sorted(set(g))[::5]))  # every fifth house
        m = self._fit(x[~held], y[~held], len(self.cat_ids))
        with torch.no_grad():
            acc = (m(x[held]).argmax(1) == y[held]).float().mean().item()
        raw = (x[held][:, : len(self.cat_ids)].argmax(1) == y[held]).float().mean().item()
        self.lin = self._fit(x, y, len(self.cat_ids))
        print(
            f"fit on {len(y)} views of {len(set(g))} train houses ({time.perf_counter() - t0:.0f}"
            f" s): held-out houses' top-1 {100 * acc:.1f}% (the most-counted: {100 * raw:.1f}%)",
            flush=True,
        )

    def log_probs(self, c: np.ndarray, rel: str) -> np.ndarray:
        with torch.no_grad():
            z = self.lin(torch.from_numpy(self.features(c, rel)))
            return torch.log_softmax(z, 0).numpy()


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data", default="data/eqa-v1")
    ap.add_argument("--ckpt", default=str(SHIPPED))
    ap.add_argument("--load", action="append", required=True, help="colour_answer.py --save's")
    ap.add_argument("--betas", default="0,0.5,1,2,4,100")
    ap.add_argument("--way", action="store_true", help="also the 'way' variant")
    ap.add_argument("--fit-houses", type=int, default=0, help="also 'fit', on this many houses")
    ap.add_argument("--gammas", default="0.5,1,2,4", help="the fit reader's weights")
    args = ap.parse_args()
    w = worker(args)
    ds = w.dataset
    by_id = {q["id"]: q for qs in ds["questions"].values() for q in qs}
    house_of = {q["id"]: h for h, qs in ds["questions"].items() for q in qs}
    to_answer = relation.answer_ids(ds["vocab"]["answers"])
    cat_ids = np.flatnonzero(to_answer >= 0)
    net = CnnPerception(load_perception(Path(args.ckpt) / PERCEPTION_CKPT), 0.5)
    true = TruePerception()
    reader = FitReader(cat_ids)
    if args.fit_houses:
        reader.fit(w, ds, net, args.fit_houses)
    eps, paper, nav = [], [], []
    for path in args.load:
        with open(path, "rb") as f:
            e, _, n = pickle.load(f)
        eps += e
        paper += [np.asarray(x.scores) for x in e]
        nav += list(n)
    total: dict[tuple[str, str], int] = {}  # (row, spawn) -> questions
    for e in eps:
        total[(e.row, e.spawn)] = total.get((e.row, e.spawn), 0) + 1
    todo = [
        i for i, e in enumerate(eps)
        if e.row in ROWS and by_id[e.question]["type"] in relation.RELATION_TYPES
        and e.answer_poses and question_category(by_id[e.question]["program"]) in SEMANTIC_ID
    ]  # fmt: skip
    todo.sort(key=lambda i: house_of[eps[i].question])
    names = ["net", "true", "soft"] + (["way"] if args.way else [])
    got: dict[str, dict[int, np.ndarray]] = {n: {} for n in names}
    loaded, t0 = None, time.perf_counter()
    for n, i in enumerate(todo):
        e = eps[i]
        q = by_id[e.question]
        if house_of[e.question] != loaded:
            loaded = house_of[e.question]
            w.renderer.load(w.house(loaded)[3])
        cat = SEMANTIC_ID[question_category(q["program"])]
        rel = question_relation(q["program"])
        frames = render_poses(w.renderer, e.answer_poses, semantic=True, depth=True)
        depth, mask, _, labels, _ = net(frames, [cat] * len(frames))
        got["net"][i] = relation.neighbour_counts(depth, mask, labels, rel, cat)
        got["soft"][i] = soft_counts(net.model, frames, depth, mask, rel, cat)
        td, tm, _, tl, _ = true(frames, [cat] * len(frames))
        got["true"][i] = relation.neighbour_counts(td, tm, tl, rel, cat)
        if args.way:
            c = got["net"][i].copy()
            if not (mask.reshape(len(mask), -1).sum(1) >= relation.MIN_TARGET).any():
                if e.row != "ShortestPath+VQA":
                    way = e.poses[::-1][::2]
                    for j in range(0, len(way), 50):
                        vs = render_poses(w.renderer, way[j : j + 50], depth=False)
                        dw, mw, _, lw, _ = net(vs, [cat] * len(vs))
                        c += relation.neighbour_counts(dw, mw, lw, rel, cat)
            got["way"][i] = c
        if n % 500 == 0:
            print(f"  {n}/{len(todo)} episodes ({time.perf_counter() - t0:.0f} s)", flush=True)
    print(f"{len(todo)} preposition episodes read ({time.perf_counter() - t0:.0f} s)")

    for name in names:
        cells = []
        for row in ROWS:
            mine = [i for i in todo if eps[i].row == row]
            read = [i for i in mine if got[name][i][cat_ids].sum() > 0]
            hit = [i for i in read if eps[i].answer in set(to_answer[got[name][i] > 0])]
            top = [
                i for i in read
                if to_answer[int(np.argmax(np.where(to_answer >= 0, got[name][i], -1)))]
                == eps[i].answer
            ]  # fmt: skip
            n_read = max(1, len(read))
            cells.append(
                f"{row} read {100 * len(read) / len(mine):.0f}%, answer counted"
                f" {100 * len(hit) / n_read:.0f}%, top {100 * len(top) / n_read:.0f}%"
            )
        print(f"{name}: " + " | ".join(cells))

    def report(label: str, base: list, fused) -> None:
        cells = []
        for row in ROWS:
            accs, deltas = [], []
            for sp in SPAWNS:
                mine = [i for i in todo if eps[i].row == row and eps[i].spawn == sp]
                ok0 = sum(int(np.argmax(base[i])) == eps[i].answer for i in mine)
                ok = sum(int(np.argmax(fused(i))) == eps[i].answer for i in mine)
                accs.append(100 * ok / max(1, len(mine)))
                deltas.append(100 * (ok - ok0) / total[(row, sp)])
            cells.append(
                f"{row} {' / '.join(f'{a:.1f}' for a in accs)}"
                f" [{' / '.join(f'{d:+.1f}' for d in deltas)}]"
            )
        print(f"  {label}: " + " | ".join(cells), flush=True)

    for answerer, base in (("paper VQA", paper), ("vqa-nav", nav)):
        for name in names:
            print(f"== {answerer}, {name}: preposition accuracy T-10 / T-30 / T-50"
                  " [all questions' change, points]")  # fmt: skip
            for beta in map(float, args.betas.split(",")):
                report(
                    f"beta {beta:5g}",
                    base,
                    lambda i, b=beta, n=name, s=base: relation.fused_scores(
                        s[i], got[n][i], to_answer, b
                    ),
                )
        if reader.lin is None:
            continue
        print(f"== {answerer}, fit: preposition accuracy T-10 / T-30 / T-50 [all questions']")

        def fit_fused(i: int, gamma: float, base: list = base) -> np.ndarray:
            s = relation.fused_scores(base[i], np.zeros(K, np.int64), to_answer, 0.0)
            c = got["net"][i]
            if c[cat_ids].sum() > 0:
                rel = question_relation(by_id[eps[i].question]["program"])
                s[np.setdiff1d(np.arange(len(s)), to_answer[cat_ids])] -= 1e3
                s[to_answer[cat_ids]] += gamma * reader.log_probs(c, rel)
            return s

        for gamma in map(float, args.gammas.split(",")):
            report(f"gamma {gamma:4g}", base, lambda i, g=gamma: fit_fused(i, g))


if __name__ == "__main__":
    main()
