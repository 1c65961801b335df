"""Frame and feature caches on disk (numpy memmaps), built once, resumable, small in memory.

The original release needed 100+ GB of RAM for its image cache. Here frames are rendered in
chunks straight into memory-mapped ``.npy`` files; a ``meta.json`` beside them records how many
rows are done and what they were built from, so an interrupted build continues at the next
chunk and a cache built from something else is rebuilt, never reused.

- Pretraining frames: random free positions in a split's houses, each facing the first of
  eight directions (from a random one) whose view is open -> ``rgb`` (N, S, S, 3) uint8,
  ``seg`` (N, S, S) uint8 (semantic category), ``depth`` (N, S, S) float16 metres. Optionally a
  share of them look at a random object of the house instead (``object_views``), from a free
  cell of its room between :data:`OBJECT_VIEW_RANGE` of its footprint, and a share keep their
  random heading even into a wall (``near_views``: the close range an agent sees).
- VQA features: for every question, the frozen encoder's features of the last 5 frames of its
  expert path -> ``features`` (Q, 5, D) float32, rows in the order of ``meta.json``'s ``ids``.
"""

from __future__ import annotations

import json
import math
from collections.abc import Callable
from pathlib import Path

import numpy as np

from eqa.data.format import DatasetRecord, house_path
from eqa.fileio import atomic_write_text, locked
from eqa.house.grid import OccupancyGrid
from eqa.house.mesh import house_mesh
from eqa.house.model import load_house
from eqa.models.checkpoint import load_encoder, state_fingerprint
from eqa.models.cnn import Encoder
from eqa.progress import silent
from eqa.sim.agent import N_HEADINGS
from eqa.sim.render import Renderer

CHUNK = 256
N_FRAMES = 5
MIN_VIEW_DEPTH = 1.5  # m: pretraining frames look across a room, not into a wall
OBJECT_VIEW_RANGE = (0.3, 2.5)  # m from an object's footprint that an object view stands
OBJECT_VIEW_JITTER = 3  # headings (of 40) an object view turns off the object's centre, at most


def _open(path: Path, shape: tuple, dtype, fresh: bool) -> np.memmap:
    if fresh or not path.exists():
        return np.lib.format.open_memmap(path, mode="w+", dtype=dtype, shape=shape)
    return np.lib.format.open_memmap(path, mode="r+")


def _meta(folder: Path, key: dict) -> tuple[dict, bool]:
    """Existing meta if it matches ``key`` (then resume), else a fresh one."""
    try:
        meta = json.loads((folder / "meta.json").read_text())
        if meta.get("key") == key:
            return meta, False
    except (OSError, json.JSONDecodeError):
        pass
    return {"key": key, "done": 0}, True


def frame_poses(
    folder,
    dataset: DatasetRecord,
    split: str,
    n: int,
    seed: int,
    object_views: float = 0.0,
    near_views: float = 0.0,
) -> list[tuple[str, float, float, int, bool]]:
    """``n`` free (house, x, y, heading, keeps_heading) in the split's houses, evenly spread.

    A share ``object_views`` of each house's poses look at one of its objects (drawn uniformly
    over the objects, so small and rare ones get seen up close, as an agent sees its target);
    a share ``near_views`` are random poses that keep their random heading, however close the
    wall they face (as an agent sees when it walks up to a wall or an object); the others are
    random (their heading is only where the open-view search starts). Object and near views
    keep their heading.
    """
    for name, share in (("object_views", object_views), ("near_views", near_views)):
        if not 0.0 <= share <= 1.0:
            raise ValueError(f"{name} is a share of the frames in [0, 1], got {share}")
    if object_views + near_views > 1.0:
        raise ValueError(
            f"object_views + near_views is at most 1 (they share the frames), got"
            f" {object_views} + {near_views}"
        )
    rng = np.random.default_rng(np.random.SeedSequence([seed, 11]))
    houses = dataset["splits"][split]
    per = [n // len(houses) + (1 if i < n % len(houses) else 0) for i in range(len(houses))]
    poses = []
    for hid, k in zip(houses, per, strict=True):
        if k == 0:
            continue
        house = load_house(house_path(folder, dataset, hid))
        grid = OccupancyGrid(house)
        cells = np.argwhere(grid.free)
        n_obj = int(round(k * object_views)) if house.objects else 0
        n_near = min(int(round(k * near_views)), k - n_obj)
        # The near views are the last random ones (the draws are those of a cache without them).
        for m, (i, j) in enumerate(cells[rng.integers(len(cells), size=k - n_obj)]):
            x, y = grid.cell_to_world(int(i), int(j))
            near = m >= k - n_obj - n_near
            poses.append((hid, x, y, int(rng.integers(N_HEADINGS)), near))
        for _ in range(n_obj):
            poses.append((hid, *_object_view(grid, house, rng), True))
    return poses


def _object_view(grid: OccupancyGrid, house, rng) -> tuple[float, float, int]:
    """A free pose in an object's room facing it (give or take a few headings)."""
    for _ in range(8):  # an object with no free cell in range: draw another
        obj = house.objects[int(rng.integers(len(house.objects)))]
        x0, y0, x1, y1 = obj.footprint
        gx = np.maximum(np.maximum(x0 - grid.xs, grid.xs - x1), 0.0)[None, :]
        gy = np.maximum(np.maximum(y0 - grid.ys, grid.ys - y1), 0.0)[:, None]
        gap = np.hypot(gx, gy)
        ok = grid.free & (grid.room_id == obj.room)
        ok &= (gap >= OBJECT_VIEW_RANGE[0]) & (gap <= OBJECT_VIEW_RANGE[1])
        cand = np.argwhere(ok)
        if len(cand):
            break
    else:
        cand = np.argwhere(grid.free)  # a house of unreachable objects: any free cell
    i, j = cand[int(rng.integers(len(cand)))]
    x, y = grid.cell_to_world(int(i), int(j))
    yaw = math.atan2(obj.position[1] - y, obj.position[0] - x)
    jitter = int(rng.integers(-OBJECT_VIEW_JITTER, OBJECT_VIEW_JITTER + 1))
    return x, y, (round(yaw / (2 * math.pi / N_HEADINGS)) + jitter) % N_HEADINGS


@locked("out", "frame cache")
def build_frames(
    data_dir,
    dataset: DatasetRecord,
    split: str,
    n: int,
    size: int,
    seed: int,
    out,
    progress: Callable[[int], None] | None = None,
    object_views: float = 0.0,
    near_views: float = 0.0,
) -> dict[str, np.ndarray]:
    """Render (or resume) the pretraining frames of ``split``; returns the memmaps.

    ``object_views``: the share of frames that look at an object; ``near_views``: the share
    that keep a random heading, wall or not (:func:`frame_poses`).
    """
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    key = {
        "split": split,
        "n": n,
        "size": size,
        "seed": seed,
        "dataset": dataset["fingerprint"],
        "min_view_depth": MIN_VIEW_DEPTH,
    }
    if object_views:  # (absent from caches built before the option, which stay valid)
        key |= {"object_views": object_views, "object_view_range": list(OBJECT_VIEW_RANGE)}
        key["object_view_jitter"] = OBJECT_VIEW_JITTER
    if near_views:
        key["near_views"] = near_views
    meta, fresh = _meta(out, key)
    arrays = {
        "rgb": _open(out / "rgb.npy", (n, size, size, 3), np.uint8, fresh),
        "seg": _open(out / "seg.npy", (n, size, size), np.uint8, fresh),
        "depth": _open(out / "depth.npy", (n, size, size), np.float16, fresh),
    }
    if meta["done"] < n:
        poses = frame_poses(data_dir, dataset, split, n, seed, object_views, near_views)
        with Renderer(size) as r:
            current = None
            for start in range(meta["done"], n, CHUNK):
                for k in range(start, min(n, start + CHUNK)):
                    hid, x, y, heading, keep = poses[k]
                    if hid != current:
                        r.load(house_mesh(load_house(house_path(data_dir, dataset, hid))))
                        current = hid
                    # Random poses often stare at a wall from a few cm; turn until the view
                    # opens up (median depth >= MIN_VIEW_DEPTH), trying eight directions.
                    # (Object and near views keep their heading.)
                    for turn in range(1 if keep else 8):
                        h = (heading + turn * N_HEADINGS // 8) % N_HEADINGS
                        f = r.render(x, y, h * 2 * math.pi / N_HEADINGS)
                        if np.median(f.depth) >= MIN_VIEW_DEPTH:
                            break
                    arrays["rgb"][k] = f.rgb
                    arrays["seg"][k] = f.category
                    arrays["depth"][k] = f.depth
                for a in arrays.values():
                    a.flush()
                meta["done"] = min(n, start + CHUNK)
                atomic_write_text(out / "meta.json", json.dumps(meta))
                if progress:
                    progress(meta["done"] - start)
    return arrays


def question_frames(poses: list, n: int = N_FRAMES) -> list:
    """The poses of the last ``n`` frames of an expert path: where its last n actions were chosen.

    ``poses`` has one more entry than the actions (the pose after the final stop, equal to the
    one before it), so the frames are ``poses[-n-1:-1]``.
    """
    return poses[-n - 1 : -1]


@locked("out", "feature cache")
def build_features(
    data_dir,
    dataset: DatasetRecord,
    encoder,
    size: int,
    out,
    encoder_key: str,
    progress: Callable[[int], None] | None = None,
) -> tuple[np.ndarray, list[str]]:
    """Features of the last 5 expert frames of every question (resumable); (Q, 5, D), ids."""
    import torch

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    ids, jobs = [], []
    for hid in sorted(dataset["questions"]):
        for q in dataset["questions"][hid]:
            ids.append(q["id"])
            jobs.append((hid, question_frames(q["expert"]["poses"])))
    key = {"dataset": dataset["fingerprint"], "encoder": encoder_key, "size": size, "n": len(ids)}
    meta, fresh = _meta(out, key)
    dim = Encoder.feature_dim(size)
    feats = _open(out / "features.npy", (len(ids), N_FRAMES, dim), np.float32, fresh)
    if meta["done"] < len(ids):
        encoder.eval()
        with Renderer(size) as r, torch.no_grad():
            current = None
            for start in range(meta["done"], len(ids), CHUNK):
                stop = min(len(ids), start + CHUNK)
                imgs = np.empty((stop - start, N_FRAMES, size, size, 3), np.uint8)
                for k in range(start, stop):
                    hid, poses = jobs[k]
                    if hid != current:
                        r.load(house_mesh(load_house(house_path(data_dir, dataset, hid))))
                        current = hid
                    for t, (x, y, heading) in enumerate(poses):
                        imgs[k - start, t] = r.render(
                            x, y, heading * 2 * math.pi / N_HEADINGS, depth=False, semantic=False
                        ).rgb
                x = torch.from_numpy(imgs.reshape(-1, size, size, 3)).permute(0, 3, 1, 2)
                f = encoder(x.float() / 255.0).reshape(stop - start, N_FRAMES, dim)
                feats[start:stop] = f.numpy()
                feats.flush()
                meta["done"] = stop
                atomic_write_text(out / "meta.json", json.dumps({**meta, "ids": ids}))
                if progress:
                    progress(stop - start)
    return feats, ids


def question_features(data_dir, dataset: DatasetRecord, cnn_ckpt, progress=None):
    """The cached (or freshly computed) features of every question, their ids and encoder key.

    Features (Q, 5, D) as a float32 tensor, in the order of ``ids``; the cache lives in
    ``DATA/cache/features_KEY`` where KEY is the encoder's weight fingerprint.
    """
    import torch

    encoder, ck = load_encoder(cnn_ckpt)
    key = state_fingerprint(encoder.state_dict())
    size = ck["config"]["size"]
    n = sum(len(v) for v in dataset["questions"].values())
    with (progress or silent)("features of expert frames", n) as adv:
        feats, ids = build_features(
            data_dir, dataset, encoder, size, Path(data_dir) / "cache" / f"features_{key}", key, adv
        )
    return torch.from_numpy(np.asarray(feats)), ids, key
