"""Location and preposition questions answered from the frames of the way that show the object.

Usage (from the repository root, after `make demo` or `make test` made .venv; VAL.pkl from
`bench/colour_answer.py --save VAL.pkl`, the same --data and --houses):

    .venv/bin/python bench/vqa_memory.py --data D --load VAL.pkl --save WAY.pkl
    .venv/bin/python bench/vqa_memory.py --data D --load VAL.pkl --way WAY.pkl

The colour answerer reads the way where the answer frames miss the object (docs/NAVIGATION.md
item 16). The same memory for the other questions: where the perception network
(``perception.pt``) gives the question's category fewer than 12 pixels (weak target,
probability 0.2) in the 5 answer frames, the VQA answers from the K frames of the way (every
2nd pose back from the last) it marks most, in the order they were seen, if those hold 12 or
more. Prints, per row, the accuracy over the location and preposition questions (and over all
questions, colours read off the answer frames alone, as eqa eval nav --colour-answerer did
before it read the way: item 13) before and after. One core.
"""

from __future__ import annotations

import time

import numpy as np
import torch

from eqa.evaluate.nav import aggregate
from eqa.house.catalog import SEMANTIC_ID
from eqa.models.checkpoint import load_answerer
from eqa.models.cnn import Encoder
from eqa.questions.vocab import question_tokens
from eqa.rollout import colour
from eqa.rollout.episodes import FeatureCache, render_poses
from eqa.rollout.modular import question_category
from modular_common import parser, saved_way, worker

OWN = ("Modular-CNN", "LSTM+Q-PPO+Look", "LSTM+Q-PPO", "Forward-only", "Random")
OTHER = ("location", "preposition")
STRIDE = colour.WAY_STRIDE  # the poses of the way the colour answerer reads


def counts(w, net, eps, by_id, house_of):
    """Per own-camera location / preposition episode: (answer frames' count, way poses, counts)."""
    out, loaded, t0 = {}, None, time.perf_counter()
    todo = [
        k
        for k, e in enumerate(eps)
        if e.row in OWN and by_id[e.question]["type"] in OTHER and e.answer_poses
        and question_category(by_id[e.question]["program"]) in SEMANTIC_ID
    ]  # fmt: skip
    todo.sort(key=lambda k: house_of[eps[k].question])
    for n, k in enumerate(todo):
        e = eps[k]
        if house_of[e.question] != loaded:
            loaded = house_of[e.question]
            w.renderer.load(w.house(loaded)[3])
        cat = SEMANTIC_ID[question_category(by_id[e.question]["program"])]
        way = e.poses[::-1][::STRIDE][::-1]  # in the order seen
        poses = list(e.answer_poses) + way
        got = []
        for i in range(0, len(poses), 25):
            frames = render_poses(w.renderer, poses[i : i + 25], depth=False)
            got += list(net(frames, [cat] * len(frames))[4].reshape(len(frames), -1).sum(1))
        got = np.array(got, np.int64)
        out[k] = (int(got[:5].sum()), way, got[5:])
        if n % 100 == 0:
            print(f"  {n}/{len(todo)} episodes ({time.perf_counter() - t0:.0f} s)", flush=True)
    return out


def main() -> None:
    ap = parser(__doc__, "0:27")
    ap.add_argument("--load", required=True, help="bench/colour_answer.py --save's pickle")
    ap.add_argument("--save", help="pickle the way's counts here")
    ap.add_argument("--way", help="... and read them back instead of rendering")
    ap.add_argument("--frames", default="1,3,5", help="K, the way's frames the VQA reads")
    ap.add_argument("--nav-vqa", help="a vqa-nav.pt: answer with it instead of the paper's VQA")
    args = ap.parse_args()
    w = worker(args)
    ds = w.dataset
    by_id, house_of, (eps, hists, nav_scores), way = saved_way(w, args, counts)
    types = {q: by_id[q]["type"] for q in by_id}
    vqa = w.vqa
    base = [np.asarray(e.scores) for e in eps]
    if args.nav_vqa:
        vqa = load_answerer(args.nav_vqa, ds, Encoder.feature_dim(w.size), kind="vqa-nav")[0]
        base = [np.asarray(s) for s in nav_scores]
    # colours as eqa eval nav --colour-answerer reads them from the answer frames
    answers = ds["vocab"]["answers"]
    reader = colour.object_colours(args.data, ds, w.size)
    for k, (_, weak) in hists.items():
        if eps[k].row in OWN and weak.sum() >= colour.MIN_PIXELS:
            base[k] = reader.answer_scores(weak, answers, len(base[k]))
    rows = [r for r in OWN if any(e.row == r for e in eps)]
    spawns = sorted({e.spawn for e in eps}, key=lambda s: int(s[1:]))
    qv = ds["vocab"]["questions"]

    def answer(frames: int) -> list:
        new = list(base)
        loaded = None
        for k in sorted(way, key=lambda k: house_of[eps[k].question]):
            n_end, poses, c = way[k]
            if n_end >= colour.MIN_PIXELS or not len(c):
                continue
            pick = np.sort(np.argsort(-c, kind="stable")[:frames])
            if c[pick].sum() < colour.MIN_PIXELS:
                continue
            if house_of[eps[k].question] != loaded:
                loaded = house_of[eps[k].question]
                w.renderer.load(w.house(loaded)[3])
                feats = FeatureCache(w.renderer, w.encoder)
            chosen = [poses[i] for i in pick]
            chosen = [chosen[0]] * (5 - len(chosen)) + chosen  # 5 frames, the first repeated
            tokens = torch.from_numpy(question_tokens([by_id[eps[k].question]["question"]], qv))
            with torch.no_grad():
                new[k] = vqa(tokens, feats(chosen)[None])[0][0].numpy()
        return new

    def report(name: str, scores: list) -> None:
        for e, s in zip(eps, scores, strict=True):
            e.scores = s
        agg = aggregate(eps, types)
        cells = []
        for r in rows:
            acc = " / ".join(f"{100 * agg['rows'][r][s]['accuracy']:.1f}" for s in spawns)
            per = " / ".join(
                "+".join(f"{100 * agg['by_type'][r][t][s]['accuracy']:.0f}" for t in OTHER)
                for s in spawns
            )
            cells.append(f"{r} {acc} (loc+prep {per})")
        print(f"{name:8s} " + " | ".join(cells), flush=True)

    print(f"accuracy {' / '.join(spawns)}, all questions (location+preposition)")
    report("answer", base)
    for k in args.frames.split(","):
        report(f"way top{k}", answer(int(k)))


if __name__ == "__main__":
    main()
