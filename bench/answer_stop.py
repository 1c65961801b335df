"""Answer-aware stopping, measured offline: stop a navigator once its answerer is confident.

Usage (from the repository root, after `make demo` or `make test` made .venv):

    .venv/bin/python bench/answer_stop.py --row Modular-CNN --houses 0:27 --save /tmp/as.pkl
    .venv/bin/python bench/answer_stop.py --load /tmp/as.pkl --after 0 40 --confidence 0.7 0.8

Runs a modular row (or Forward-only, for comparison) on the houses ``A:B`` of the sorted val
split (T-10 / T-30 / T-50), then answers every prefix of every episode ("had the agent stopped
after t actions") from that prefix's last 5 frames (expert frames before the spawn fill in, as
in the runner), with the paper's VQA and with ``--nav-vqa``. A rule "stop at the first t >=
AFTER where the answerer's top probability reaches CONFIDENCE, else where the navigator ended"
changes nothing before its stop, so its accuracy, d_T and %stop are exact without new
rollouts. ``--save`` keeps the answers per prefix; ``--load`` evaluates rules on them. Prints
one line per rule and answerer, and the share of episodes that some prefix answers right (an
upper bound no rule reaches; a guess that changes along the episode lifts it too).
With ``--colour-answerer`` a third answerer, ``colour``, is recorded: the headline one of ``eqa
eval nav --colour-answerer --nav-answerer``, colour questions read off the object's pixels as
the perception network masks them in the prefix's answer frames, or where those show too few,
every 2nd pose of the prefix's way back from its end, and ``--nav-vqa`` for the rest (and where
the colour reader has too few pixels). Its confidence is the colour reader's top probability
where it answers; ``--read-confidence`` gives those answers thresholds of their own, crossed
with ``--confidence`` (or never) for the VQA's. ``--stable S`` adds rules that also ask the
answer to be that of each of the S prefixes before (an answer that has stopped changing).
Each rule's line gives the accuracy's paired difference to the navigator's own stops (points,
95% bootstrap interval); ``--load`` of several pickles pools them (houses 0:27 and 27:67
together are the whole val split). One process, one core.
"""

from __future__ import annotations

import pickle
import time
from collections import defaultdict

import numpy as np
import torch

from eqa.house.catalog import SEMANTIC_ID
from eqa.metrics import bootstrap_ci
from eqa.models.checkpoint import load_answerer
from eqa.models.cnn import Encoder
from eqa.models.nav import N_FRAMES
from eqa.params import AGENT
from eqa.questions.vocab import question_tokens
from eqa.rollout.colour import COLOUR_TYPES, MIN_PIXELS, WAY_STRIDE, histogram, object_colours
from eqa.rollout.episodes import FeatureCache, HouseJob, answer_poses, pose_key, spawn_index
from eqa.rollout.modular import MODULAR_ROWS, question_category
from eqa.sim.render import render_poses
from modular_common import parser, val_houses, worker

SPAWNS = ("T10", "T30", "T50")
ANSWERERS = ("paper", "nav")


def colour_probs(w, q, e, start: int, windows: list, nav: np.ndarray, reader) -> tuple:
    """Per prefix: the colour answerer's probabilities, and whether the colour reader answered.

    ``nav``: the nav answerer's probabilities per prefix (kept where the reader has too few
    pixels, and for questions other than colour ones).
    """
    probs, read = nav.astype(np.float32).copy(), np.zeros(len(windows), bool)
    name = question_category(q["program"])
    if q["type"] not in COLOUR_TYPES or name not in SEMANTIC_ID:
        return probs, read
    cat, net = SEMANTIC_ID[name], w.perception("Modular-CNN")
    poses = list({pose_key(p): p for fr in windows for p in fr} | {pose_key(p): p for p in e.poses})
    hists = {}
    for i in range(0, len(poses), 50):
        views = render_poses(w.renderer, poses[i : i + 50], depth=False)
        weak = net(views, [cat] * len(views))[4]
        for p, v, m in zip(poses[i : i + 50], views, weak, strict=True):
            hists[pose_key(p)] = histogram(v.rgb[None], m[None])
    answers = w.dataset["vocab"]["answers"]
    way = [hists[pose_key(p)] for p in e.poses]
    for t, fr in enumerate(windows, start=1):
        h = np.sum([hists[pose_key(p)] for p in fr], 0)
        if h.sum() < MIN_PIXELS:
            # As the runner reads it: a stop repeats the last pose, and the way starts there.
            ran_out = t == len(e.poses) and not e.stopped
            seq = way[:t] if ran_out else [*way[:t], way[t - 1]]
            h = np.sum(seq[::-1][::WAY_STRIDE], 0)
        if h.sum() >= MIN_PIXELS:
            sc = reader.answer_scores(h, answers, probs.shape[1])
            probs[t - 1] = np.exp(sc - np.logaddexp.reduce(sc))
            read[t - 1] = True
    return probs, read


def record(args) -> list[dict]:
    """Per episode: its end, distances, answer and both answerers' probabilities per prefix."""
    w = worker(args)
    ds = w.dataset
    nav = load_answerer(args.nav_vqa, ds, Encoder.feature_dim(w.size), kind="vqa-nav")[0]
    qv = ds["vocab"]["questions"]
    reader = object_colours(args.data, ds, w.size) if args.colour_answerer else None
    out, t0 = [], time.perf_counter()
    for hid in val_houses(ds, args.houses):
        by_id = {q["id"]: q for q in ds["questions"].get(hid, [])}
        eps = w.run_house(HouseJob(hid, list(by_id), list(SPAWNS), [args.row]))[0]
        feats = FeatureCache(w.renderer, w.encoder)  # the runner left this house's mesh loaded
        for e in eps:
            q = by_id[e.question]
            start = spawn_index(q, e.spawn)
            # Per prefix t, the poses the answerer would see had the agent stopped there.
            windows = [answer_poses(q, start, e.poses[:t]) for t in range(1, len(e.poses) + 1)]
            f = feats([p for fr in windows for p in fr]).reshape(len(windows), N_FRAMES, -1)
            tok = torch.from_numpy(question_tokens([q["question"]] * len(windows), qv))
            with torch.no_grad():
                probs = {
                    "paper": w.vqa(tok, f)[0].softmax(-1).numpy().astype(np.float16),
                    "nav": nav(tok, f)[0].softmax(-1).numpy().astype(np.float16),
                }
            read = None
            if reader is not None:
                p, read = colour_probs(w, q, e, start, windows, probs["nav"], reader)
                probs["colour"] = p.astype(np.float16)
            out.append({
                "spawn": e.spawn,
                "own": len(e.poses) - 1 if e.stopped else len(e.poses),  # prefix it ended with
                "stopped": e.stopped,
                "dist": np.asarray(e.distances, np.float32),
                "answer": ds["vocab"]["answers"][q["answer"]],
                "probs": probs,
                "read": read,
                "type": q["type"],
            })  # fmt: skip
        print(f"{hid}: {len(out)} episodes, {time.perf_counter() - t0:.0f} s", flush=True)
    return out


def ends(episodes: list[dict], answerer: str, fires) -> dict:
    """Per spawn, per episode: (right, d_T, stopped, actions) where a rule stops them.

    ``fires(e, t)``: whether the rule stops episode ``e`` at prefix ``t`` (1-based). The first
    such prefix from 1 to the navigator's own end (at most the action budget) ends the episode;
    where none does, its own end stands.
    """
    res = defaultdict(list)
    for e in episodes:
        named = e["probs"][answerer].argmax(1)
        end, stopped = e["own"], e["stopped"]
        # Stopping at prefix t takes t actions (t - 1 moves, then the stop): at most the budget.
        for t in range(1, min(e["own"], AGENT.max_actions) + 1):
            if fires(e, t):
                if t < e["own"] or not stopped:
                    end, stopped = t, True
                break
        right = float(named[end - 1] == e["answer"])
        res[e["spawn"]].append((right, float(e["dist"][end - 1]), float(stopped), end))
    return {sp: np.array(v) for sp, v in sorted(res.items())}


def outcomes(
    episodes: list[dict],
    answerer: str,
    confidence: float,
    after: int,
    read_confidence=None,
    stable: int = 0,
) -> dict:
    """:func:`ends` under the rule "from ``after`` on, top probability >= ``confidence``".

    ``confidence`` > 1: never (the navigator's own stops). ``read_confidence``: the threshold
    for prefixes that the colour reader answers (the ``colour`` answerer), ``confidence`` then
    only for the others; None: ``confidence`` for all. ``stable``: the answer must also be the
    same as that of each of the ``stable`` prefixes before.
    """
    return ends(episodes, answerer, lambda e, t: fires(e, answerer, t, confidence, after,
                                                        read_confidence, stable))  # fmt: skip


def fires(e: dict, answerer: str, t: int, confidence, after, read_confidence=None, stable=0):
    """Whether :func:`outcomes`' rule stops episode ``e`` at prefix ``t``."""
    if t < max(1, after, stable + 1):
        return False
    p = e["probs"][answerer][t - 1 - stable : t].astype(np.float32)
    thr = read_confidence if read_confidence is not None and e["read"][t - 1] else confidence
    return bool(p[-1].max() >= thr and (p.argmax(1) == p[-1].argmax()).all())


def report(label: str, cells: dict, own: dict | None = None) -> None:
    """One line: accuracy, d_T, %stop and mean actions per spawn.

    With ``own`` (the navigator's own stops), the accuracy's paired difference to it in
    points, with its 95% bootstrap interval.
    """
    parts = []
    for sp, v in cells.items():
        a, d, s, n = v.mean(0)
        diff = ""
        if own is not None:
            dv = (v[:, 0] - own[sp][:, 0]) * 100
            lo, hi = bootstrap_ci(dv)
            diff = f" ({dv.mean():+.1f}, {lo:+.1f} to {hi:+.1f})"
        parts.append(f"{sp}: acc {a * 100:4.1f}{diff} dT {d:4.2f} stop {s * 100:3.0f} n {n:4.1f}")
    print(f"{label:34s} " + "  ".join(parts))


def main() -> None:
    ap = parser(__doc__, "0:27", rows=(*MODULAR_ROWS, "Forward-only"))
    ap.add_argument("--nav-vqa", default="src/eqa/checkpoints/cpu/vqa-nav.pt")
    ap.add_argument("--save", help="keep the per-prefix answers in this pickle")
    ap.add_argument(
        "--load", nargs="+", help="evaluate rules on --save pickles (pooled) instead of running"
    )
    ap.add_argument("--confidence", type=float, nargs="+", default=[0.7, 0.8, 0.9])
    ap.add_argument("--after", type=int, nargs="+", default=[0, 20, 40])
    ap.add_argument(
        "--stable",
        type=int,
        nargs="+",
        default=[0],
        help="rules also asking the answer to be that of the last S prefixes too",
    )
    ap.add_argument("--colour-answerer", action="store_true", help="record the colour answerer")
    ap.add_argument(
        "--read-confidence",
        type=float,
        nargs="+",
        help="colour answerer: thresholds for the colour reader's answers, crossed with "
        "--confidence (and never) for the others",
    )
    args = ap.parse_args()
    if args.load:
        episodes = []
        for path in args.load:
            with open(path, "rb") as f:
                episodes += pickle.load(f)
    else:
        episodes = record(args)
        if args.save:
            with open(args.save, "wb") as f:
                pickle.dump(episodes, f)
    print(f"{len(episodes)} episodes")
    for ans in [a for a in (*ANSWERERS, "colour") if a in episodes[0]["probs"]]:
        own = outcomes(episodes, ans, 2.0, 0)
        report(f"{ans}: the navigator's own stop", own)
        for after in args.after:
            for c in args.confidence:
                for k in args.stable:
                    cells = outcomes(episodes, ans, c, after, stable=k)
                    same = f", same {k}" if k else ""
                    report(f"{ans}: p >= {c}{same} from action {after}", cells, own)
            if ans == "colour" and args.read_confidence:
                for r in args.read_confidence:
                    for c in [*args.confidence, 2.0]:
                        rest = f"{c}" if c <= 1 else "never"
                        cells = outcomes(episodes, ans, c, after, read_confidence=r)
                        report(f"{ans}: read {r}, rest {rest}, from {after}", cells, own)
        best = defaultdict(list)
        for e in episodes:
            p = e["probs"][ans][: e["own"]]
            best[e["spawn"]].append(bool((p.argmax(1) == e["answer"]).any()))
        print(f"{ans}: some prefix right " + "  ".join(
            f"{sp}: {np.mean(v) * 100:.1f}" for sp, v in sorted(best.items())
        ))  # fmt: skip


if __name__ == "__main__":
    main()
