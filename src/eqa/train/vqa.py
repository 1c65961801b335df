"""``eqa train vqa``: the VQA model on expert frames, and the question-only (blind) model.

Features are the frozen pretrained encoder's, cached once per (dataset, encoder) in
``DATA/cache/features_*``. Both models train on the train split with Adam; the epoch with the
best val accuracy is kept. The run folder holds ``vqa_last.pt`` / ``blind_last.pt`` (resumable)
and ``vqa.pt`` / ``blind.pt`` (final: weights, config, dataset fingerprint, encoder fingerprint).
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch
import torch.nn.functional as F

from eqa.data.cache import question_features
from eqa.data.format import load_dataset, question_table
from eqa.fileio import atomic_write_bytes, locked
from eqa.metrics import answer_metrics, ranks
from eqa.models.checkpoint import load_encoder, make_answerer, save_checkpoint
from eqa.models.vqa import predict_answers
from eqa.progress import silent
from eqa.train.common import Logger, resume, save_last, seed_everything


@dataclass(frozen=True)
class VQAConfig:
    """VQA / blind-model training."""

    preset: str
    """Name of the preset in eqa/configs/train.toml."""
    epochs: int
    """Passes over the train questions."""
    batch: int
    """Questions per optimisation step."""
    lr: float
    """Adam learning rate (3e-4 in the EQA release)."""
    hidden: int = 128
    """LSTM units of the question encoder (128 in the paper)."""
    seed: int = 0
    """Seed of initialisation and batch order."""
    model: str = "vqa"
    """"vqa" (question + last 5 frames) or "blind" (question only)."""
    select: str = "accuracy"
    """Keep the epoch with the best val "accuracy" or "mrr" (mean reciprocal rank)."""


def adopt_cnn(cnn_ckpt, run_dir) -> None:
    """Copy the pretrained CNN ``cnn_ckpt`` into ``run_dir/cnn.pt``, never losing a trained one.

    The source is checked first (a bad file is refused under its own name, and nothing is
    written); a run folder that already holds a different CNN is refused too, since its
    answerers and navigators were trained on that one.
    """
    src, dst = Path(cnn_ckpt), Path(run_dir) / "cnn.pt"
    if dst.exists() and src.resolve() == dst.resolve():
        return
    load_encoder(src)  # raises, naming src, for anything but a readable CNN checkpoint
    data = src.read_bytes()
    if dst.exists():
        if dst.read_bytes() == data:
            return
        raise ValueError(
            f"{dst} already holds another CNN (the one this run's models were trained on); "
            f"use a new --run folder for {src}, or remove {dst} yourself"
        )
    atomic_write_bytes(dst, data)


@locked("run_dir", "eqa train vqa")
def train_vqa(cfg: VQAConfig, data_dir, cnn_ckpt, run_dir, progress=None) -> dict[str, Any]:
    """Train (or resume) a VQA or blind model; returns val metrics of the kept epoch."""
    data_dir, run_dir = Path(data_dir), Path(run_dir)
    dataset = load_dataset(data_dir)
    # The run folder keeps the encoder its answerers were trained on (evaluation reads it).
    adopt_cnn(cnn_ckpt, run_dir)
    feats, ids, enc_key = question_features(data_dir, dataset, run_dir / "cnn.pt", progress)
    table = question_table(dataset, ids)
    train_idx = np.flatnonzero(table["splits"] == "train")
    val_idx = np.flatnonzero(table["splits"] == "val")
    if len(train_idx) == 0 or len(val_idx) == 0:
        raise ValueError("the dataset needs questions in both train and val splits")
    gen = seed_everything(cfg.seed)
    vocab = dataset["vocab"]
    model = make_answerer(
        cfg.model, len(vocab["questions"]), len(vocab["answers"]), feats.shape[-1], cfg.hidden
    )
    opt = torch.optim.Adam(model.parameters(), lr=cfg.lr)
    name = cfg.model
    last = run_dir / f"{name}_last.pt"
    epoch0, best_acc, best_state = 0, -1.0, None
    ck = resume(last, cfg, model, opt, gen, dataset=dataset["fingerprint"], encoder=enc_key)
    if ck:
        epoch0, best_acc, best_state = ck["epoch"], ck["best_acc"], ck["best_state"]
    log = Logger(run_dir / f"tb_{name}", cfg, ("val/loss", "val/accuracy", "val/mean_rank"))
    bar = progress or silent
    t0 = time.perf_counter()
    tokens, answers = torch.from_numpy(table["tokens"]), torch.from_numpy(table["answers"])
    steps = int(np.ceil(len(train_idx) / cfg.batch))
    with bar(f"train {name}", (cfg.epochs - epoch0) * steps) as adv:
        for epoch in range(epoch0, cfg.epochs):
            order = train_idx[torch.randperm(len(train_idx), generator=gen).numpy()]
            sums = {"loss": 0.0, "accuracy": 0.0}
            for s in range(steps):
                idx = torch.from_numpy(order[s * cfg.batch : (s + 1) * cfg.batch])
                logits, _ = model(tokens[idx], feats[idx])
                loss = F.cross_entropy(logits, answers[idx])
                opt.zero_grad()
                loss.backward()
                opt.step()
                sums["loss"] += loss.item() * len(idx)
                sums["accuracy"] += (logits.argmax(1) == answers[idx]).sum().item()
                if s % 20 == 0:
                    log.scalar("batch/answer_loss", loss.item(), epoch * steps + s)
                adv(1)
            scores = predict_answers(model, tokens[val_idx], feats[val_idx])
            val = answer_metrics(ranks(scores, answers[val_idx].numpy()))
            val_loss = F.cross_entropy(torch.from_numpy(scores), answers[val_idx]).item()
            train_means = {k: x / len(train_idx) for k, x in sums.items()}
            log.epoch((epoch + 1) * steps, train_means, {"loss": val_loss, **val})
            if val[cfg.select] > best_acc:
                best_acc = val[cfg.select]
                best_state = {k: v.clone() for k, v in model.state_dict().items()}
            save_last(
                last, cfg, model, opt, gen, epoch=epoch + 1, dataset=dataset["fingerprint"],
                encoder=enc_key, best_acc=best_acc, best_state=best_state,
            )  # fmt: skip
    model.load_state_dict(best_state)
    metrics = {f"val_{cfg.select}": best_acc, "train_seconds": round(time.perf_counter() - t0, 1)}
    save_checkpoint(
        run_dir / f"{name}.pt",
        kind=name,
        model=model.state_dict(),
        config=cfg,
        dataset=dataset["fingerprint"],
        encoder=enc_key,
        feature_dim=int(feats.shape[-1]),
        metrics=metrics,
    )
    log.close()
    return metrics
