"""``eqa train cnn``: multitask pretraining of the paper's CNN (segmentation, depth, RGB).

``eqa train perception`` trains the modular navigator's own network
(:class:`eqa.models.perception.PerceptionNet`) on the same frames, losses and metrics, with the
segmentation loss weighted against class frequency (objects are a few percent of the pixels);
it writes ``perception.pt`` and ``perception_last.pt``.

Frames come from the frame cache of the train split (random free poses); the val split's cache
measures segmentation mIoU, depth error and reconstruction error after every epoch. The run
folder holds ``cnn_last.pt`` (resumable: model, optimiser, epoch, config) and ``cnn.pt`` (the
final model with its config, metrics and the dataset's fingerprint).
"""

from __future__ import annotations

import math
import time
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch
import torch.nn.functional as F
from torch import nn

from eqa.data.cache import build_frames
from eqa.data.format import load_dataset
from eqa.fileio import locked
from eqa.house.catalog import SEMANTIC_NAMES
from eqa.models.checkpoint import load_weights, perception_arch, save_checkpoint
from eqa.models.cnn import OUTPUT_STRIDE, MultitaskCNN
from eqa.models.perception import PerceptionNet
from eqa.progress import silent
from eqa.train.common import Logger, resume, save_last, seed_everything
from eqa.train.distributed import ranks

DEPTH_CLIP = 10.0  # m: depth targets beyond this (and the sky) are clipped
DEPTH_FLOOR = 0.05  # m: the log depth loss clamps both sides here (no log of zero)
DEPTH_LOSSES = ("smooth_l1", "log_l1")


@dataclass(frozen=True)
class CNNConfig:
    """Multitask CNN pretraining."""

    preset: str
    """Name of the preset in eqa/configs/train.toml."""
    size: int
    """Square image size in pixels (224 in the paper)."""
    train_frames: int
    """Frames rendered from train houses."""
    val_frames: int
    """Frames rendered from val houses for the metrics."""
    epochs: int
    """Passes over the train frames."""
    batch: int
    """Frames per optimisation step."""
    lr: float
    """Adam learning rate."""
    seed: int = 0
    """Seed of frame poses, initialisation and batch order."""
    depth_weight: float = 10.0
    """Weight of the depth loss (10 as in habitat-lab's port)."""
    rgb_weight: float = 10.0
    """Weight of the RGB reconstruction loss."""
    balanced: bool = False
    """Weight each class's segmentation loss by 1 / sqrt(its pixel frequency) in the frames."""
    cosine: bool = False
    """Anneal the learning rate from ``lr`` to zero over the run, on a cosine, step by step."""
    keep_best: bool = False
    """Save the epoch with the best val mIoU, not the last (the val frames choose it)."""
    object_views: float = 0.0
    """Share of the train frames that look at a random object of their house from 0.3-2.5 m in
    its room (the rest are random views; val frames stay random, so mIoU stays comparable)."""
    near_views: float = 0.0
    """Share of the train frames that keep a random heading however close the wall they face
    (random views turn until the view is open: a network trained on those alone places walls
    and objects under 1 m 0.6-1.0 m too far: bench/perception_depth.py)."""
    context: bool = False
    """Perception only: give the deepest stage the frame's mean features and each row's height
    (:class:`~eqa.models.perception.PerceptionNet`)."""
    depth_loss: str = "smooth_l1"
    """``smooth_l1`` on metres, or ``log_l1``: L1 on log depth, so that a 0.5 m error at 1 m
    costs as much as a 5 m error at 10 m (near walls are where the agent's map goes wrong)."""
    stages: tuple[int, ...] = ()
    """Perception only: the encoder's four channel counts (empty: the network's 16, 32, 64,
    96); a wider network sees small objects better and costs more per frame."""
    decoder_width: int = 0
    """Perception only: the decoder's channels (0: the network's 32)."""
    bf16: bool = False
    """Perception only: compute in bfloat16 (CPU autocast, float32 weights), 1.4-1.9x faster
    to train on a CPU with AVX-512 BF16; the network then infers the same way."""
    init: str = ""
    """A checkpoint of the same kind (``cnn.pt`` or ``perception.pt``) whose weights the run
    starts from instead of a fresh initialisation: the run fine-tunes it."""


def _batch(arrays: dict[str, np.ndarray], idx: np.ndarray):
    """Input RGB (B, 3, S, S) and targets at the heads' resolution (S / OUTPUT_STRIDE)."""
    k = OUTPUT_STRIDE
    rgb = torch.from_numpy(np.ascontiguousarray(arrays["rgb"][idx]))
    rgb = rgb.permute(0, 3, 1, 2).float() / 255
    seg = torch.from_numpy(arrays["seg"][idx][:, k // 2 :: k, k // 2 :: k].astype(np.int64))
    depth = torch.from_numpy(arrays["depth"][idx].astype(np.float32)).clamp(max=DEPTH_CLIP)
    depth = F.avg_pool2d(depth[:, None], k)[:, 0]
    return rgb, seg, depth


LOSS_TERMS = ("total", "seg", "depth", "rgb")  # the keys of losses()


def losses(
    model: nn.Module, rgb, seg, depth, cfg: CNNConfig, weight: torch.Tensor | None = None
) -> dict[str, torch.Tensor]:
    """The three pretraining losses and their weighted sum (``weight``: per seg class)."""
    out = model(rgb)
    loss_seg = F.cross_entropy(out["seg"], seg, weight=weight)
    if cfg.depth_loss == "log_l1":
        floor = DEPTH_FLOOR
        loss_depth = F.l1_loss(out["depth"].clamp(min=floor).log(), depth.clamp(min=floor).log())
    else:
        loss_depth = F.smooth_l1_loss(out["depth"], depth)
    loss_rgb = F.smooth_l1_loss(out["rgb"], F.avg_pool2d(rgb, OUTPUT_STRIDE))
    total = loss_seg + cfg.depth_weight * loss_depth + cfg.rgb_weight * loss_rgb
    return {"total": total, "seg": loss_seg, "depth": loss_depth, "rgb": loss_rgb}


def class_weights(seg: np.ndarray, n_classes: int) -> torch.Tensor:
    """1 / sqrt(pixel frequency) per class, mean 1 over the classes present (absent: 0)."""
    counts = np.bincount(seg.ravel(), minlength=n_classes).astype(np.float64)
    w = np.zeros(n_classes)
    present = counts > 0
    w[present] = 1.0 / np.sqrt(counts[present] / counts.sum())
    w[present] /= w[present].mean()
    return torch.tensor(w, dtype=torch.float32)


@torch.no_grad()
def evaluate_cnn(
    model: nn.Module, arrays: dict[str, np.ndarray], batch: int = 64
) -> dict[str, float]:
    """Segmentation mIoU (classes present in truth or prediction), depth and RGB mean abs errors.

    All at the heads' resolution; depth in metres over pixels nearer than DEPTH_CLIP, RGB in
    [0, 1] units.
    """
    model.eval()
    k = len(SEMANTIC_NAMES)
    inter = np.zeros(k)
    union = np.zeros(k)
    depth_err = rgb_err = 0.0
    n_px = n_depth = 0
    for start in range(0, len(arrays["rgb"]), batch):
        idx = np.arange(start, min(len(arrays["rgb"]), start + batch))
        rgb, seg, depth = _batch(arrays, idx)
        out = model(rgb)
        pred = out["seg"].argmax(1)
        for c in torch.unique(torch.cat([seg.unique(), pred.unique()])).tolist():
            p, g = pred == c, seg == c
            inter[c] += (p & g).sum().item()
            union[c] += (p | g).sum().item()
        valid = depth < DEPTH_CLIP
        depth_err += (out["depth"] - depth).abs()[valid].sum().item()
        n_depth += valid.sum().item()
        small = F.avg_pool2d(rgb, OUTPUT_STRIDE)
        rgb_err += (out["rgb"] - small).abs().sum().item()
        n_px += small.numel()
    present = union > 0
    model.train()
    return {
        "seg_miou": float((inter[present] / union[present]).mean()),
        "depth_abs_error_m": depth_err / max(n_depth, 1),
        "rgb_abs_error": rgb_err / max(n_px, 1),
    }


KINDS = {"cnn": MultitaskCNN, "perception": PerceptionNet}  # what train_cnn can train


@locked("run_dir", "eqa train cnn")
def train_cnn(
    cfg: CNNConfig, data_dir, run_dir, progress=None, kind: str = "cnn"
) -> dict[str, Any]:
    """Pretrain (or resume) the multitask CNN (or ``kind="perception"``); the final val metrics."""
    data_dir, run_dir = Path(data_dir), Path(run_dir)
    dataset = load_dataset(data_dir)
    cache = data_dir / "cache"
    r = ranks()  # torchrun: this rank's share of every batch (eqa.train.distributed)
    bar = (progress if r.main else None) or silent

    def frames(split: str, n: int, seed: int, share=0.0, near=0.0) -> dict[str, np.ndarray]:
        with bar(f"render {split} frames", n) as adv:
            name = f"frames_{split}_{cfg.size}_{n}_{cfg.seed}" + (f"_obj{share:g}" if share else "")
            name += f"_near{near:g}" if near else ""
            return build_frames(
                data_dir, dataset, split, n, cfg.size, seed, cache / name, adv, share, near
            )

    gen = seed_everything(cfg.seed)  # rendering draws from its own generators, not torch's
    if cfg.depth_loss not in DEPTH_LOSSES:
        raise ValueError(
            f"depth_loss must be one of {', '.join(DEPTH_LOSSES)}, got {cfg.depth_loss!r}"
        )
    arch = perception_arch(asdict(cfg))
    if arch and kind != "perception":
        raise ValueError(
            f"{', '.join(sorted(arch))}: options of the perception network only"
            " (eqa train perception)"
        )
    model = KINDS[kind](len(SEMANTIC_NAMES), **arch)
    if cfg.bf16:  # channels-last memory is what oneDNN's bfloat16 convolutions are fast in
        model = model.to(memory_format=torch.channels_last)
    if cfg.init:  # before the frames are rendered: a wrong file fails at once
        load_weights(model, cfg.init, kind, f"eqa train {kind}")
    with r.main_first():  # rank 0 renders the frame caches, the others read them
        train = frames("train", cfg.train_frames, cfg.seed, cfg.object_views, cfg.near_views)
        val = frames("val", cfg.val_frames, cfg.seed + 1)
    weight = class_weights(train["seg"], len(SEMANTIC_NAMES)) if cfg.balanced else None
    opt = torch.optim.Adam(model.parameters(), lr=cfg.lr)
    last = run_dir / f"{kind}_last.pt"
    ck = resume(last, cfg, model, opt, gen, dataset=dataset["fingerprint"])
    epoch0 = ck["epoch"] if ck else 0
    best = ck.get("best") if ck else None  # {"epoch", "model", "metrics"} of the best val mIoU
    hparams = ("val/seg_miou", "val/depth_abs_error_m")
    log = Logger(run_dir / f"tb_{kind}", cfg, hparams, active=r.main)
    steps_per_epoch = int(np.ceil(cfg.train_frames / cfg.batch))
    t0 = time.perf_counter()
    metrics: dict[str, float] = {}
    with bar(f"train {kind}", (cfg.epochs - epoch0) * steps_per_epoch) as adv:
        for epoch in range(epoch0, cfg.epochs):
            order = torch.randperm(cfg.train_frames, generator=gen).numpy()
            sums: dict[str, float] = {}
            for s in range(steps_per_epoch):
                idx = np.sort(order[s * cfg.batch : (s + 1) * cfg.batch])
                mine = r.shard(idx)
                step = epoch * steps_per_epoch + s
                if cfg.cosine:
                    t = step / (cfg.epochs * steps_per_epoch)
                    for g in opt.param_groups:
                        g["lr"] = cfg.lr * 0.5 * (1.0 + math.cos(math.pi * t))
                opt.zero_grad()
                values = dict.fromkeys(LOSS_TERMS, 0.0)
                if len(mine):
                    loss = losses(model, *_batch(train, mine), cfg, weight)
                    (loss["total"] * r.weight(len(mine), len(idx))).backward()
                    values = {k: v.item() * len(mine) for k, v in loss.items()}
                r.average_gradients(model)
                opt.step()
                values = {k: r.total(v) / len(idx) for k, v in values.items()}
                for k, v in values.items():
                    sums[f"loss_{k}"] = sums.get(f"loss_{k}", 0.0) + v / steps_per_epoch
                if s % 20 == 0:
                    for k, v in values.items():
                        log.scalar(f"batch/loss_{k}", v, step)
                adv(1)
            metrics = evaluate_cnn(model, val)
            log.epoch((epoch + 1) * steps_per_epoch, sums, metrics)
            if cfg.keep_best and (
                best is None or metrics["seg_miou"] > best["metrics"]["seg_miou"]
            ):
                state = {k: v.detach().clone() for k, v in model.state_dict().items()}
                best = {"epoch": epoch + 1, "model": state, "metrics": dict(metrics)}
            if r.main:
                save_last(
                    last, cfg, model, opt, gen, epoch=epoch + 1, dataset=dataset["fingerprint"],
                    best=best,
                )  # fmt: skip
    if cfg.keep_best and best is not None:
        model.load_state_dict(best["model"])
        metrics = {**best["metrics"], "epoch": best["epoch"]}
    if not metrics:
        metrics = evaluate_cnn(model, val)
    metrics["train_seconds"] = round(time.perf_counter() - t0, 1)
    metrics["frames_per_second"] = round(
        (cfg.epochs - epoch0) * cfg.train_frames / max(metrics["train_seconds"], 1e-9), 1
    )
    if r.world > 1:
        metrics["ranks"] = r.world
    if r.main:
        save_checkpoint(
            run_dir / f"{kind}.pt",
            kind=kind,
            model=model.state_dict(),
            config=cfg,
            dataset=dataset["fingerprint"],
            metrics=metrics,
        )
        save_predictions(model, val, run_dir / f"{kind}_predictions.png")
    log.close()
    r.barrier()  # every rank returns once the checkpoint is written
    return metrics


@torch.no_grad()
def save_predictions(model: nn.Module, arrays: dict[str, np.ndarray], out, n: int = 4) -> None:
    """A picture of val frames: RGB, segmentation, depth and reconstruction, truth vs prediction."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from eqa.house.topdown import save_figure
    from eqa.sim.views import id_colors

    model.eval()
    idx = np.linspace(0, len(arrays["rgb"]) - 1, n).astype(int)
    rgb, seg, depth = _batch(arrays, idx)
    out_ = model(rgb)
    cols = ["RGB", "segmentation", "predicted", "depth", "predicted", "reconstruction"]
    fig, axes = plt.subplots(n, len(cols), figsize=(2.2 * len(cols), 2.2 * n), squeeze=False)
    for r in range(n):
        imgs = [
            F.avg_pool2d(rgb[r : r + 1], OUTPUT_STRIDE)[0].permute(1, 2, 0).numpy(),
            id_colors(seg[r].numpy()),
            id_colors(out_["seg"][r].argmax(0).numpy()),
            depth[r].numpy(),
            out_["depth"][r].clamp(0, DEPTH_CLIP).numpy(),
            out_["rgb"][r].permute(1, 2, 0).numpy(),
        ]
        for c, img in enumerate(imgs):
            ax = axes[r, c]
            ax.imshow(img, vmin=0, vmax=DEPTH_CLIP) if img.ndim == 2 else ax.imshow(img)
            ax.set_xticks([])
            ax.set_yticks([])
            if r == 0:
                ax.set_title(cols[c], fontsize=9)
    fig.tight_layout()
    save_figure(fig, out, 90)
    model.train()
