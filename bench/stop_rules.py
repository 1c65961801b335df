"""Two more answer-aware stops, measured offline on ``bench/answer_stop.py --save`` pickles.

Usage (from the repository root, after `make demo` or `make test` made .venv, with the two
halves of val recorded by `answer_stop.py --row Modular-CNN --colour-answerer --save`):

    .venv/bin/python bench/stop_rules.py --load as0_27.pkl --check as27_67.pkl

Both start from the row Modular-CNN+AnswerStop's rule (`eqa.rollout.answer_stop`: from the
70th prefix, the answer's probability >= 0.7 and the same for the 5 prefixes before) and ask
whether a stop the agent could make on what it knows buys the stops from T-50 that it lacks:

- ``later``: a second, looser rule beside it, from a later prefix A2 (the answer the same over
  S2 prefixes, its probability at least C2), for every A2 x C2 x S2 of the options;
- ``paper``: the rule read off the paper's VQA instead (colours read as for the headline
  answerer, the paper's VQA for the rest: what ``eqa eval nav --colour-answerer`` answers
  with), the episode then answered by vqa-nav as before, or by that answerer itself; and the
  row's rule or, beside it, the paper's answer settled over S prefixes (5, 10) where vqa-nav
  gives the same answer there ("agree");
- ``learned``: a logistic regression that predicts, per prefix, whether the answer given there
  is right, from what the agent knows at that prefix (the answer's probability, margin and
  entropy, how many prefixes it has held, the prefix's index, whether the colour reader
  answered there and over the last 10, whether vqa-nav agrees, the question's type), fit on
  ``--load``'s episodes from prefix 40 on; the stop is the first prefix from A on whose
  predicted chance reaches a threshold.

Every line is printed for the episodes the rule was chosen on (``fit``) and for ``--check``'s
(``check``, held out), with the paired difference to the navigator's own stops as in
``answer_stop.py``. The spawn is never a feature: the agent does not know it. One core.
"""

from __future__ import annotations

import argparse
import pickle

import numpy as np
import torch

from answer_stop import ends, fires, report
from eqa.rollout import answer_stop as rule

ANSWERER = "colour"  # the headline answerer (colours off the pixels, vqa-nav for the rest)
TYPES = ("color", "color_room", "location", "preposition")
FIT_FROM = 40  # prefixes before this are not fit (no rule stops there)


def features(e: dict) -> np.ndarray:
    """Per prefix of episode ``e``: what the agent knows there (see the module's docstring)."""
    p = e["probs"][ANSWERER].astype(np.float32)
    nav = e["probs"]["nav"].astype(np.float32)
    named, top = p.argmax(1), p.max(1)
    two = np.sort(p, 1)[:, -2:]
    entropy = -(p * np.log(p + 1e-6)).sum(1)
    held = np.ones(len(p))
    for t in range(1, len(p)):
        held[t] = held[t - 1] + 1 if named[t] == named[t - 1] else 1
    read = e["read"].astype(np.float32)
    recent = np.array([read[max(0, t - 9) : t + 1].mean() for t in range(len(p))])
    kind = np.zeros((len(p), len(TYPES)), np.float32)
    kind[:, TYPES.index(e["type"])] = 1
    agree = nav.argmax(1) == named
    steps = np.arange(1, len(p) + 1) / 100
    cols = [top, two[:, 1] - two[:, 0], entropy, np.minimum(held, 30) / 30, np.log(held),
            steps, read, recent, agree, nav.max(1)]  # fmt: skip
    return np.concatenate([np.stack(cols, 1), kind, kind * top[:, None]], 1).astype(np.float32)


def fit(episodes: list[dict], seed: int = 0):
    """A logistic regression of "the answer at this prefix is right": chance(e) per prefix."""
    torch.manual_seed(seed)
    xs, ys = [], []
    for e in episodes:
        n = min(e["own"], len(e["dist"]))
        xs.append(features(e)[FIT_FROM - 1 : n])
        ys.append(e["probs"][ANSWERER].argmax(1)[FIT_FROM - 1 : n] == e["answer"])
    x, y = torch.from_numpy(np.concatenate(xs)), torch.from_numpy(np.concatenate(ys)).float()
    mu, sd = x.mean(0), x.std(0) + 1e-6
    lin = torch.nn.Linear(x.shape[1], 1)
    opt = torch.optim.LBFGS(lin.parameters(), max_iter=200)

    def loss():
        opt.zero_grad()
        z = lin((x - mu) / sd)[:, 0]
        out = torch.nn.functional.binary_cross_entropy_with_logits(z, y)
        out = out + 1e-3 * (lin.weight**2).sum()
        out.backward()
        return out

    opt.step(loss)

    @torch.no_grad()
    def chance(e: dict) -> np.ndarray:
        return torch.sigmoid(lin((torch.from_numpy(features(e)) - mu) / sd)[:, 0]).numpy()

    return chance


def with_paper(e: dict) -> None:
    """Add ``probs["paper-colour"]``: the colour reader's where it reads, the paper's VQA's else."""
    mixed = e["probs"]["paper"].astype(np.float32)
    mixed[e["read"]] = e["probs"][ANSWERER].astype(np.float32)[e["read"]]
    e["probs"]["paper-colour"] = mixed


def headline(e: dict, t: int) -> bool:
    """Modular-CNN+AnswerStop's own rule at prefix ``t``."""
    return fires(e, ANSWERER, t, rule.CONFIDENCE, rule.AFTER, stable=rule.STABLE)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--load", nargs="+", required=True, help="pickles the rules are chosen on")
    ap.add_argument("--check", nargs="+", required=True, help="held-out pickles")
    ap.add_argument("--later", type=int, nargs="+", default=[80, 90], help="A2")
    ap.add_argument("--later-confidence", type=float, nargs="+", default=[0.0, 0.5], help="C2")
    ap.add_argument("--later-stable", type=int, nargs="+", default=[10, 20], help="S2")
    ap.add_argument("--after", type=int, nargs="+", default=[50, 60, 70], help="learned: A")
    ap.add_argument("--threshold", type=float, nargs="+", default=[0.5, 0.6, 0.7])
    args = ap.parse_args()
    sets = {}
    for name, paths in (("fit", args.load), ("check", args.check)):
        sets[name] = [e for path in paths for e in pickle.load(open(path, "rb"))]
    own = {k: ends(v, ANSWERER, lambda e, t: False) for k, v in sets.items()}
    for k, v in sets.items():
        report(f"{k}: the navigator's own stop", own[k])
        report(f"{k}: AnswerStop", ends(v, ANSWERER, headline), own[k])
    for a2 in args.later:
        for c2 in args.later_confidence:
            for s2 in args.later_stable:

                def later(e, t, a=a2, c=c2, s=s2):
                    return headline(e, t) or fires(e, ANSWERER, t, c, a, stable=s)

                for k, v in sets.items():
                    cells = ends(v, ANSWERER, later)
                    report(f"{k}: + p >= {c2}, same {s2}, from {a2}", cells, own[k])
    paper = lambda e, t: fires(e, "paper-colour", t, rule.CONFIDENCE, rule.AFTER,  # noqa: E731
                               stable=rule.STABLE)  # fmt: skip
    for k, v in sets.items():
        for e in v:
            with_paper(e)
        report(f"{k}: AnswerStop on the paper's", ends(v, ANSWERER, paper), own[k])
        mine = ends(v, "paper-colour", lambda e, t: False)
        report(f"{k}: paper's, own stop", mine)
        report(f"{k}: paper's, AnswerStop on it", ends(v, "paper-colour", paper), mine)
        for st in (5, 10):

            def agree(e, t, st=st):
                if headline(e, t):
                    return True
                if not fires(e, "paper-colour", t, rule.CONFIDENCE, rule.AFTER, stable=st):
                    return False
                now = e["probs"]
                return now[ANSWERER][t - 1].argmax() == now["paper-colour"][t - 1].argmax()

            report(f"{k}: + paper's over {st}, agree", ends(v, ANSWERER, agree), own[k])
    chance = fit(sets["fit"])
    cached = {id(e): chance(e) for v in sets.values() for e in v}
    for after in args.after:
        for thr in args.threshold:
            learned = lambda e, t, a=after, c=thr: t >= a and cached[id(e)][t - 1] >= c  # noqa: E731
            for k, v in sets.items():
                report(f"{k}: learned >= {thr} from {after}", ends(v, ANSWERER, learned), own[k])


if __name__ == "__main__":
    main()
