"""What a modular row's preposition episodes end up looking at, against the expert's best view.

Usage (from the repository root, after `make demo` or `make test` made .venv):

    .venv/bin/python bench/modular_prep.py --row Modular-True --houses 0:27
    .venv/bin/python bench/modular_prep.py --set '{"RELATE_FACE": true}'

For the preposition questions ("what is next to the X?") of the houses ``A:B`` of the sorted
val split, from one spawn: the share of the last frame covered by the X and by the object the
question asks about (the answer), for the agent's last pose and the expert's target pose,
the accuracy when the answer object is in view (at least 0.5% of the frame) and when it is not,
then the same per relation. ``--set`` patches constants of eqa.rollout.modular, as in
bench/modular_val.py. One process, one core (houses 0:27: about 2 minutes).
"""

from __future__ import annotations

import math

import numpy as np

from eqa.rollout import modular
from eqa.rollout.episodes import HouseJob
from eqa.sim.agent import N_HEADINGS
from modular_common import one_spawn, parser, patched_worker, val_houses

IN_VIEW = 0.005  # share of the frame from which an object counts as in view


def main() -> None:
    ap = parser(__doc__, "0:27")
    one_spawn(ap, "T10")
    args = ap.parse_args()
    w = patched_worker(args)
    ds = w.dataset
    rows, relations = [], []
    for hid in val_houses(ds, args.houses):
        qs = {q["id"]: q for q in ds["questions"].get(hid, []) if q["type"] == "preposition"}
        if not qs:
            continue
        episodes = w.run_house(HouseJob(hid, list(qs), [args.spawn], [args.row]))[0]
        for e in episodes:  # the worker's renderer still holds this house
            q = qs[e.question]
            t = q["target"]

            def shares(pose, t=t):
                f = w.renderer.render(pose[0], pose[1], pose[2] * 2 * math.pi / N_HEADINGS)
                return [float((f.instance == t[k] + 1).mean()) for k in ("object", "also")]

            right = int(np.argmax(e.scores)) == e.answer
            rows.append([*shares(e.poses[-1]), *shares(t["pose"]), right])
            relations.append(modular.question_relation(q["program"]))
    r, rel = np.array(rows, float), np.array(relations)
    print(f"{args.row} {args.spawn}, val houses {args.houses}, {args.set}: {len(r)} episodes")

    def line(k) -> str:
        seen = r[k, 1] >= IN_VIEW
        return (f"accuracy {r[k, 4].mean():.2f}; X share {r[k, 0].mean():.3f} (expert "
                f"{r[k, 2].mean():.3f}); answer object share {r[k, 1].mean():.3f} (expert "
                f"{r[k, 3].mean():.3f}), in view {seen.mean():.2f} (expert "
                f"{(r[k, 3] >= IN_VIEW).mean():.2f})")  # fmt: skip

    everything = np.ones(len(r), bool)
    print("  " + line(everything))
    seen = r[:, 1] >= IN_VIEW
    print(f"  accuracy with the answer object in view {r[seen, 4].mean():.2f} ({seen.sum()}), "
          f"without {r[~seen, 4].mean():.2f} ({(~seen).sum()})")  # fmt: skip
    for name in sorted(set(rel)):
        print(f"  {name} ({(rel == name).sum()}): " + line(rel == name))


if __name__ == "__main__":
    main()
