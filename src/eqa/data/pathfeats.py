"""Features of the frames along the end of every expert path, for imitation learning.

Navigators are spawned at most 50 actions before the end of a path (T-50) and warm up on the 5
expert steps before that, so imitation learning needs the frames of the last ``WINDOW`` (64)
steps of each path, not the whole path: ``features`` (Q, 64, D) float16, row ``j`` holding the
frame seen at step ``n - 64 + j`` of a path of ``n`` actions (the first frame repeated where
``n < 64``). The cache is rendered and encoded by worker processes, house by house, resumably:
``meta.json`` records which houses are done and what the cache was built from.
"""

from __future__ import annotations

import json
import math
from collections.abc import Callable
from pathlib import Path

import numpy as np

from eqa.data.format import house_path, load_dataset
from eqa.fileio import atomic_write_text, folder_lock
from eqa.house.mesh import house_mesh
from eqa.house.model import load_house
from eqa.models.checkpoint import load_checkpoint, load_encoder, state_fingerprint
from eqa.models.cnn import Encoder, encode_rgb, inference_encoder
from eqa.parallel import default_workers, imap
from eqa.progress import silent
from eqa.sim.agent import N_HEADINGS
from eqa.sim.render import Renderer

WINDOW = 64


def window_poses(poses: list, window: int = WINDOW) -> list:
    """The poses where the last ``window`` actions were chosen, the first repeated to fill."""
    seen = poses[:-1]  # the last pose is after the final stop, equal to the one before it
    tail = seen[-window:]
    return [tail[0]] * (window - len(tail)) + tail


class PathFeatureWorker:
    """Renders and encodes the path-end frames of whole houses into the shared memmap."""

    def __init__(self, data_dir, cnn_ckpt, out):
        """Load the dataset, the encoder and a renderer; open ``out/features.npy`` for writing."""
        enc, ck = load_encoder(cnn_ckpt)
        self.data_dir = Path(data_dir)
        self.dataset = load_dataset(data_dir, check_houses=False)
        self.encoder = inference_encoder(enc)
        self.size = ck["config"]["size"]
        self.feats = np.lib.format.open_memmap(Path(out) / "features.npy", mode="r+")
        self.renderer = Renderer(self.size)

    def close(self) -> None:
        """Release the renderer (its GL context)."""
        self.renderer.release()

    def encode_house(self, job: tuple[str, list[int], list]) -> tuple[str, int]:
        """Features of one house's paths ``(house, rows, poses per row)``, written to the rows."""
        hid, rows, poses = job
        r, size = self.renderer, self.size
        r.load(house_mesh(load_house(house_path(self.data_dir, self.dataset, hid))))
        flat = [p for ps in poses for p in ps]
        imgs = np.empty((len(flat), size, size, 3), np.uint8)
        for k, (x, y, h) in enumerate(flat):
            imgs[k] = r.render(x, y, h * 2 * math.pi / N_HEADINGS, depth=False, semantic=False).rgb
        f = encode_rgb(self.encoder, imgs).numpy().astype(np.float16)
        f = f.reshape(len(rows), -1, f.shape[-1])
        for row, fr in zip(rows, f, strict=True):
            self.feats[row] = fr
        self.feats.flush()
        return hid, len(rows)


def build_path_features(
    data_dir,
    cnn_ckpt,
    encoder_key: str,
    splits=("train", "val"),
    window: int = WINDOW,
    workers: int | None = None,
    progress: Callable[[int], None] | None = None,
) -> tuple[np.ndarray, list[str]]:
    """Path features of every question in ``splits`` (built or resumed); (Q, W, D), ids."""
    data_dir = Path(data_dir)
    dataset = load_dataset(data_dir, check_houses=False)
    size = load_checkpoint(cnn_ckpt)["config"]["size"]
    houses = sorted(h for s in splits for h in dataset["splits"][s])
    ids, jobs = [], []
    for hid in houses:
        qs = dataset["questions"].get(hid, [])
        if not qs:
            continue
        rows = list(range(len(ids), len(ids) + len(qs)))
        ids += [q["id"] for q in qs]
        jobs.append((hid, rows, [window_poses(q["expert"]["poses"], window) for q in qs]))
    out = data_dir / "cache" / f"paths_{encoder_key}_{window}"
    with folder_lock(out, "path-feature cache"):
        key = {"dataset": dataset["fingerprint"], "encoder": encoder_key, "size": size,
               "window": window, "splits": list(splits), "n": len(ids)}  # fmt: skip
        try:
            meta = json.loads((out / "meta.json").read_text())
            if meta.get("key") != key:
                raise ValueError
        except (OSError, ValueError):
            meta = {"key": key, "done": []}
            np.lib.format.open_memmap(
                out / "features.npy", mode="w+", dtype=np.float16,
                shape=(len(ids), window, Encoder.feature_dim(size)),
            )  # fmt: skip
            atomic_write_text(out / "meta.json", json.dumps(meta))
        done = set(meta["done"])
        todo = [j for j in jobs if j[0] not in done]
        if progress:
            progress(sum(len(j[1]) for j in jobs if j[0] in done))
        worker = {"data_dir": data_dir, "cnn_ckpt": cnn_ckpt, "out": out}
        n_workers = workers or default_workers()
        for hid, n in imap(
            PathFeatureWorker.encode_house, todo, n_workers, PathFeatureWorker, **worker
        ):
            meta["done"].append(hid)
            atomic_write_text(out / "meta.json", json.dumps({**meta, "ids": ids}))
            if progress:
                progress(n)
        return np.load(out / "features.npy", mmap_mode="r"), ids


def path_features(data_dir, cnn_ckpt, progress=None):
    """Path-end features of the train and val questions (cached), ids and encoder key."""
    enc, _ = load_encoder(cnn_ckpt)
    key = state_fingerprint(enc.state_dict())
    dataset = load_dataset(data_dir, check_houses=False)
    n = sum(len(dataset["questions"].get(h, [])) for s in ("train", "val")
            for h in dataset["splits"][s])  # fmt: skip
    with (progress or silent)("features of expert path ends", n) as adv:
        feats, ids = build_path_features(data_dir, cnn_ckpt, key, progress=adv)
    return feats, ids, key
