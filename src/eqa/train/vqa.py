"""``eqa train vqa``: the VQA model on expert frames, and the question-only (blind) model.

Features are the frozen pretrained encoder's, cached once per (dataset, encoder) in
``DATA/cache/features_*``. Both models train on the train split with Adam; the epoch with the
best val accuracy is kept. The run folder holds ``vqa_last.pt`` / ``blind_last.pt`` (resumable)
and ``vqa.pt`` / ``blind.pt`` (final: weights, config, dataset fingerprint, encoder fingerprint).
"""

from __future__ import annotations

import shutil
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch
import torch.nn.functional as F

from eqa.data.cache import build_features
from eqa.data.format import load_dataset
from eqa.evaluate.answers import answer_metrics, ranks
from eqa.models.cnn import Encoder
from eqa.models.vqa import BlindModel, VQAModel
from eqa.progress import silent
from eqa.questions.vocab import encode_question
from eqa.sim.env import QUESTION_LENGTH
from eqa.train.common import (
    Logger,
    load_checkpoint,
    same_run,
    save_checkpoint,
    seed_everything,
    state_fingerprint,
)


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


def load_encoder(cnn_ckpt) -> tuple[Encoder, dict]:
    """The frozen encoder of a pretrained multitask CNN checkpoint, and the checkpoint."""
    ck = load_checkpoint(cnn_ckpt)
    enc = Encoder()
    enc.load_state_dict(
        {k[len("encoder.") :]: v for k, v in ck["model"].items() if k.startswith("encoder.")}
    )
    enc.eval()
    for p in enc.parameters():
        p.requires_grad_(False)
    return enc, ck


def question_table(dataset: dict, ids: list[str]) -> dict[str, Any]:
    """Token ids, answer ids, types and splits of the questions, in the order of ``ids``."""
    qv, av = dataset["vocab"]["questions"], dataset["vocab"]["answers"]
    split_of = {h: s for s, hs in dataset["splits"].items() for h in hs}
    by_id = {q["id"]: q for qs in dataset["questions"].values() for q in qs}
    qs = [by_id[i] for i in ids]
    return {
        "tokens": torch.tensor([encode_question(q["question"], qv, QUESTION_LENGTH) for q in qs]),
        "answers": torch.tensor([av[q["answer"]] for q in qs]),
        "types": [q["type"] for q in qs],
        "splits": np.array([split_of[q["house"]] for q in qs]),
        "questions": [q["question"] for q in qs],
    }


def make_model(cfg: VQAConfig, dataset: dict, feature_dim: int):
    """A fresh VQA or blind model for ``dataset``'s vocabularies."""
    nq, na = len(dataset["vocab"]["questions"]), len(dataset["vocab"]["answers"])
    if cfg.model == "blind":
        return BlindModel(nq, na, hidden=cfg.hidden)
    if cfg.model == "vqa":
        return VQAModel(nq, na, feature_dim, hidden=cfg.hidden)
    raise ValueError(f"model must be 'vqa' or 'blind', got {cfg.model!r}")


@torch.no_grad()
def predict(model, tokens: torch.Tensor, feats: torch.Tensor, batch: int = 512) -> np.ndarray:
    """Answer scores (N, A) for all questions."""
    model.eval()
    out = [
        model(tokens[i : i + batch], feats[i : i + batch])[0] for i in range(0, len(tokens), batch)
    ]
    model.train()
    return torch.cat(out).numpy()


def features_for(data_dir, dataset: dict, cnn_ckpt, progress=None):
    """The cached (or freshly computed) features of every question, their ids and encoder key."""
    encoder, ck = load_encoder(cnn_ckpt)
    key = state_fingerprint(encoder.state_dict())
    size = ck["config"]["size"]
    bar = progress or silent
    n = sum(len(v) for v in dataset["questions"].values())
    with bar("features of expert frames", n) as adv:
        feats, ids = build_features(
            data_dir, dataset, encoder, size, Path(data_dir) / "cache" / f"features_{key}", key, adv
        )
    return torch.from_numpy(np.asarray(feats)), ids, key


def train_vqa(cfg: VQAConfig, data_dir, cnn_ckpt, run_dir, progress=None) -> dict[str, Any]:
    """Train (or resume) a VQA or blind model; returns val metrics of the kept epoch."""
    data_dir, run_dir = Path(data_dir), Path(run_dir)
    dataset = load_dataset(data_dir)
    # The run folder keeps the encoder its answerers were trained on (evaluation reads it).
    run_dir.mkdir(parents=True, exist_ok=True)
    if Path(cnn_ckpt).resolve() != (run_dir / "cnn.pt").resolve():
        shutil.copyfile(cnn_ckpt, run_dir / "cnn.pt")
    feats, ids, enc_key = features_for(data_dir, dataset, run_dir / "cnn.pt", progress)
    table = question_table(dataset, ids)
    train_idx = np.flatnonzero(table["splits"] == "train")
    val_idx = np.flatnonzero(table["splits"] == "val")
    if len(train_idx) == 0 or len(val_idx) == 0:
        raise ValueError("the dataset needs questions in both train and val splits")
    gen = seed_everything(cfg.seed)
    model = make_model(cfg, dataset, feats.shape[-1])
    opt = torch.optim.Adam(model.parameters(), lr=cfg.lr)
    name = cfg.model
    last = run_dir / f"{name}_last.pt"
    epoch0, best_acc, best_state = 0, -1.0, None
    if last.exists():
        ck = load_checkpoint(last)
        if (
            same_run(ck["config"], cfg)
            and ck["dataset"] == dataset["fingerprint"]
            and ck["encoder"] == enc_key
        ):
            model.load_state_dict(ck["model"])
            opt.load_state_dict(ck["optimizer"])
            gen.set_state(ck["generator"])
            epoch0, best_acc, best_state = ck["epoch"], ck["best_acc"], ck["best_state"]
    log = Logger(run_dir / f"tb_{name}")
    bar = progress or silent
    t0 = time.perf_counter()
    tokens, answers = table["tokens"], table["answers"]
    steps = int(np.ceil(len(train_idx) / cfg.batch))
    with bar(f"train {name}", (cfg.epochs - epoch0) * steps) as adv:
        for epoch in range(epoch0, cfg.epochs):
            order = train_idx[torch.randperm(len(train_idx), generator=gen).numpy()]
            for s in range(steps):
                idx = torch.from_numpy(order[s * cfg.batch : (s + 1) * cfg.batch])
                logits, _ = model(tokens[idx], feats[idx])
                loss = F.cross_entropy(logits, answers[idx])
                opt.zero_grad()
                loss.backward()
                opt.step()
                if s % 20 == 0:
                    log.scalar("losses/answer", loss.item(), epoch * steps + s)
                adv(1)
            scores = predict(model, tokens[val_idx], feats[val_idx])
            val = answer_metrics(ranks(scores, answers[val_idx].numpy()))
            for k, v in val.items():
                log.scalar(f"val/{k}", v, (epoch + 1) * steps)
            if val[cfg.select] > best_acc:
                best_acc = val[cfg.select]
                best_state = {k: v.clone() for k, v in model.state_dict().items()}
            save_checkpoint(
                last,
                model=model.state_dict(),
                optimizer=opt.state_dict(),
                generator=gen.get_state(),
                epoch=epoch + 1,
                config=cfg,
                dataset=dataset["fingerprint"],
                encoder=enc_key,
                best_acc=best_acc,
                best_state=best_state,
            )
    model.load_state_dict(best_state)
    metrics = {f"val_{cfg.select}": best_acc, "train_seconds": round(time.perf_counter() - t0, 1)}
    save_checkpoint(
        run_dir / f"{name}.pt",
        model=model.state_dict(),
        config=cfg,
        dataset=dataset["fingerprint"],
        encoder=enc_key,
        feature_dim=int(feats.shape[-1]),
        metrics=metrics,
    )
    log.close()
    return metrics
