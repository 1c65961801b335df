"""``eqa train nav``: navigators by imitation of the expert paths, on frozen CNN features.

Each training example is the end of one expert path: a window of the last L actions (L drawn
from [``min_window``, ``max_window``] each epoch, so that the recurrent models learn to start
anywhere from T-60 to T-15, as they do at evaluation after their 5 warm-up steps). Recurrent
models start from a zero state at the window's first step and are teacher-forced (the previous
action is the expert's); PACMAN learns its planner and controller decisions from the
hierarchical split of the window's actions (:func:`eqa.models.nav.hierarchical_targets`).

The run folder holds ``nav_MODEL_last.pt`` (resumable, every epoch) and ``nav_MODEL.pt`` (the
epoch with the lowest val loss; config, dataset and encoder fingerprints).
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch
import torch.nn.functional as F

from eqa.data.format import DatasetRecord, load_dataset
from eqa.data.pathfeats import WINDOW, path_features
from eqa.fileio import locked
from eqa.models.checkpoint import save_checkpoint
from eqa.models.nav import (
    N_FRAMES,
    START,
    STOP,
    hierarchical_targets,
    make_navigator,
    pacman_logprobs,
)
from eqa.progress import silent
from eqa.questions.vocab import question_tokens
from eqa.train.common import Logger, resume, save_last, seed_everything
from eqa.train.distributed import ranks


@dataclass(frozen=True)
class NavConfig:
    """Imitation learning of one navigator."""

    preset: str
    """Name of the preset in eqa/configs/train.toml."""
    model: str
    """reactive, lstm, reactive-q, lstm-q or pacman."""
    epochs: int
    """Passes over the train paths."""
    batch: int
    """Paths per optimisation step."""
    lr: float
    """Adamax learning rate (1e-3 in the EQA release)."""
    min_window: int = 15
    """Shortest window of path ends (actions)."""
    max_window: int = 60
    """Longest window (<= 64 cached steps minus the reactive model's 4 earlier frames)."""
    stop_weight: float = 1.0
    """Loss weight of the stop action (one target per path, easily outvoted by the others)."""
    seed: int = 0
    """Seed of initialisation and window sampling."""


class PathData:
    """Features, actions and questions of the path ends of one split."""

    def __init__(self, dataset: DatasetRecord, feats: np.ndarray, ids: list[str], split: str):
        """Rows of ``feats`` (Q, 64, D) whose question is in ``split``."""
        split_of = {h: s for s, hs in dataset["splits"].items() for h in hs}
        by_id = {q["id"]: q for qs in dataset["questions"].values() for q in qs}
        rows = [k for k, i in enumerate(ids) if split_of[by_id[i]["house"]] == split]
        qv = dataset["vocab"]["questions"]
        self.feats = torch.from_numpy(np.ascontiguousarray(feats[rows]))  # (N, W, D) float16
        self.window = self.feats.shape[1]
        acts, lengths = [], []
        for k in rows:
            q = by_id[ids[k]]
            a = q["expert"]["actions"][-self.window :]
            acts.append([START] * (self.window - len(a)) + a)
            lengths.append(len(q["expert"]["actions"]))
        self.actions = torch.tensor(acts)  # (N, W); START before a path's first step
        self.lengths = torch.tensor(lengths)
        texts = [by_id[ids[k]]["question"] for k in rows]
        self.tokens = torch.from_numpy(question_tokens(texts, qv))

    def __len__(self) -> int:
        return len(self.actions)

    def batch(self, idx: torch.Tensor, windows: torch.Tensor, stack: bool = False) -> dict:
        """Windows of the last ``windows[i]`` actions of paths ``idx``, right-padded.

        ``stack`` adds each valid step's 5 frames (B * T, 5, D) for the reactive models.
        """
        w = torch.minimum(windows, self.lengths[idx])
        t = int(w.max())
        j = self.window - w[:, None] + torch.arange(t)[None]  # (B, T) cache index of each step
        valid = j < self.window
        j = j.clamp(max=self.window - 1)
        rows = idx[:, None]
        prev = self.actions[rows, j - 1]  # START before a path's first step (cache padding)
        # The reactive model's 5 frames end at each step (earlier cache rows exist: w <= W - 4).
        out = {}
        if stack:
            back = (j[..., None] - torch.arange(N_FRAMES - 1, -1, -1)).clamp(min=0)  # (B, T, 5)
            out["stack"] = self.feats[rows[..., None].expand_as(back)[valid], back[valid]].float()
        return out | {
            "frames": self.feats[rows, j].float(),
            "actions": torch.where(valid, self.actions[rows, j], 0),
            "prev": prev,
            "valid": valid,
            "lengths": w,
            "tokens": self.tokens[idx],
        }


def nav_loss(
    model, name: str, b: dict[str, Any], stop_weight: float = 1.0
) -> tuple[torch.Tensor, dict[str, float]]:
    """Imitation loss of a batch (stop targets weighted), and its action accuracy."""
    n = len(b["tokens"])
    q = model.encode_question(b["tokens"], n)
    valid = b["valid"]
    if name == "pacman":
        acts = b["actions"]
        hier = [hierarchical_targets(acts[i, : int(b["lengths"][i])].tolist()) for i in range(n)]
        planner, controller = pacman_logprobs(model, q, b["frames"], acts, b["prev"][:, 0], hier)
        p, c = torch.cat(planner), torch.cat(controller)
        w = torch.cat([torch.from_numpy(h.planner_action) for h in hier]) == STOP
        w = 1.0 + (stop_weight - 1.0) * w.float()
        loss = -((w * p).sum() / w.sum() + (c.mean() if len(c) else 0.0))
        # Share of planner decisions given more than half the probability (surely the argmax).
        return loss, {"accuracy": float((p > np.log(0.5)).float().mean())}
    if name.startswith("reactive"):
        acts = b["actions"][valid]
        logits = model(b["stack"], q[:, None].expand(-1, valid.shape[1], -1)[valid])
    else:
        logits, _ = model(b["frames"], b["prev"], q)
        logits, acts = logits[valid], b["actions"][valid]
    weight = torch.tensor([1.0, 1.0, 1.0, stop_weight])
    loss = F.cross_entropy(logits, acts, weight=weight)
    return loss, {"accuracy": float((logits.argmax(-1) == acts).float().mean())}


@locked("run_dir", "eqa train nav")
def train_nav(cfg: NavConfig, data_dir, run_dir, progress=None) -> dict[str, Any]:
    """Train (or resume) one navigator by imitation; returns val metrics of the kept epoch."""
    data_dir, run_dir = Path(data_dir), Path(run_dir)
    dataset = load_dataset(data_dir)
    cnn = run_dir / "cnn.pt"
    if not cnn.exists():
        raise FileNotFoundError(f"{cnn}: train the CNN first (`eqa train cnn --run {run_dir}`)")
    if cfg.max_window > WINDOW - (N_FRAMES - 1):
        raise ValueError(f"max_window must be <= {WINDOW - N_FRAMES + 1}, got {cfg.max_window}")
    r = ranks()  # torchrun: this rank's share of every batch (eqa.train.distributed)
    progress = progress if r.main else None
    with r.main_first():  # rank 0 fills the feature cache, the others read it
        feats, ids, enc_key = path_features(data_dir, cnn, progress)
    train, val = (PathData(dataset, feats, ids, s) for s in ("train", "val"))
    if len(train) == 0 or len(val) == 0:
        raise ValueError("the dataset needs questions in both train and val splits")
    gen = seed_everything(cfg.seed)
    model = make_navigator(cfg.model, feats.shape[-1], len(dataset["vocab"]["questions"]))
    opt = torch.optim.Adamax(model.parameters(), lr=cfg.lr)
    name = f"nav_{cfg.model}"
    last = run_dir / f"{name}_last.pt"
    epoch0, best, best_state = 0, float("inf"), None
    ck = resume(last, cfg, model, opt, gen, dataset=dataset["fingerprint"], encoder=enc_key)
    if ck:
        epoch0, best, best_state = ck["epoch"], ck["best"], ck["best_state"]
    log = Logger(run_dir / f"tb_{name}", cfg, ("val/loss", "val/accuracy"), active=r.main)
    steps = int(np.ceil(len(train) / cfg.batch))
    reactive = cfg.model.startswith("reactive")
    val_windows = torch.full((len(val),), 55)  # T-50 and the 5 warm-up steps

    @torch.no_grad()
    def validate() -> dict[str, float]:
        model.eval()
        loss_sum = acc_sum = 0.0
        for i in range(0, len(val), 256):
            idx = torch.arange(i, min(len(val), i + 256))
            b = val.batch(idx, val_windows[idx], reactive)
            loss, m = nav_loss(model, cfg.model, b, cfg.stop_weight)
            loss_sum += loss.item() * len(idx)
            acc_sum += m["accuracy"] * len(idx)
        return {"loss": loss_sum / len(val), "accuracy": acc_sum / len(val)}

    t0 = time.perf_counter()
    val_metrics: dict[str, float] = {}
    with (progress or silent)(f"train {name}", (cfg.epochs - epoch0) * steps) as adv:
        for epoch in range(epoch0, cfg.epochs):
            order = torch.randperm(len(train), generator=gen)
            windows = torch.randint(
                cfg.min_window, cfg.max_window + 1, (len(train),), generator=gen
            )
            model.train()
            sums = {"loss": 0.0, "accuracy": 0.0}
            for s in range(steps):
                idx = order[s * cfg.batch : (s + 1) * cfg.batch]
                mine = r.shard(idx)
                opt.zero_grad()
                lsum = asum = 0.0
                if len(mine):
                    batch = train.batch(mine, windows[mine], reactive)
                    loss, m = nav_loss(model, cfg.model, batch, cfg.stop_weight)
                    (loss * r.weight(len(mine), len(idx))).backward()
                    lsum, asum = loss.item() * len(mine), m["accuracy"] * len(mine)
                r.average_gradients(model)
                opt.step()
                lsum, asum = r.total(lsum), r.total(asum)
                sums["loss"] += lsum
                sums["accuracy"] += asum
                if s % 20 == 0:
                    log.scalar("batch/imitation_loss", lsum / len(idx), epoch * steps + s)
                    log.scalar("batch/accuracy", asum / len(idx), epoch * steps + s)
                adv(1)
            v = validate()
            log.epoch((epoch + 1) * steps, {k: x / len(train) for k, x in sums.items()}, v)
            if v["loss"] < best:
                best, val_metrics = v["loss"], v
                best_state = {k: x.clone() for k, x in model.state_dict().items()}
            if r.main:
                save_last(
                    last, cfg, model, opt, gen, epoch=epoch + 1, dataset=dataset["fingerprint"],
                    encoder=enc_key, best=best, best_state=best_state,
                )  # fmt: skip
    assert best_state is not None  # every epoch's val loss is finite or the run fails earlier
    model.load_state_dict(best_state)
    if not val_metrics:  # resumed a finished run: the kept epoch's numbers again
        val_metrics = validate()
    metrics = {"val_loss": best, **{f"val_{k}": x for k, x in val_metrics.items() if k != "loss"}}
    metrics["train_seconds"] = round(time.perf_counter() - t0, 1)
    if r.world > 1:
        metrics["ranks"] = r.world
    if r.main:
        save_checkpoint(
            run_dir / f"{name}.pt", kind=f"nav:{cfg.model}", model=model.state_dict(), config=cfg,
            dataset=dataset["fingerprint"], encoder=enc_key, feature_dim=int(feats.shape[-1]),
            vocab_size=len(dataset["vocab"]["questions"]), metrics=metrics,
        )  # fmt: skip
    log.close()
    r.barrier()  # every rank returns once the checkpoint is written
    return metrics
