"""Does the modular navigator's own detector tell when its frames are worth answering from?

Usage (from the repository root, after `make demo` or `make test` made .venv):

    .venv/bin/python bench/answer_prior.py --row Modular-CNN --houses 0:27 \
        --nav-vqa src/eqa/checkpoints/cpu/vqa-nav.pt [--save EPISODES.npz]

Runs the row on the houses ``A:B`` of the sorted val split from T-10 / T-30 / T-50 and, per
episode, notes whether the agent mapped a sure target (at least ``TARGET_PIXELS`` target pixels:
what makes it head for the object) by the end. Then prints, per spawn, the accuracy of each
answerer (the paper's VQA, ``--nav-vqa`` when given, the question-only model) on the episodes
that found the object and on those that did not, and the accuracy when the episodes that did
not find it answer with the question-only model (the gate). ``--row`` may also be a learned
row (``LSTM+Q-PPO+Look``: its shipped navigator), which has no map: only the second gate, the
perception network's detections in the 5 answer frames, applies to it (its "found" columns
read 0% and nan). ``--save`` keeps, per episode, every answerer's scores and the detector's
target pixels in each answer frame (-1 for a question about no object), so that other gates can
be scored without new rollouts (``bench/answer_fusion.py``). One process, one core.
"""

from __future__ import annotations

import json
import math
import time
from pathlib import Path

import numpy as np
import torch

from eqa.evaluate.nav import LEARNED
from eqa.models.checkpoint import load_answerer
from eqa.models.cnn import Encoder
from eqa.models.vqa import predict_answers
from eqa.rollout import modular
from eqa.rollout.episodes import VISIBLE_SHARE, HouseJob
from eqa.sim.agent import N_HEADINGS
from eqa.train.vqa_nav import stack_episodes
from modular_common import parser, patch, val_houses, worker


def main() -> None:
    ap = parser(__doc__, "0:27", rows=(*modular.MODULAR_ROWS, "Forward-only", *LEARNED))
    ap.add_argument("--nav-vqa", help="a vqa-nav.pt: its answers too")
    ap.add_argument("--set", default="{}", help="JSON of eqa.rollout.modular constants to patch")
    ap.add_argument("--json", help="write the per-episode records here")
    ap.add_argument("--save", help="write scores and detections per episode to this .npz")
    args = ap.parse_args()
    patch(json.loads(args.set))
    learned = {args.row: str(Path(args.ckpt) / LEARNED[args.row])} if args.row in LEARNED else {}
    w = worker(args, learned)  # a learned row: its shipped navigator
    ds = w.dataset
    dim = Encoder.feature_dim(w.size)
    ckpt = Path(args.ckpt)
    blind = load_answerer(ckpt / "blind.pt", ds, dim, kind="blind")[0]
    nav = load_answerer(args.nav_vqa, ds, dim, kind="vqa-nav")[0] if args.nav_vqa else None

    found: dict[tuple[str, str], bool] = {}
    answer = w._answer

    pixels: dict[tuple[str, str], list[int]] = {}  # per answer frame; -1: no object asked
    detector = w.perception("Modular-CNN")

    def spy(runs, agents, *rest):
        for e in runs:
            ag = agents[e.row]
            m = getattr(ag, "maps", {}).get(e.slot)
            sure = m is not None and m.target.sum() >= ag.perception.min_pixels
            found[(e.q["id"], str(e.spawn))] = bool(sure)
        out = answer(runs, agents, *rest)
        for e, ep in zip(runs, out, strict=True):
            cat = modular.category_ids([e.q["program"]])[0]
            frames = [
                w.renderer.render(x, y, h * 2 * math.pi / N_HEADINGS, semantic=False)
                for x, y, h in ep.answer_poses
            ]
            mask = detector(frames, [cat] * len(frames))[1]
            pixels[(e.q["id"], str(e.spawn))] = (
                [int(n) for n in mask.sum((1, 2))] if cat >= 0 else [-1] * len(frames)
            )
        return out

    w._answer = spy
    t0, eps = time.perf_counter(), []
    for hid in val_houses(ds, args.houses):
        qs = [q["id"] for q in ds["questions"].get(hid, [])]
        eps += w.run_house(HouseJob(hid, qs, ["T10", "T30", "T50"], [args.row], record=True))[0]
    print(
        f"{args.row}, val houses {args.houses}: {len(eps)} episodes, "
        f"{time.perf_counter() - t0:.0f} s",
        flush=True,
    )
    stacks = stack_episodes(eps)
    answers = {"vqa": np.stack([e.scores for e in eps])}
    with torch.no_grad():
        if nav is not None:
            answers["vqa-nav"] = predict_answers(nav, stacks["tokens"], stacks["frames"])
        answers["blind"] = predict_answers(blind, stacks["tokens"], stacks["frames"])
    truth = np.array([e.answer for e in eps])
    right = {k: v.argmax(1) == truth for k, v in answers.items()}
    hit = np.array([found[(e.question, e.spawn)] for e in eps])
    counts = np.array([pixels[(e.question, e.spawn)] for e in eps])
    look = counts.max(1) >= detector.min_pixels  # detected in some answer frame
    stopped = np.array([e.stopped for e in eps])
    vis = np.array([e.visible >= VISIBLE_SHARE if np.isfinite(e.visible) else False for e in eps])
    spawn = np.array([e.spawn for e in eps])
    for sp in ("T10", "T30", "T50"):
        s = spawn == sp
        print(
            f"{sp}: found {hit[s].mean() * 100:.0f}%  stopped {stopped[s].mean() * 100:.0f}%"
            f"  found and in view {(hit & vis)[s].sum() / max(1, hit[s].sum()) * 100:.0f}%"
            f"  not found but in view {(~hit & vis)[s].sum() / max(1, (~hit)[s].sum()) * 100:.0f}%"
        )
        for k, r in right.items():
            gated = np.where(hit, r, right["blind"])
            shown = np.where(look, r, right["blind"])
            print(
                f"   {k:8s} all {r[s].mean() * 100:4.1f}  found {r[s & hit].mean() * 100:4.1f}"
                f"  not found {r[s & ~hit].mean() * 100:4.1f}"
                f"  gated {gated[s].mean() * 100:4.1f}"
                f"  | detected in answer frames {look[s].mean() * 100:3.0f}%:"
                f" {r[s & look].mean() * 100:4.1f}, not {r[s & ~look].mean() * 100:4.1f},"
                f" gated {shown[s].mean() * 100:4.1f}",
                flush=True,
            )
    if args.save:
        np.savez_compressed(
            args.save,
            question=np.array([e.question for e in eps]),
            spawn=spawn,
            truth=truth,
            found=hit,
            pixels=counts,
            visible=np.array([e.visible for e in eps]),
            stopped=stopped,
            **{f"scores_{k}": v for k, v in answers.items()},
        )
    if args.json:
        rows = [
            {
                "question": e.question,
                "spawn": e.spawn,
                "found": bool(h),
                "detected": bool(look[i]),
                "stopped": e.stopped,
                "visible": e.visible,
                **{k: bool(r[i]) for k, r in right.items()},
            }
            for i, (e, h) in enumerate(zip(eps, hit, strict=True))
        ]
        Path(args.json).write_text(json.dumps(rows))


if __name__ == "__main__":
    main()
