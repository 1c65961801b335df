"""``eqa train dagger``: LSTM+Q-DAgger, the imitation navigator corrected on its own states.

Behaviour cloning sees only states on the expert's path; once the navigator leaves it, it has
never been told what to do (Ross et al. 2011, DAgger). The expert here is exact anywhere: one
backward search from the target's view gives the shortest action count from every (position,
heading), and :class:`eqa.expert.policy.ExpertPolicy` turns it into the best action from the
agent's actual pose. Each round:

1. roll out the current navigator (greedy, live rendering, the evaluation's runner) from T-k
   spawns of sampled train questions, k drawn from 10..50;
2. label every state it visited with the expert's action there (STOP facing the view's
   heading within 0.3 m of its position);
3. add those episodes to the aggregated set and train on it and on the expert path ends, from
   the current weights.

The run folder holds ``dagger_last.pt`` (resumable after every round: model, optimiser,
aggregated episodes) and ``nav_lstm-q-dagger.pt`` (the final navigator).
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch

from eqa.data.format import DatasetRecord, load_dataset
from eqa.data.pathfeats import path_features
from eqa.expert.policy import ExpertPolicy
from eqa.fileio import locked
from eqa.models.checkpoint import load_navigator, save_checkpoint
from eqa.models.nav import START
from eqa.progress import silent
from eqa.rollout.episodes import HouseJob, RolloutWorker, deal, run_pool
from eqa.train.common import Logger, require_in_run, resume, save_last, seed_everything
from eqa.train.nav import PathData, nav_loss

ROW = "LSTM+Q-DAgger"
SPAWNS = (10, 20, 30, 40, 50)


@dataclass(frozen=True)
class DaggerConfig:
    """DAgger rounds on top of the imitation-trained LSTM+Q."""

    preset: str
    """Name of the preset in eqa/configs/train.toml."""
    rounds: int
    """Roll out, label, aggregate, retrain: this many times."""
    questions: int
    """Train questions rolled out per round (one spawn each)."""
    epochs: int
    """Passes over the aggregated episodes per round."""
    batch: int = 32
    """Episodes (and as many expert path ends) per optimisation step."""
    lr: float = 5e-4
    """Adamax learning rate."""
    stop_weight: float = 10.0
    """Loss weight of the stop action."""
    seed: int = 0
    """Seed of question and spawn sampling and batch order."""


class DaggerWorker(RolloutWorker):
    """A rollout worker that also labels the states its episodes visit with the expert."""

    def __init__(self, **kw):
        """As :class:`RolloutWorker`; expert policies are cached per target view."""
        super().__init__(**kw)
        self.experts: dict[tuple, ExpertPolicy] = {}

    def expert(self, hid: str, pose: list) -> ExpertPolicy:
        """The expert towards the view ``pose`` in house ``hid`` (cached, about 0.15 s each)."""
        key = (hid, *pose)
        if key not in self.experts:
            if len(self.experts) >= 16:  # a search tree holds ~300k states (~15 MB)
                self.experts.pop(next(iter(self.experts)))
            self.experts[key] = ExpertPolicy(self.house(hid)[2], pose)
        return self.experts[key]

    def run_labelled(self, bundle: dict) -> list[dict]:
        """Run the bundle's jobs; per episode its frames, actions taken and expert labels.

        Arrays are numpy, pickled by value (tensors would each take a file descriptor).
        """
        out = []
        for job, (eps, _) in zip(bundle["jobs"], self.run_bundle(bundle), strict=True):
            by_id = {q["id"]: q for q in self.dataset["questions"][job.house]}
            for e in eps:
                rec = e.record
                if rec["frames"] is None or not e.actions:
                    continue
                q = by_id[e.question]
                labels = self.expert(job.house, q["target"]["pose"]).actions(
                    e.poses[: len(e.actions)]
                )
                taken = np.asarray(rec["actions"], dtype=np.int64)
                own = taken[rec["warmup"] :]
                out.append({
                    "frames": rec["frames"].astype(np.float16),
                    "prev": np.concatenate([[rec["first_prev"]], taken[:-1]]).astype(np.int64),
                    "labels": np.concatenate([taken[: rec["warmup"]], labels]).astype(np.int64),
                    "tokens": np.asarray(rec["tokens"], dtype=np.int64),
                    "stopped": bool(e.stopped),
                    "final_distance": float(e.distances[-1]),
                    "agree": int(((labels == own) & (labels >= 0)).sum()),
                    "labelled": int((labels >= 0).sum()),
                })  # fmt: skip
        return out


def sample_jobs(dataset: DatasetRecord, n: int, rng: np.random.Generator) -> list[HouseJob]:
    """``n`` train questions, each from one T-k (k in SPAWNS, at most its path's length)."""
    pool = [
        (h, q) for h in dataset["splits"]["train"] for q in dataset["questions"].get(h, [])
        if len(q["expert"]["actions"]) >= SPAWNS[0]
    ]  # fmt: skip
    if not pool:
        raise ValueError(f"the dataset has no train question with a path of {SPAWNS[0]} actions")
    picks = rng.choice(len(pool), size=min(n, len(pool)), replace=False)
    by_job: dict[tuple[str, int], list[str]] = {}
    for i in sorted(picks):
        h, q = pool[i]
        k = int(rng.choice([s for s in SPAWNS if s <= len(q["expert"]["actions"])]))
        by_job.setdefault((h, k), []).append(q["id"])
    return [HouseJob(h, ids, [f"T{k}"], [ROW], record=True) for (h, k), ids in by_job.items()]


def as_tensors(e: dict) -> dict:
    """An episode from a worker with its arrays as tensors (what checkpoints may hold)."""
    return {k: torch.from_numpy(v) if isinstance(v, np.ndarray) else v for k, v in e.items()}


def sequence_batch(episodes: list[dict], idx) -> dict[str, torch.Tensor]:
    """Aggregated episodes ``idx`` right-padded into one batch for :func:`nav_loss`."""
    eps = [episodes[int(i)] for i in idx]
    t = max(len(e["labels"]) for e in eps)
    d = eps[0]["frames"].shape[-1]
    frames = torch.zeros(len(eps), t, d)
    prev = torch.full((len(eps), t), START, dtype=torch.long)
    acts = torch.zeros(len(eps), t, dtype=torch.long)
    valid = torch.zeros(len(eps), t, dtype=torch.bool)
    for b, e in enumerate(eps):
        n = len(e["labels"])
        frames[b, :n] = e["frames"].float()
        prev[b, :n] = e["prev"]
        labels = e["labels"]
        acts[b, :n] = labels.clamp(min=0)
        valid[b, :n] = labels >= 0
    tokens = torch.stack([e["tokens"] for e in eps])
    return {"frames": frames, "prev": prev, "actions": acts, "valid": valid, "tokens": tokens}


@locked("run_dir", "eqa train dagger")
def train_dagger(
    cfg: DaggerConfig, data_dir, run_dir, workers: int | None = None, progress=None
) -> dict[str, Any]:
    """DAgger from ``run_dir/nav_lstm-q.pt`` (resumable per round); returns summary numbers."""
    data_dir, run_dir = Path(data_dir), Path(run_dir)
    dataset = load_dataset(data_dir)
    il = run_dir / "nav_lstm-q.pt"
    require_in_run(
        run_dir,
        ("cnn.pt", "eqa train cnn"),
        ("vqa.pt", "eqa train vqa"),
        ("nav_lstm-q.pt", "eqa train nav --model lstm-q"),
    )
    model, il_ck = load_navigator(il, dataset, kind="lstm-q")
    feats, ids, enc_key = path_features(data_dir, run_dir / "cnn.pt", progress)
    if enc_key != il_ck["encoder"]:
        raise ValueError(f"{il}: trained on another encoder than {run_dir / 'cnn.pt'}; retrain it")
    expert = PathData(dataset, feats, ids, "train")
    lo, hi = il_ck["config"]["min_window"], il_ck["config"]["max_window"]  # as imitation had them
    gen = seed_everything(cfg.seed)
    opt = torch.optim.Adamax(model.parameters(), lr=cfg.lr)
    rng = np.random.default_rng(cfg.seed)
    last = run_dir / "dagger_last.pt"
    aggregated: list[dict] = []
    history: list[dict] = []
    round0 = 0
    ck = resume(last, cfg, model, opt, gen, dataset=dataset["fingerprint"], encoder=enc_key)
    if ck:
        round0, history = ck["round"], ck["history"]
        rng.bit_generator.state = ck["rng"]
        aggregated = ck["episodes"]
    log = Logger(run_dir / "tb_dagger", cfg, ("dagger/label_agreement", "dagger/d_T"))
    t0 = time.perf_counter()
    steps_rolled = 0
    with (
        run_pool(run_dir, data_dir, {ROW: il}, {ROW: "lstm-q"}, workers, DaggerWorker) as pool,
        (progress or silent)("DAgger rounds", cfg.rounds - round0) as adv,
    ):
        for rnd in range(round0, cfg.rounds):
            jobs = sample_jobs(dataset, cfg.questions, rng)
            weights = {ROW: {k: v.detach().clone() for k, v in model.state_dict().items()}}
            # One job per bundle, in job order: the aggregate, and so the minibatches, do not
            # depend on the number of workers.
            new = [
                as_tensors(e)
                for res in deal(pool, DaggerWorker.run_labelled, jobs, weights)
                for e in res
            ]
            steps_rolled += sum(len(e["labels"]) for e in new)
            fin = np.array([e["final_distance"] for e in new])
            stats = {
                "round": rnd + 1,
                "episodes": len(new),
                "stop": float(np.mean([e["stopped"] for e in new])),
                "d_T": float(np.nanmean(np.where(np.isfinite(fin), fin, np.nan))),
                # Share of the navigator's own actions that were the expert's.
                "label_agreement": sum(e["agree"] for e in new)
                / max(1, sum(e["labelled"] for e in new)),
            }
            aggregated += new
            model.train()
            losses = []
            for _ in range(cfg.epochs):
                order = torch.randperm(len(aggregated), generator=gen)
                for s in range(0, len(order), cfg.batch):
                    loss, _ = nav_loss(
                        model, "lstm-q", sequence_batch(aggregated, order[s : s + cfg.batch]),
                        cfg.stop_weight,
                    )  # fmt: skip
                    idx = torch.randint(len(expert), (cfg.batch,), generator=gen)
                    windows = torch.randint(lo, hi + 1, (cfg.batch,), generator=gen)
                    loss_e, _ = nav_loss(
                        model, "lstm-q", expert.batch(idx, windows), cfg.stop_weight
                    )
                    opt.zero_grad()
                    (loss + loss_e).backward()
                    torch.nn.utils.clip_grad_norm_(model.parameters(), 5.0)
                    opt.step()
                    losses.append(loss.item())
            model.eval()
            stats["loss"] = float(np.mean(losses))
            history.append(stats)
            for k, v in stats.items():
                log.scalar(f"dagger/{k}", float(v), rnd + 1)
            save_last(
                last, cfg, model, opt, gen, dataset=dataset["fingerprint"], encoder=enc_key,
                round=rnd + 1, history=history, rng=rng.bit_generator.state, episodes=aggregated,
            )  # fmt: skip
            adv(1)
    metrics = {
        "rounds": len(history),
        "history": history,
        "aggregated_episodes": len(aggregated),
        "train_seconds": round(time.perf_counter() - t0, 1),
        "rollout_steps": steps_rolled,
    }
    save_checkpoint(
        run_dir / "nav_lstm-q-dagger.pt", kind="nav:lstm-q-dagger", model=model.state_dict(),
        config={**il_ck["config"], "dagger": cfg.__dict__}, dataset=dataset["fingerprint"],
        encoder=enc_key, feature_dim=il_ck["feature_dim"], vocab_size=il_ck["vocab_size"],
        metrics=metrics,
    )  # fmt: skip
    log.close()
    return metrics
