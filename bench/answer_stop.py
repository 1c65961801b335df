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
One process, one core.
"""

from __future__ import annotations

import pickle
import time
from collections import defaultdict

import numpy as np
import torch

from eqa.models.checkpoint import load_answerer
from eqa.models.cnn import Encoder
from eqa.models.nav import N_FRAMES
from eqa.params import AGENT
from eqa.questions.vocab import question_tokens
from eqa.rollout.episodes import FeatureCache, HouseJob, answer_poses, spawn_index
from eqa.rollout.modular import MODULAR_ROWS
from modular_common import parser, val_houses, worker

SPAWNS = ("T10", "T30", "T50")
ANSWERERS = ("paper", "nav")


def record(args) -> list[dict]:
    """Per episode: its end, distances, answer and both answerers' probabilities per prefix."""
    w = worker(args)
    ds = w.dataset
    nav = load_answerer(args.nav_vqa, ds, Encoder.feature_dim(w.size), kind="vqa-nav")[0]
    qv = ds["vocab"]["questions"]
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
            out.append({
                "spawn": e.spawn,
                "own": len(e.poses) - 1 if e.stopped else len(e.poses),  # prefix it ended with
                "stopped": e.stopped,
                "dist": np.asarray(e.distances, np.float32),
                "answer": ds["vocab"]["answers"][q["answer"]],
                "probs": probs,
            })  # fmt: skip
        print(f"{hid}: {len(out)} episodes, {time.perf_counter() - t0:.0f} s", flush=True)
    return out


def evaluate(episodes: list[dict], answerer: str, confidence: float, after: int) -> dict:
    """Per spawn: accuracy, d_T, %stop and actions under a rule (confidence > 1: none)."""
    res = defaultdict(list)
    for e in episodes:
        p = e["probs"][answerer].astype(np.float32)
        end, stopped = e["own"], e["stopped"]
        top = p.max(1)
        # Stopping at prefix t takes t actions (t - 1 moves, then the stop): at most the budget.
        for t in range(max(1, after), min(e["own"], AGENT.max_actions) + 1):
            if top[t - 1] >= confidence:
                if t < e["own"] or not stopped:
                    end, stopped = t, True
                break
        right = float(np.argmax(p[end - 1]) == e["answer"])
        res[e["spawn"]].append((right, float(e["dist"][end - 1]), float(stopped), end))
    return {sp: np.mean(np.array(v), 0) for sp, v in sorted(res.items())}


def report(label: str, cells: dict) -> None:
    """One line: accuracy, d_T, %stop and mean actions per spawn."""
    print(f"{label:34s}" + "  ".join(
        f"{sp}: acc {a * 100:4.1f} dT {d:4.2f} stop {s * 100:3.0f} n {n:4.1f}"
        for sp, (a, d, s, n) in cells.items()
    ))  # fmt: skip


def main() -> None:
    ap = parser(__doc__, "0:27", rows=(*MODULAR_ROWS, "Forward-only"))
    ap.add_argument("--nav-vqa", default="src/eqa/checkpoints/cpu/vqa-nav.pt")
    ap.add_argument("--save", help="keep the per-prefix answers in this pickle")
    ap.add_argument("--load", help="evaluate rules on a --save pickle instead of running")
    ap.add_argument("--confidence", type=float, nargs="+", default=[0.7, 0.8, 0.9])
    ap.add_argument("--after", type=int, nargs="+", default=[0, 20, 40])
    args = ap.parse_args()
    if args.load:
        with open(args.load, "rb") as f:
            episodes = pickle.load(f)
    else:
        episodes = record(args)
        if args.save:
            with open(args.save, "wb") as f:
                pickle.dump(episodes, f)
    print(f"{len(episodes)} episodes")
    for ans in ANSWERERS:
        report(f"{ans}: the navigator's own stop", evaluate(episodes, ans, 2.0, 0))
        for after in args.after:
            for c in args.confidence:
                report(f"{ans}: p >= {c} from action {after}", evaluate(episodes, ans, c, after))
        best = defaultdict(list)
        for e in episodes:
            p = e["probs"][ans][: e["own"]]
            best[e["spawn"]].append(bool((p.argmax(1) == e["answer"]).any()))
        print(f"{ans}: some prefix right " + "  ".join(
            f"{sp}: {np.mean(v) * 100:.1f}" for sp, v in sorted(best.items())
        ))  # fmt: skip


if __name__ == "__main__":
    main()
