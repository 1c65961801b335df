"""Animations of navigation episodes: egocentric view, top-down map with the path, the answer."""

from __future__ import annotations

import math
import os

import numpy as np

from eqa.fileio import atomic_path
from eqa.house.model import House
from eqa.rollout.episodes import Episode
from eqa.sim.agent import N_HEADINGS


def episode_animation(
    house: House,
    episode: Episode,
    question: str,
    answers: list[str],
    target_xy: tuple[float, float],
    out: str | os.PathLike,
    size: int = 224,
    top: int = 5,
) -> int:
    """Write a GIF of ``episode`` to ``out``; returns the number of frames.

    Left: what the agent sees; middle: the map with its path (star: the target); right: the
    answerer's top answers (softmax of its scores) once the agent has stopped.
    """
    import imageio.v3 as iio
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from eqa.house.mesh import house_mesh
    from eqa.house.topdown import draw_house
    from eqa.sim.render import Renderer

    with Renderer(size) as r:
        r.load(house_mesh(house))
        views = [
            r.render(x, y, h * 2 * math.pi / N_HEADINGS, depth=False, semantic=False).rgb
            for x, y, h in episode.poses
        ]
    p = np.exp(episode.scores - episode.scores.max())
    p /= p.sum()
    best = np.argsort(-p)[:top][::-1]
    fig, (a_ego, a_map, a_ans) = plt.subplots(
        1, 3, figsize=(10, 3.4), dpi=72, gridspec_kw={"width_ratios": [1, 1.2, 0.9]}
    )
    fig.suptitle(f"{episode.row}, spawned {episode.spawn}: {question}", fontsize=10)
    img = a_ego.imshow(views[0])
    a_ego.set_axis_off()
    a_ego.set_title("egocentric view", fontsize=9)
    draw_house(house, a_map, labels=False)
    a_map.plot(*target_xy, marker="*", markersize=14, color="gold", mec="black", zorder=9)
    (line,) = a_map.plot([], [], "-", color="#d62728", linewidth=2, zorder=8)
    (dot,) = a_map.plot([], [], "o", color="#1f77b4", markersize=7, zorder=10)
    a_map.set_axis_off()
    a_ans.set_xlim(0, 1)
    a_ans.set_title("answer distribution", fontsize=9)
    a_ans.set_yticks([])
    bars = a_ans.barh(range(len(best)), np.zeros(len(best)), color="#888888")
    labels = [a_ans.text(0.02, k, "", va="center", fontsize=8) for k in range(len(best))]
    fig.tight_layout()
    frames = []
    xs = [q[0] for q in episode.poses]
    ys = [q[1] for q in episode.poses]
    for t in range(len(episode.poses)):
        img.set_data(views[t])
        line.set_data(xs[: t + 1], ys[: t + 1])
        dot.set_data([xs[t]], [ys[t]])
        end = t == len(episode.poses) - 1
        for k, (b, lab) in enumerate(zip(bars, labels, strict=True)):
            a = best[k]
            b.set_width(p[a] if end else 0.0)
            b.set_color("#2ca02c" if a == episode.answer else "#888888")
            lab.set_text(f"{answers[a]} {100 * p[a]:.0f}%" if end else "")
        a_map.set_title(
            f"step {t} / {len(episode.poses) - 1}, {episode.distances[t]:.1f} m to go", fontsize=9
        )
        fig.canvas.draw()
        frames.append(np.asarray(fig.canvas.buffer_rgba())[..., :3].copy())
    plt.close(fig)
    frames += [frames[-1]] * 10  # hold the answer
    with atomic_path(out) as tmp:
        iio.imwrite(tmp, np.stack(frames), duration=150, loop=0, extension=".gif")
    return len(frames)
