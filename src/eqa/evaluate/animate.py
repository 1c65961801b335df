"""Animations of navigation episodes: egocentric view, top-down map with the path, the answer.

Each animation is written as a GIF (for pages) and an H.264 MP4 (for papers and slides).
"""

from __future__ import annotations

import math
import os
from pathlib import Path

import numpy as np

from eqa.fileio import atomic_path
from eqa.house.model import House
from eqa.rollout.episodes import Episode
from eqa.sim.agent import N_HEADINGS


def save_video(frames, out: str | os.PathLike, fps: float = 10.0) -> None:
    """Write RGB ``frames`` (N, H, W, 3) uint8 as an H.264 MP4 (yuv420p, atomically).

    Odd sizes are padded by one black row / column (yuv420p needs even sides); the encoder is
    imageio-ffmpeg's bundled ffmpeg.
    """
    import imageio_ffmpeg

    frames = np.asarray(frames, dtype=np.uint8)
    n, h, w, _ = frames.shape
    padded = np.zeros((n, h + h % 2, w + w % 2, 3), np.uint8)
    padded[:, :h, :w] = frames
    with atomic_path(out) as tmp:
        writer = imageio_ffmpeg.write_frames(
            str(tmp),
            (padded.shape[2], padded.shape[1]),
            fps=fps,
            codec="libx264",
            pix_fmt_out="yuv420p",
            macro_block_size=1,
            output_params=["-movflags", "+faststart"],
            ffmpeg_log_level="error",
        )
        try:
            writer.send(None)
            for f in padded:
                writer.send(np.ascontiguousarray(f))
        finally:
            writer.close()  # also ends the ffmpeg process when a frame fails


def save_animation(frames, out: str | os.PathLike, frame_ms: int, mp4: bool = True) -> None:
    """``frames`` as a looping GIF at ``out`` and, with ``mp4``, the same as ``out``.mp4."""
    import imageio.v3 as iio

    frames = np.stack(frames)
    with atomic_path(out) as tmp:
        iio.imwrite(tmp, frames, duration=frame_ms, loop=0, extension=".gif")
    if mp4:
        save_video(frames, Path(out).with_suffix(".mp4"), fps=1000 / frame_ms)


def episode_animation(
    house: House,
    episode: Episode,
    question: str,
    answers: list[str],
    target_xy: tuple[float, float],
    out: str | os.PathLike,
    size: int = 224,
    top: int = 5,
    mp4: bool = True,
) -> int:
    """Write a GIF of ``episode`` to ``out`` (and an MP4 beside it); returns the frame count.

    Left: what the agent sees; middle: the map with its path (star: the target); right: the
    answerer's top answers (softmax of its scores) once the agent has stopped.
    """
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
    save_animation(frames, out, frame_ms=150, mp4=mp4)
    return len(frames)
