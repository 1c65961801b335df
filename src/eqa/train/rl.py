"""``eqa train rl``: PACMAN-RL+Q, REINFORCE fine-tuning of the imitation-trained PACMAN.

Each iteration samples train questions, spawns their agents T-k actions before the end of the
expert path (k from a curriculum) and rolls out the current policy in worker processes with live
rendering, sampling both planner and controller decisions. Rewards (REFERENCE.md, "Models"):

- ``answer_reward`` at the end when the agent chose stop and the frozen VQA answers correctly
  (or, with ``answer_credit = "probability"``, times the probability it gives the right answer);
- ``shaping`` x the decrease of geodesic distance to the target region at every action;
- ``-step_penalty`` per action (against overshooting);
- ``view_reward`` at the end when the agent chose stop and the question's object covers at least
  ``VISIBLE_SHARE`` of one of the frames the answerer reads (the semantic render, free at
  training time; 0 by default, the paper's reward).

Returns are discounted (``gamma``); every decision at step t is weighted by G_t minus a moving
average baseline. The curriculum starts at T-10 and adds the next farther spawn (20, 30, 40,
50) when the moving-average reward of the current level passes ``promote_reward``. The run
folder holds ``rl_last.pt`` (resumable) and ``nav_pacman-rl.pt`` (the final policy).
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch

from eqa.data.format import DatasetRecord, load_dataset
from eqa.fileio import locked
from eqa.models.checkpoint import load_answerer, load_encoder, load_navigator, save_checkpoint
from eqa.models.cnn import Encoder
from eqa.models.nav import Hierarchy, pacman_logprobs
from eqa.progress import silent
from eqa.rollout.episodes import VISIBLE_SHARE, Episode, HouseJob, run_jobs, run_pool
from eqa.train.common import Logger, require_in_run, resume, save_last, seed_everything

LEVELS = (10, 20, 30, 40, 50)
ROW = "PACMAN-RL+Q"


@dataclass(frozen=True)
class RLConfig:
    """REINFORCE fine-tuning of PACMAN."""

    preset: str
    """Name of the preset in eqa/configs/train.toml."""
    iterations: int
    """Policy updates."""
    houses: int
    """Train houses sampled per iteration."""
    questions: int
    """Questions per sampled house (each one episode)."""
    lr: float
    """Adam learning rate."""
    gamma: float = 0.99
    """Discount."""
    answer_reward: float = 1.0
    """Reward for stopping where the VQA model answers correctly."""
    answer_credit: str = "correct"
    """"correct": answer_reward when the top answer is right (the paper); "probability":
    answer_reward x the answerer's probability of the right answer (denser)."""
    shaping: float = 0.1
    """Reward per metre of geodesic progress towards the target."""
    step_penalty: float = 0.005
    """Cost of every action."""
    view_reward: float = 0.0
    """Reward for stopping with the question's object in view of the answer frames."""
    baseline_momentum: float = 0.9
    """Moving-average baseline: b <- m b + (1 - m) mean return."""
    promote_reward: float = 0.45
    """Moving-average episode reward at which the curriculum spawns farther."""
    seed: int = 0
    """Seed of question sampling and action sampling."""


def discounted(rewards: np.ndarray, gamma: float) -> np.ndarray:
    """G_t = sum_k gamma^k r_{t+k}."""
    out = np.zeros(len(rewards))
    g = 0.0
    for t in range(len(rewards) - 1, -1, -1):
        g = rewards[t] + gamma * g
        out[t] = g
    return out


def episode_rewards(e: Episode, cfg: RLConfig) -> np.ndarray:
    """Reward of each of the episode's own actions."""
    d = np.asarray(e.distances, dtype=float)
    # No shaping across a step whose distance is unknown (off the grid's free cells).
    with np.errstate(invalid="ignore"):
        progress = np.nan_to_num(d[:-1] - d[1:], nan=0.0, posinf=0.0, neginf=0.0)
    r = cfg.shaping * progress - cfg.step_penalty
    if e.stopped and len(r):
        if cfg.answer_credit == "probability":
            p = np.exp(e.scores - e.scores.max())
            r[-1] += cfg.answer_reward * float(p[e.answer] / p.sum())
        elif int(np.argmax(e.scores)) == e.answer:
            r[-1] += cfg.answer_reward
        if e.visible >= VISIBLE_SHARE:  # NaN (a question about a room) compares False
            r[-1] += cfg.view_reward
    return r


def reinforce_loss(logp: torch.Tensor, advantage: torch.Tensor) -> torch.Tensor:
    """REINFORCE: minimising it raises the log-probability of decisions with positive advantage."""
    return -(advantage.detach() * logp).mean()


def policy_loss(model, episodes: list[Episode], cfg: RLConfig, baseline: float):
    """REINFORCE loss over the episodes' own decisions, their returns and mean return."""
    recs = [e.record for e in episodes]
    tmax = max(len(r["actions"]) for r in recs)
    d = recs[0]["frames"].shape[-1]
    frames = torch.zeros(len(recs), tmax, d)
    actions = torch.zeros(len(recs), tmax, dtype=torch.long)
    for i, r in enumerate(recs):
        frames[i, : len(r["actions"])] = torch.from_numpy(r["frames"])
        actions[i, : len(r["actions"])] = torch.tensor(r["actions"])
    tokens = torch.tensor([r["tokens"] for r in recs])
    first_prev = torch.tensor([r["first_prev"] for r in recs])
    hier: list[Hierarchy] = [r["hierarchy"] for r in recs]
    q = model.encode_question(tokens, len(recs))
    planner, controller = pacman_logprobs(model, q, frames, actions, first_prev, hier)
    logps, advs, returns = [], [], []
    for e, r, h, lp, lc in zip(episodes, recs, hier, planner, controller, strict=True):
        g = discounted(episode_rewards(e, cfg), cfg.gamma)
        returns.append(g[0] if len(g) else 0.0)
        w = r["warmup"]
        for times, lps in ((h.planner_t, lp), (h.controller_t, lc)):
            own = times >= w
            if own.any():
                logps.append(lps[torch.from_numpy(own)])
                advs.append(torch.from_numpy(g[times[own] - w] - baseline).float())
    logp, adv = torch.cat(logps), torch.cat(advs)
    loss = reinforce_loss(logp, adv)
    return loss, np.asarray(returns), float(adv.mean() + baseline)


def sample_jobs(
    dataset: DatasetRecord, cfg: RLConfig, rng: np.random.Generator, level: int
) -> list[HouseJob]:
    """One iteration's rollouts: ``houses`` train houses, ``questions`` questions each.

    Each question gets a T-k of the curriculum; one whose path is shorter than k takes the
    farthest level its path has (questions shorter than T-10 are never sampled).
    """
    fits = lambda q: len(q["expert"]["actions"]) >= LEVELS[0]  # noqa: E731
    houses = [
        h for h in dataset["splits"]["train"] if any(map(fits, dataset["questions"].get(h, [])))
    ]
    if not houses:
        raise ValueError(f"the dataset has no train question with a path of {LEVELS[0]} actions")
    jobs = []
    for hid in rng.choice(houses, size=min(cfg.houses, len(houses)), replace=False):
        qs = [q for q in dataset["questions"][hid] if fits(q)]
        pick = rng.choice(len(qs), size=min(cfg.questions, len(qs)), replace=False)
        spawn = rng.choice(LEVELS[: level + 1], size=len(pick))  # each question its own T-k
        for j, i in enumerate(pick):
            n = len(qs[i]["expert"]["actions"])
            spawn[j] = max(k for k in LEVELS if k <= min(n, spawn[j]))
        for k in sorted({int(x) for x in spawn}):
            ids = [qs[i]["id"] for i in pick[spawn == k]]
            # the visible share only where the view reward needs it
            jobs.append(HouseJob(str(hid), ids, [f"T{k}"], [ROW], diagnostics=cfg.view_reward > 0))
    return jobs


@locked("run_dir", "eqa train rl")
def train_rl(
    cfg: RLConfig, data_dir, run_dir, workers: int | None = None, progress=None
) -> dict[str, Any]:
    """Fine-tune ``run_dir/nav_pacman.pt`` with REINFORCE (resumable); returns summary numbers."""
    data_dir, run_dir = Path(data_dir), Path(run_dir)
    dataset = load_dataset(data_dir)
    il = run_dir / "nav_pacman.pt"
    require_in_run(
        run_dir,
        ("cnn.pt", "eqa train cnn"),
        ("vqa.pt", "eqa train vqa"),
        ("nav_pacman.pt", "eqa train nav --model pacman"),
    )
    model, il_ck = load_navigator(il, dataset, kind="pacman")
    # Check the encoder and the answerer here, not first in the workers.
    cnn = load_encoder(run_dir / "cnn.pt")[1]
    load_answerer(run_dir / "vqa.pt", dataset, Encoder.feature_dim(cnn["config"]["size"]), "vqa")
    model.train()
    gen = seed_everything(cfg.seed)
    opt = torch.optim.Adam(model.parameters(), lr=cfg.lr)
    rng = np.random.default_rng(cfg.seed)
    state = {"iteration": 0, "baseline": 0.0, "level": 0, "avg_reward": 0.0}
    last = run_dir / "rl_last.pt"
    ck = resume(last, cfg, model, opt, gen, dataset=dataset["fingerprint"])
    if ck:
        rng.bit_generator.state = ck["rng"]
        state = ck["state"]
    log = Logger(run_dir / "tb_rl", cfg, ("reward/episode", "success/answered_correctly"))
    t0 = time.perf_counter()
    steps = 0
    with (
        run_pool(run_dir, data_dir, {ROW: il}, {ROW: "pacman"}, workers) as pool,
        (progress or silent)("RL iterations", cfg.iterations - state["iteration"]) as adv,
    ):
        for it in range(state["iteration"], cfg.iterations):
            jobs = sample_jobs(dataset, cfg, rng, state["level"])
            weights = {ROW: {k: v.detach().clone() for k, v in model.state_dict().items()}}
            for k, j in enumerate(jobs):  # a sampling seed per job (house and spawn)
                j.sample, j.record, j.seed = True, True, (cfg.seed * 100_003 + it) * 1_000 + k
            episodes = run_jobs(pool, jobs, weights)
            episodes = [e for e in episodes if e.record["frames"] is not None]
            steps += sum(len(e.actions) for e in episodes)
            loss, returns, mean_g = policy_loss(model, episodes, cfg, state["baseline"])
            opt.zero_grad()
            loss.backward()
            norm = torch.nn.utils.clip_grad_norm_(model.parameters(), 1.0)
            if torch.isfinite(loss) and torch.isfinite(norm):  # never step into NaN weights
                opt.step()
            m = cfg.baseline_momentum
            state["baseline"] = m * state["baseline"] + (1 - m) * mean_g
            total = np.array([episode_rewards(e, cfg).sum() for e in episodes])
            state["avg_reward"] = m * state["avg_reward"] + (1 - m) * float(total.mean())
            state["avg_n"] = state.get("avg_n", 0) + 1
            level_reward = state["avg_reward"] / (1 - m ** state["avg_n"])  # bias-corrected
            correct = np.mean(
                [e.stopped and int(np.argmax(e.scores)) == e.answer for e in episodes]
            )
            d_t = np.mean([e.distances[-1] for e in episodes if np.isfinite(e.distances[-1])])
            for tag, v in (("reward/episode", total.mean()), ("reward/moving_average",
                           level_reward), ("success/answered_correctly", correct),
                           ("distance/d_T", d_t), ("curriculum/level", LEVELS[state["level"]]),
                           ("stop/share", np.mean([e.stopped for e in episodes])),
                           ("losses/reinforce", loss.item())):  # fmt: skip
                log.scalar(tag, float(v), it)
            if (
                state["avg_n"] >= 10
                and level_reward >= cfg.promote_reward
                and state["level"] < len(LEVELS) - 1
            ):
                state["level"] += 1
                state["avg_reward"], state["avg_n"] = 0.0, 0
            state["iteration"] = it + 1
            if (it + 1) % 10 == 0 or it + 1 == cfg.iterations:
                save_last(
                    last, cfg, model, opt, gen, dataset=dataset["fingerprint"],
                    rng=rng.bit_generator.state, state=state,
                )  # fmt: skip
            adv(1)
    seconds = time.perf_counter() - t0
    corr = 1 - cfg.baseline_momentum ** max(1, state.get("avg_n", 1))
    metrics = {"iterations": state["iteration"], "curriculum_level": LEVELS[state["level"]],
               "moving_average_reward": round(state["avg_reward"] / corr, 4),
               "train_seconds": round(seconds, 1), "rollout_steps": steps}  # fmt: skip
    save_checkpoint(
        run_dir / "nav_pacman-rl.pt", kind="nav:pacman-rl", model=model.state_dict(),
        config={**il_ck["config"], "rl": cfg.__dict__}, dataset=dataset["fingerprint"],
        encoder=il_ck["encoder"], feature_dim=il_ck["feature_dim"],
        vocab_size=il_ck["vocab_size"], metrics=metrics,
    )  # fmt: skip
    log.close()
    return metrics
