"""``eqa train vqa-nav``: an answerer for the frames navigators actually end with.

The paper's VQA learns from the expert's best views only, yet navigators stop near the object
without looking at it squarely, or short of it. This answerer starts from the run's ``vqa.pt``
and is fine-tuned on both: the expert's last 5 frames (as before) and the last 5 frames of
episodes that navigators ran on train questions from T-10, T-30 and T-50 (live rollouts with the
evaluation's runner). The epoch with the best accuracy on the val questions' navigator frames is
kept. ``eqa eval nav --nav-answerer`` answers with it for every row except ShortestPath+VQA
(which keeps the paper's VQA), Forward-only and Random included, so that rows differ only by
where they went. The default table keeps the paper's protocol (one VQA for every row).

The run folder holds ``vqa-nav_last.pt`` (resumable) and ``vqa-nav.pt``. The rollouts, most of
the stage's time, resume too: each house's episodes are kept in ``vqa-nav_episodes/`` as soon
as they are rolled out (:class:`~eqa.fileio.JobStore`), and that folder is removed once
``vqa-nav.pt`` is written.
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
from eqa.data.format import DatasetRecord, load_dataset, question_table
from eqa.fileio import JobStore, file_digest, locked
from eqa.metrics import answer_metrics, ranks
from eqa.models.checkpoint import load_answerer, save_checkpoint
from eqa.models.vqa import predict_answers
from eqa.parallel import WorkerPool
from eqa.progress import silent
from eqa.rollout.episodes import HouseJob, RolloutWorker, run_pool
from eqa.rollout.look import base_row
from eqa.rollout.modular import MODULAR_ROWS, PERCEPTION_CKPT
from eqa.train.common import Logger, require_in_run, resume, save_last, seed_everything

SPAWNS = ("T10", "T30", "T50")
BASELINE_ROWS = ("Forward-only", "Random")
EPISODES = "vqa-nav_episodes"  # in the run: the rolled-out houses' episodes, until vqa-nav.pt


@dataclass(frozen=True)
class VQANavConfig:
    """Fine-tuning the VQA on navigators' frames."""

    preset: str
    """Name of the preset in eqa/configs/train.toml."""
    questions: int
    """Train questions rolled out (each from T-10, T-30 and T-50, by every navigator)."""
    val_questions: int
    """Val questions rolled out to choose the epoch."""
    epochs: int
    """Passes over the navigators' episodes."""
    navigators: tuple[str, ...] = ("lstm-q-dagger", "pacman-rl", "Forward-only")
    """Whose frames: checkpoint names in the run (nav_NAME.pt; NAME+Look looks before it
    answers, as the table's look row, with the run's perception.pt), baselines (Forward-only) or
    modular rows (Modular-CNN, which needs the run's perception.pt; Modular-True)."""
    batch: int = 64
    """Episodes (and as many expert frame stacks) per step."""
    lr: float = 1e-4
    """Adam learning rate."""
    seed: int = 0
    """Seed of question sampling and batch order."""


def rollout_jobs(dataset: DatasetRecord, split: str, n: int, rows: list[str], rng) -> list:
    """House jobs for ``n`` questions of ``split`` drawn at random, every spawn, every row."""
    qs = [(h, q["id"]) for h in dataset["splits"][split] for q in dataset["questions"].get(h, [])]
    pick = sorted(rng.choice(len(qs), size=min(n, len(qs)), replace=False))
    by_house: dict[str, list[str]] = {}
    for i in pick:
        by_house.setdefault(qs[i][0], []).append(qs[i][1])
    return [HouseJob(h, ids, list(SPAWNS), rows, record=True) for h, ids in by_house.items()]


def rollout_key(dataset: DatasetRecord, encoder: str, cfg: VQANavConfig, files: list) -> dict:
    """What the rollouts depend on (the :class:`~eqa.fileio.JobStore`'s spec).

    The dataset, the CNN, the navigators' checkpoint files, and the config's questions,
    navigators and seed (not its training fields); the store adds the package's source.
    """
    return {
        "dataset": dataset["fingerprint"],
        "encoder": encoder,
        "checkpoints": [file_digest(f) for f in files],
        "questions": cfg.questions,
        "val_questions": cfg.val_questions,
        "navigators": list(cfg.navigators),
        "seed": cfg.seed,
    }


def episode_stacks(
    pool: WorkerPool, jobs: list, store: JobStore | None = None, split: str = "", adv=None
) -> dict:
    """Tokens, answers and answer frames (N, 5, D) of every episode of ``jobs``, in job order.

    With a ``store``, jobs it holds are read from it and the others are kept in it as they end;
    ``adv(1)`` is called once per job.
    """
    parts = [store.get(f"{split}-{j.house}", j) if store is not None else None for j in jobs]
    todo = [j for j, p in zip(jobs, parts, strict=True) if p is None]
    done = pool.imap(RolloutWorker.run_house, todo)
    got: list[dict] = []
    for job, part in zip(jobs, parts, strict=True):
        if part is None:
            eps, _ = next(done)
            # every question shorter than the spawns: no episodes; frames kept as recorded, in
            # float16 (half the store's disk; exact on the way back)
            part = stack_episodes(eps, torch.float16) if eps else {}
            if store is not None:
                store.put(f"{split}-{job.house}", job, part)
        if part:
            got.append(part)
        if adv is not None:
            adv(1)
    if not got:
        raise ValueError("no navigation episodes to learn from; the split has no questions")
    stacks = {k: torch.cat([p[k] for p in got]) for k in ("tokens", "answers", "frames")}
    stacks["frames"] = stacks["frames"].float()
    return stacks


def stack_episodes(episodes: list, dtype: torch.dtype = torch.float32) -> dict:
    """Tokens, answers and answer frames (N, 5, D) of recorded episodes (``HouseJob.record``).

    The frames come in ``dtype`` (they are recorded in float16).
    """
    tokens, answers, frames = [], [], []
    for e in episodes:
        tokens.append(torch.as_tensor(e.record["tokens"]))
        answers.append(e.answer)
        frames.append(torch.from_numpy(e.record["answer_frames"]))
    if not frames:
        raise ValueError("no navigation episodes to learn from; the split has no questions")
    return {
        "tokens": torch.stack(tokens),
        "answers": torch.tensor(answers),
        "frames": torch.stack(frames).to(dtype),
    }


@locked("run_dir", "eqa train vqa-nav")
def train_vqa_nav(
    cfg: VQANavConfig, data_dir, run_dir, workers: int | None = None, progress=None
) -> dict[str, Any]:
    """Fine-tune ``run_dir/vqa.pt`` on navigators' frames (resumable); returns val metrics."""
    data_dir, run_dir = Path(data_dir), Path(run_dir)
    dataset = load_dataset(data_dir)
    require_in_run(run_dir, ("cnn.pt", "eqa train cnn"), ("vqa.pt", "eqa train vqa"))
    navs, files = {}, []
    for name in cfg.navigators:
        base = base_row(name)  # "lstm-q-ppo+Look": that checkpoint, looking before it answers
        if name == "Modular-CNN" or base != name:
            require_in_run(run_dir, (PERCEPTION_CKPT, "eqa train perception"))
            files.append(run_dir / PERCEPTION_CKPT)
        if base in BASELINE_ROWS or base in MODULAR_ROWS:
            continue
        path = run_dir / f"nav_{base}.pt"
        if not path.exists():
            raise FileNotFoundError(
                f"{path}: missing; train that navigator first or leave {name!r} out of "
                "--navigators (a checkpoint name such as lstm-q-ppo, with +Look to look "
                f"before answering, or one of {', '.join(BASELINE_ROWS + MODULAR_ROWS)})"
            )
        navs[name] = str(path)
        files.append(path)
    feats, ids, enc_key = question_features(data_dir, dataset, run_dir / "cnn.pt", progress)
    model, vqa_ck = load_answerer(run_dir / "vqa.pt", dataset, feats.shape[-1], kind="vqa")
    table = question_table(dataset, ids)
    expert_idx = np.flatnonzero(table["splits"] == "train")
    e_tokens, e_answers = torch.from_numpy(table["tokens"]), torch.from_numpy(table["answers"])
    gen = seed_everything(cfg.seed)
    rng = np.random.default_rng(cfg.seed)
    rows = list(cfg.navigators)
    t0 = time.perf_counter()
    train_jobs = rollout_jobs(dataset, "train", cfg.questions, rows, rng)
    val_jobs = rollout_jobs(dataset, "val", cfg.val_questions, rows, rng)
    store = JobStore(run_dir / EPISODES, rollout_key(dataset, enc_key, cfg, sorted(set(files))))
    bar = progress or silent
    with run_pool(run_dir, data_dir, navs, workers=workers) as pool:
        with bar("navigators' episodes (houses)", len(train_jobs) + len(val_jobs)) as adv:
            train = episode_stacks(pool, train_jobs, store, "train", adv)
            val = episode_stacks(pool, val_jobs, store, "val", adv)
    rollout_s = time.perf_counter() - t0
    # Rollouts run here (one worker) may draw from torch's generator; training draws the same
    # whether they ran, were read from the store, or ran in worker processes.
    torch.manual_seed(cfg.seed)

    def val_accuracy() -> float:
        scores = predict_answers(model, val["tokens"], val["frames"])
        return answer_metrics(ranks(scores, val["answers"].numpy()))["accuracy"]

    model.eval()
    start_acc = val_accuracy()
    opt = torch.optim.Adam(model.parameters(), lr=cfg.lr)
    last = run_dir / "vqa-nav_last.pt"
    epoch0, best_acc, best_state = (
        0,
        start_acc,
        {k: v.clone() for k, v in model.state_dict().items()},
    )
    ck = resume(last, cfg, model, opt, gen, dataset=dataset["fingerprint"], encoder=enc_key)
    if ck:
        epoch0, best_acc, best_state = ck["epoch"], ck["best_acc"], ck["best_state"]
    log = Logger(run_dir / "tb_vqa-nav", cfg, ("val/accuracy_on_navigator_frames",))
    n = len(train["answers"])
    steps = int(np.ceil(n / cfg.batch))
    with (progress or silent)("train vqa-nav", (cfg.epochs - epoch0) * steps) as adv:
        for epoch in range(epoch0, cfg.epochs):
            model.train()
            order = torch.randperm(n, generator=gen)
            total = 0.0
            for s in range(steps):
                idx = order[s * cfg.batch : (s + 1) * cfg.batch]
                ex = torch.from_numpy(
                    expert_idx[torch.randint(len(expert_idx), (len(idx),), generator=gen).numpy()]
                )
                logits, _ = model(train["tokens"][idx], train["frames"][idx])
                logits_e, _ = model(e_tokens[ex], feats[ex])
                loss = F.cross_entropy(logits, train["answers"][idx]) + F.cross_entropy(
                    logits_e, e_answers[ex]
                )
                opt.zero_grad()
                loss.backward()
                opt.step()
                total += loss.item()
                if s % 20 == 0:
                    log.scalar("batch/answer_loss", loss.item(), epoch * steps + s)
                adv(1)
            model.eval()
            acc = val_accuracy()
            log.epoch((epoch + 1) * steps, {"loss": total / steps},
                      {"accuracy_on_navigator_frames": acc})  # fmt: skip
            if acc > best_acc:
                best_acc = acc
                best_state = {k: v.clone() for k, v in model.state_dict().items()}
            save_last(
                last, cfg, model, opt, gen, epoch=epoch + 1, dataset=dataset["fingerprint"],
                encoder=enc_key, best_acc=best_acc, best_state=best_state,
            )  # fmt: skip
    model.load_state_dict(best_state)
    metrics = {
        "val_accuracy_before": round(start_acc, 4),
        "val_accuracy": round(best_acc, 4),
        "train_episodes": n,
        "val_episodes": len(val["answers"]),
        "rollout_seconds": round(rollout_s, 1),
        "train_seconds": round(time.perf_counter() - t0, 1),
    }
    save_checkpoint(
        run_dir / "vqa-nav.pt", kind="vqa-nav", model=model.state_dict(),
        config={**vqa_ck["config"], "vqa_nav": cfg.__dict__}, dataset=dataset["fingerprint"],
        encoder=enc_key, feature_dim=int(feats.shape[-1]), metrics=metrics,
    )  # fmt: skip
    store.remove()  # vqa-nav.pt is written: the episodes are not needed again
    log.close()
    return metrics
