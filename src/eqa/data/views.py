"""Pictures of dataset questions: the view at the end of the expert path, and the path itself."""

from __future__ import annotations

import math
import os

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

from eqa.data.format import DatasetRecord, house_path  # noqa: E402
from eqa.house.mesh import house_mesh  # noqa: E402
from eqa.house.model import load_house  # noqa: E402
from eqa.house.topdown import save_figure  # noqa: E402
from eqa.sim.agent import N_HEADINGS  # noqa: E402
from eqa.sim.render import Renderer  # noqa: E402
from eqa.sim.views import topdown_frame  # noqa: E402


def pick_examples(dataset: DatasetRecord, n: int, split: str, ids: list[str]) -> list[dict]:
    """The questions with ``ids``, else the first question of each type, then more, up to n."""
    qs = [q for h in dataset["splits"][split] for q in dataset["questions"].get(h, [])]
    if ids:
        by_id = {q["id"]: q for qs_ in dataset["questions"].values() for q in qs_}
        missing = [i for i in ids if i not in by_id]
        if missing:
            example = next(iter(by_id), "s0_00000/000")
            raise ValueError(
                f"no question {missing[0]!r} in this dataset (ids look like {example!r}; "
                "`eqa dataset stats` lists the splits)"
            )
        return [by_id[i] for i in ids]
    chosen, types = [], set()
    for q in qs:
        if q["type"] not in types:
            chosen.append(q)
            types.add(q["type"])
    chosen += [q for q in qs if q not in chosen]
    return chosen[:n]


def save_examples(
    folder,
    dataset: DatasetRecord,
    out: str | os.PathLike,
    n: int = 3,
    split: str = "test",
    ids: list[str] = (),
) -> list[str]:
    """Draw ``n`` questions: end-of-path RGB above the map with the path; returns their ids."""
    chosen = pick_examples(dataset, n, split, list(ids))
    fig, axes = plt.subplots(2, len(chosen), figsize=(4.2 * len(chosen), 8.2), squeeze=False)
    with Renderer(224) as r:
        for col, q in enumerate(chosen):
            house = load_house(house_path(folder, dataset, q["house"]))
            r.load(house_mesh(house))
            x, y, k = q["expert"]["poses"][-1]
            frame = r.render(x, y, k * 2 * math.pi / N_HEADINGS, depth=False, semantic=False)
            axes[0, col].imshow(frame.rgb)
            axes[0, col].set_title(f"{q['question']}\n-> {q['answer']}  ({q['type']})", fontsize=9)
            path = [(p[0], p[1]) for p in q["expert"]["poses"]]
            target = None
            if q["target"]["object"] is not None:
                target = house.objects[q["target"]["object"]].position[:2]
            img = topdown_frame(house, path, (x, y, k * 2 * math.pi / N_HEADINGS), target, 420)
            axes[1, col].imshow(img)
            axes[1, col].set_title(
                f"{q['id']}: {len(q['expert']['actions'])} expert actions", fontsize=9
            )
            for ax in axes[:, col]:
                ax.set_xticks([])
                ax.set_yticks([])
    fig.tight_layout()
    save_figure(fig, out, 100)
    return [q["id"] for q in chosen]
