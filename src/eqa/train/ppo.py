"""``eqa train ppo``: LSTM+Q-PPO, proximal policy optimisation of the best imitation navigator.

CleanRL's recurrent PPO, on the evaluation's batched lockstep runner:

1. sample ``houses`` train houses and ``questions`` questions in each, every question with a
   spawn drawn from ``spawns`` (T-10 / T-30 / T-50); roll the current policy out in worker
   processes (live rendering, actions sampled), recording every frame's CNN features;
2. one no-grad pass over the recorded sequences gives the old log-probabilities and the
   critic's values; rewards are the paper's (``eqa train rl``: answer reward on a right answer
   after stop, distance shaping, a step cost; optionally ``view_reward`` for stopping with the
   object in view); advantages by GAE(``gamma``, ``gae_lambda``);
3. ``epochs`` passes of clipped-ratio policy loss + value loss - entropy bonus over
   ``minibatches`` minibatches of whole episodes (the LSTM re-reads each from its warm-up).

The critic is a small MLP on the LSTM's (detached) outputs, so the imitation policy's features
are changed only by the policy loss. The run folder holds ``ppo_last.pt`` (resumable every
iteration) and ``nav_lstm-q-ppo.pt`` (the final navigator).
"""

from __future__ import annotations

import time
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch import nn

from eqa.data.format import DatasetRecord, load_dataset
from eqa.fileio import locked
from eqa.models.checkpoint import load_answerer, load_encoder, load_navigator, save_checkpoint
from eqa.models.cnn import Encoder
from eqa.models.nav import LSTMNav
from eqa.progress import silent
from eqa.rollout.episodes import Episode, HouseJob, run_jobs, run_pool
from eqa.train.common import Logger, require_in_run, resume, save_last, seed_everything
from eqa.train.rl import episode_rewards

ROW = "LSTM+Q-PPO"
STARTS = ("lstm-q-dagger", "lstm-q")  # imitation weights PPO starts from, the first one present
ANSWERERS = ("vqa", "vqa-nav")  # whose answers the answer reward trusts


@dataclass(frozen=True)
class PPOConfig:
    """Recurrent PPO of LSTM+Q."""

    preset: str
    """Name of the preset in eqa/configs/train.toml."""
    iterations: int
    """Rollout + update rounds."""
    houses: int
    """Train houses sampled per iteration."""
    questions: int
    """Questions per sampled house."""
    repeats: int = 4
    """Episodes sampled per question and spawn (they share most views: rendering is cached)."""
    lr: float = 0.0001
    """Adam learning rate."""
    gamma: float = 0.99
    """Discount."""
    gae_lambda: float = 0.95
    """GAE's lambda."""
    clip: float = 0.2
    """PPO's ratio clip."""
    epochs: int = 4
    """Passes over each iteration's episodes."""
    minibatches: int = 4
    """Minibatches (of whole episodes) per pass."""
    value_coef: float = 0.5
    """Weight of the value loss."""
    entropy_coef: float = 0.01
    """Weight of the entropy bonus."""
    max_grad_norm: float = 0.5
    """Gradient clipping."""
    target_kl: float = 0.05
    """Stop an iteration's passes once the approximate KL passes this."""
    answer_reward: float = 1.0
    """Reward for stopping where the VQA model answers correctly."""
    answer_credit: str = "correct"
    """"correct" (the paper) or "probability" (the VQA's probability of the truth)."""
    answerer: str = "vqa"
    """Whose answers pay: "vqa" (the paper's VQA, vqa.pt) or "vqa-nav" (the answerer for
    navigators' frames, vqa-nav.pt in the run folder, as ``eqa eval nav --nav-answerer``)."""
    shaping: float = 0.1
    """Reward per metre of geodesic progress towards the target."""
    step_penalty: float = 0.005
    """Cost of every action."""
    view_reward: float = 0.0
    """Reward for stopping with the question's object in view of the answer frames."""
    spawns: tuple[int, ...] = (10, 30, 50)
    """T-k spawns, drawn uniformly per question (the longest the path has)."""
    seed: int = 0
    """Seed of question sampling, action sampling and minibatches."""


class ActorCritic(nn.Module):
    """The LSTM+Q navigator (actor) and a value MLP on its LSTM outputs (critic)."""

    def __init__(self, actor: LSTMNav):
        super().__init__()
        self.actor = actor
        hidden = actor.rnn.hidden_size
        self.critic = nn.Sequential(nn.Linear(hidden, 128), nn.Tanh(), nn.Linear(128, 1))

    def forward(self, batch: dict[str, torch.Tensor]) -> tuple[torch.Tensor, torch.Tensor]:
        """Action logits (B, T, 4) and values (B, T) of padded recorded episodes."""
        lengths = batch["length"]
        q = self.actor.encode_question(batch["tokens"], len(lengths))
        out = self.actor.padded_outputs(batch["frames"], batch["prev"], q, lengths)
        return self.actor.head(out), self.critic(out.detach()).squeeze(-1)


def sample_jobs(dataset: DatasetRecord, cfg: PPOConfig, rng: np.random.Generator) -> list[HouseJob]:
    """One iteration's rollouts: ``houses`` train houses, ``questions`` questions each."""
    shortest = min(cfg.spawns)
    fits = lambda q: len(q["expert"]["actions"]) >= shortest  # noqa: E731
    houses = [h for h in dataset["splits"]["train"] if any(map(fits, dataset["questions"][h]))]
    if not houses:
        raise ValueError(f"the dataset has no train question with a path of {shortest} actions")
    jobs = []
    for hid in rng.choice(houses, size=min(cfg.houses, len(houses)), replace=False):
        qs = [q for q in dataset["questions"][hid] if fits(q)]
        pick = rng.choice(len(qs), size=min(cfg.questions, len(qs)), replace=False)
        wanted = rng.choice(cfg.spawns, size=len(pick))
        k_of = [
            max(k for k in cfg.spawns if k <= min(len(qs[i]["expert"]["actions"]), w))
            for i, w in zip(pick, wanted, strict=True)
        ]
        for k in sorted(set(k_of)):
            ids = [qs[i]["id"] for i, kk in zip(pick, k_of, strict=True) if kk == k]
            # the visible share only where the view reward needs it
            jobs.append(HouseJob(str(hid), ids, [f"T{k}"], [ROW], sample=True, record=True,
                                 repeats=cfg.repeats, diagnostics=cfg.view_reward > 0))  # fmt: skip
    return jobs


def episode_batch(episodes: list[Episode], cfg: PPOConfig) -> dict[str, torch.Tensor]:
    """Recorded episodes, padded: frames, previous and own actions, own steps, rewards, lengths."""
    recs = [e.record for e in episodes]
    n, tmax = len(recs), max(len(r["actions"]) for r in recs)
    d = recs[0]["frames"].shape[-1]
    frames = torch.zeros(n, tmax, d)
    prev = torch.zeros(n, tmax, dtype=torch.long)
    actions = torch.zeros(n, tmax, dtype=torch.long)
    own = torch.zeros(n, tmax, dtype=torch.bool)
    rewards = torch.zeros(n, tmax)
    for i, (e, r) in enumerate(zip(episodes, recs, strict=True)):
        t, w = len(r["actions"]), r["warmup"]
        frames[i, :t] = torch.from_numpy(r["frames"])
        a = torch.tensor(r["actions"])
        actions[i, :t] = a
        prev[i, 0] = r["first_prev"]
        prev[i, 1:t] = a[:-1]
        own[i, w:t] = True
        rewards[i, w:t] = torch.from_numpy(episode_rewards(e, cfg)).float()  # type: ignore[arg-type]
    tokens = torch.tensor(np.array([r["tokens"] for r in recs]))
    length = torch.tensor([len(r["actions"]) for r in recs])
    return {"frames": frames, "prev": prev, "actions": actions, "own": own,
            "rewards": rewards, "tokens": tokens, "length": length}  # fmt: skip


def gae(
    rewards: torch.Tensor, values: torch.Tensor, own: torch.Tensor, gamma: float, lam: float
) -> tuple[torch.Tensor, torch.Tensor]:
    """Advantages and returns over each episode's own steps (0 after the last one)."""
    adv = torch.zeros_like(rewards)
    last = torch.zeros(rewards.shape[0])
    next_value = torch.zeros(rewards.shape[0])
    for t in range(rewards.shape[1] - 1, -1, -1):
        m = own[:, t].float()
        delta = rewards[:, t] + gamma * next_value - values[:, t]
        last = m * (delta + gamma * lam * last)
        adv[:, t] = last
        next_value = torch.where(own[:, t], values[:, t], next_value)
    return adv, adv + values


def ppo_update(
    ac: ActorCritic, opt: torch.optim.Optimizer, batch: dict, cfg: PPOConfig, gen: torch.Generator
) -> dict[str, float]:
    """The PPO passes over one iteration's episodes; returns losses and diagnostics."""
    own = batch["own"]
    with torch.no_grad():
        logits, values = ac(batch)
        old_logp = torch.log_softmax(logits, -1).gather(-1, batch["actions"][..., None])[..., 0]
    adv, returns = gae(batch["rewards"], values, own, cfg.gamma, cfg.gae_lambda)
    sel = adv[own]
    adv = torch.where(own, (adv - sel.mean()) / (sel.std() + 1e-8), adv)
    n = len(own)
    stats: dict[str, list[float]] = {"policy": [], "value": [], "entropy": [], "kl": [], "clip": []}
    stopped_early = False
    for _ in range(cfg.epochs):
        order = torch.randperm(n, generator=gen)
        for mb in order.chunk(cfg.minibatches):
            sub = {k: v[mb] for k, v in batch.items()}
            m = own[mb]
            logits, v = ac(sub)
            logp_all = torch.log_softmax(logits, -1)
            logp = logp_all.gather(-1, sub["actions"][..., None])[..., 0]
            log_ratio = (logp - old_logp[mb])[m]
            ratio = log_ratio.exp()
            a = adv[mb][m]
            pg = torch.max(-a * ratio, -a * ratio.clamp(1 - cfg.clip, 1 + cfg.clip)).mean()
            v_loss = 0.5 * ((v[m] - returns[mb][m]) ** 2).mean()
            entropy = -(logp_all.exp() * logp_all).sum(-1)[m].mean()
            loss = pg + cfg.value_coef * v_loss - cfg.entropy_coef * entropy
            opt.zero_grad()
            loss.backward()
            norm = nn.utils.clip_grad_norm_(ac.parameters(), cfg.max_grad_norm)
            if torch.isfinite(loss) and torch.isfinite(norm):
                opt.step()
            with torch.no_grad():
                kl = ((ratio - 1) - log_ratio).mean().item()  # CleanRL's approx_kl
            clipped = ((ratio - 1).abs() > cfg.clip).float().mean().item()
            for k, x in (("policy", pg.item()), ("value", v_loss.item()),
                         ("entropy", entropy.item()), ("kl", kl), ("clip", clipped)):  # fmt: skip
                stats[k].append(x)
        if np.mean(stats["kl"][-cfg.minibatches :]) > cfg.target_kl:
            stopped_early = True
            break
    out = {k: float(np.mean(v)) for k, v in stats.items()}
    out["early_stop"] = float(stopped_early)
    return out


def start_weights(run_dir: Path) -> tuple[Path, str]:
    """The imitation navigator PPO starts from: DAgger's if the run has it, else LSTM+Q's."""
    for kind in STARTS:
        path = run_dir / f"nav_{kind}.pt"
        if path.exists():
            return path, kind
    raise FileNotFoundError(
        f"{run_dir}: has neither nav_lstm-q-dagger.pt nor nav_lstm-q.pt; run "
        f"`eqa train nav --model lstm-q --run {run_dir}` (and `eqa train dagger`) first"
    )


@locked("run_dir", "eqa train ppo")
def train_ppo(
    cfg: PPOConfig, data_dir, run_dir, workers: int | None = None, progress=None
) -> dict[str, Any]:
    """PPO from the run's best imitation navigator (resumable); returns summary numbers."""
    data_dir, run_dir = Path(data_dir), Path(run_dir)
    dataset = load_dataset(data_dir)
    require_in_run(run_dir, ("cnn.pt", "eqa train cnn"), ("vqa.pt", "eqa train vqa"))
    if cfg.answerer not in ANSWERERS:
        raise ValueError(f"answerer {cfg.answerer!r}: choose {' or '.join(ANSWERERS)}")
    nav_vqa = cfg.answerer == "vqa-nav"
    if nav_vqa:
        require_in_run(run_dir, ("vqa-nav.pt", "eqa train vqa-nav"))
    start, kind = start_weights(run_dir)
    actor, il_ck = load_navigator(start, dataset, kind=kind)
    if not isinstance(actor, LSTMNav) or actor.question is None:
        raise ValueError(f"{start}: PPO trains an LSTM+Q navigator, this one is not")
    cnn = load_encoder(run_dir / "cnn.pt")[1]
    dim = Encoder.feature_dim(cnn["config"]["size"])
    load_answerer(run_dir / "vqa.pt", dataset, dim, "vqa")
    if nav_vqa:
        load_answerer(run_dir / "vqa-nav.pt", dataset, dim, "vqa-nav")
    gen = seed_everything(cfg.seed)
    ac = ActorCritic(actor)
    opt = torch.optim.Adam(ac.parameters(), lr=cfg.lr, eps=1e-5)
    rng = np.random.default_rng(cfg.seed)
    state: dict[str, Any] = {"iteration": 0, "steps": 0, "seconds": 0.0}
    last = run_dir / "ppo_last.pt"
    ck = resume(last, cfg, ac, opt, gen, dataset=dataset["fingerprint"], start=str(kind))
    if ck:
        rng.bit_generator.state = ck["rng"]
        state = ck["state"]
    log = Logger(run_dir / "tb_ppo", cfg, ("reward/episode", "success/answered_correctly"))
    with (
        run_pool(run_dir, data_dir, {ROW: start}, {ROW: kind}, workers, nav_vqa=nav_vqa) as pool,
        (progress or silent)("PPO iterations", cfg.iterations - state["iteration"]) as adv,
    ):
        for it in range(state["iteration"], cfg.iterations):
            t0 = time.perf_counter()
            jobs = sample_jobs(dataset, cfg, rng)
            weights = {ROW: {k: v.detach().clone() for k, v in ac.actor.state_dict().items()}}
            for k, j in enumerate(jobs):  # a sampling seed per job
                j.seed = (cfg.seed * 100_003 + it) * 1_000 + k
            episodes = [e for e in run_jobs(pool, jobs, weights) if e.record["frames"] is not None]
            t_roll = time.perf_counter() - t0
            batch = episode_batch(episodes, cfg)
            ac.train()
            stats = ppo_update(ac, opt, batch, cfg, gen)
            seconds = time.perf_counter() - t0
            n_steps = int(batch["own"].sum())
            state["steps"] += n_steps
            state["seconds"] += seconds
            total = batch["rewards"].sum(1).numpy()
            correct = np.mean([e.stopped and int(np.argmax(e.scores)) == e.answer
                               for e in episodes])  # fmt: skip
            d_t = np.nanmean([e.distances[-1] if np.isfinite(e.distances[-1]) else np.nan
                              for e in episodes])  # fmt: skip
            for tag, v in (("reward/episode", total.mean()), ("success/answered_correctly",
                           correct), ("distance/d_T", d_t),
                           ("stop/share", np.mean([e.stopped for e in episodes])),
                           ("speed/steps_per_second", n_steps / seconds),
                           ("speed/rollout_share", t_roll / seconds),
                           *((f"ppo/{k}", x) for k, x in stats.items())):  # fmt: skip
                log.scalar(tag, float(v), it)
            state["iteration"] = it + 1
            save_last(last, cfg, ac, opt, gen, dataset=dataset["fingerprint"], start=str(kind),
                      rng=rng.bit_generator.state, state=state)  # fmt: skip
            adv(1)
    metrics = {
        "iterations": state["iteration"],
        "start": kind,
        "rollout_steps": state["steps"],
        "train_seconds": round(state["seconds"], 1),
        "steps_per_second": round(state["steps"] / max(state["seconds"], 1e-9), 1),
    }
    save_checkpoint(
        run_dir / "nav_lstm-q-ppo.pt", kind="nav:lstm-q-ppo", model=ac.actor.state_dict(),
        config={**il_ck["config"], "ppo": asdict(cfg)}, dataset=dataset["fingerprint"],
        encoder=il_ck["encoder"], feature_dim=il_ck["feature_dim"],
        vocab_size=il_ck["vocab_size"], metrics=metrics,
    )  # fmt: skip
    log.close()
    return metrics
