"""Navigating agents for batches of episodes: the learned navigators and the baselines.

Every agent acts for many episodes at once. ``start(tokens)`` begins a batch; each call of
``step(idx, feats, forced)`` advances the episodes ``idx`` by one action, given the features of
the frame each one sees (None for agents that do not look). With ``forced`` the agent is
teacher-forced: it takes those actions and updates its memory as if it had chosen them (the
warm-up over the expert steps before a spawn). PACMAN records its planner and controller
decisions, so that RL can recompute their log-probabilities.
"""

from __future__ import annotations

import numpy as np
import torch

from eqa.models.nav import (
    FORCED,
    MAX_REPEATS,
    N_FRAMES,
    START,
    STOP,
    Hierarchy,
    LSTMNav,
    Pacman,
    ReactiveNav,
)
from eqa.sim.agent import FORWARD


class Agent:
    """Base class; subclasses set ``needs_features`` and implement ``_act``."""

    needs_features = True

    def __init__(self, seed: int = 0, sample: bool = False):
        """``sample``: draw actions from the policy (RL) instead of taking the most likely."""
        self.sample = sample
        self.gen = torch.Generator().manual_seed(seed)

    def start(self, tokens: torch.Tensor, first_prev=None) -> None:
        """Begin ``len(tokens)`` episodes with these questions (B, L).

        ``first_prev``: per episode, the action before its first step (START by default).
        """
        self.n = len(tokens)
        self.tokens = tokens
        self.first_prev = (
            torch.full((self.n,), START) if first_prev is None else torch.as_tensor(first_prev)
        )

    def reads_features(self, idx: np.ndarray) -> np.ndarray:
        """Per episode of ``idx``, whether its next :meth:`step` reads its frame's features.

        The runner renders and encodes only those; the others get zeros in their place.
        """
        return np.full(len(idx), self.needs_features)

    def step(self, idx: np.ndarray, feats: torch.Tensor | None, forced=None) -> np.ndarray:
        """Actions (len(idx),) for episodes ``idx``; with ``forced``, take those instead."""
        with torch.no_grad():
            return np.asarray(self._act(np.asarray(idx), feats, forced), dtype=np.int64)

    def _act(self, idx: np.ndarray, feats: torch.Tensor | None, forced) -> np.ndarray | list:
        raise NotImplementedError

    def _choose(self, logits: torch.Tensor) -> torch.Tensor:
        if self.sample:
            return torch.multinomial(logits.softmax(-1), 1, generator=self.gen).squeeze(-1)
        return logits.argmax(-1)


class ForwardAgent(Agent):
    """Forward-only: always moves forward, never stops (ends at the action limit)."""

    needs_features = False

    def _act(self, idx, feats, forced):
        return forced if forced is not None else np.full(len(idx), FORWARD)


class StayAgent(Agent):
    """Question-only: stops where it is spawned; the question-only model answers, seeing nothing.

    The baseline that every navigator must beat for looking around to pay at all: from T-50
    the paper's VQA on a navigator's last frames answers below what the question alone gives.
    """

    needs_features = False

    def _act(self, idx, feats, forced):
        return forced if forced is not None else np.full(len(idx), STOP)


class RandomAgent(Agent):
    """Uniformly random among the four actions (so it usually stops within a few steps)."""

    needs_features = False

    def start(self, tokens, first_prev=None, seeds=None):
        """``seeds``: one per episode, so an episode's actions do not depend on its batch."""
        super().start(tokens, first_prev)
        seeds = range(self.n) if seeds is None else seeds
        self.rngs = [np.random.default_rng(s) for s in seeds]

    def _act(self, idx, feats, forced):
        if forced is not None:
            return forced
        return np.array([self.rngs[i].integers(4) for i in idx])


class ReplayAgent(Agent):
    """Replays given action sequences (the expert's for ShortestPath+VQA, a human's)."""

    needs_features = False

    def start(self, tokens, first_prev=None, actions=None):
        """``actions``: per episode, the actions to take from the spawn on."""
        super().start(tokens, first_prev)
        self.plans = [list(a) for a in actions]
        self.t = np.zeros(self.n, dtype=int)

    def _act(self, idx, feats, forced):
        if forced is not None:
            return forced
        out = []
        for i in idx:
            out.append(self.plans[i][self.t[i]] if self.t[i] < len(self.plans[i]) else STOP)
            self.t[i] += 1
        return out


class LearnedAgent(Agent):
    """An agent driving a trained navigator; ``start`` encodes the questions once."""

    def __init__(self, model: torch.nn.Module, **kw):
        """A trained navigator (its ``encode_question`` gives the question vectors)."""
        super().__init__(**kw)
        self.model = model

    def start(self, tokens, first_prev=None):
        """Begin the episodes and encode their questions."""
        super().start(tokens, first_prev)
        with torch.no_grad():
            self.q = self.model.encode_question(tokens, self.n)


class ReactiveAgent(LearnedAgent):
    """Reactive / Reactive+Q: acts on the last 5 frames it saw (warm-up frames included)."""

    def start(self, tokens, first_prev=None):
        """Encode the questions; empty frame memories."""
        super().start(tokens, first_prev)
        self.memory: list[list[torch.Tensor]] = [[] for _ in range(self.n)]

    def _act(self, idx, feats, forced):
        stacks = []
        for k, i in enumerate(idx):
            m = self.memory[i]
            m.append(feats[k])
            del m[:-N_FRAMES]
            stacks.append(torch.stack([m[0]] * (N_FRAMES - len(m)) + m))
        if forced is not None:
            return forced
        return self._choose(self.model(torch.stack(stacks), self.q[idx])).numpy()


class LSTMAgent(LearnedAgent):
    """LSTM / LSTM+Q: one recurrent step per action, fed the previous action."""

    def start(self, tokens, first_prev=None):
        """Encode the questions; zero states; the given previous actions."""
        super().start(tokens, first_prev)
        hid = self.model.rnn.hidden_size
        self.h = torch.zeros(1, self.n, hid)
        self.c = torch.zeros(1, self.n, hid)
        self.prev = self.first_prev.clone()

    def _act(self, idx, feats, forced):
        t = torch.from_numpy(idx)
        logits, (h, c) = self.model(
            feats[:, None], self.prev[t, None], self.q[t], (self.h[:, t], self.c[:, t])
        )
        self.h[:, t], self.c[:, t] = h, c
        a = (
            torch.from_numpy(np.asarray(forced))
            if forced is not None
            else self._choose(logits[:, 0])
        )
        self.prev[t] = a
        return a.numpy()


class PacmanAgent(LearnedAgent):
    """PACMAN: the planner picks an action, the controller repeats it or hands back control."""

    def start(self, tokens, first_prev=None):
        """Encode the questions; planner state zero; the next decision is the planner's."""
        super().start(tokens, first_prev)
        self.h = torch.zeros(1, self.n, self.model.planner.hidden_size)
        self.prev = self.first_prev.clone()
        self.action = np.full(self.n, -1)  # the current run's action; -1: the planner decides
        self.repeats = np.zeros(self.n, dtype=int)
        self.forced = torch.zeros(self.n, dtype=torch.long)  # last return forced by the limit
        self.t = np.zeros(self.n, dtype=int)
        self.decisions = [{"pt": [], "pa": [], "ct": [], "cl": [], "cr": []} for _ in range(self.n)]

    def _act(self, idx, feats, forced):
        n = len(idx)
        out = np.full(n, -1)
        # At the repeat limit control goes back to the planner (no controller decision).
        limit = idx[(self.action[idx] >= 0) & (self.repeats[idx] >= MAX_REPEATS)]
        self.forced[limit] = 1
        self.action[limit] = -1
        # Controller: episodes in a run decide whether to repeat its action.
        ctl = np.flatnonzero(self.action[idx] >= 0)
        if len(ctl):
            ep = torch.from_numpy(idx[ctl])
            logits = self.model.control(
                feats[ctl], torch.from_numpy(self.action[idx[ctl]]), self.h[0, ep]
            )
            if forced is not None:
                label = np.asarray(forced)[ctl] == self.action[idx[ctl]]
            else:
                label = self._choose(logits).numpy().astype(bool)
            for k, lab in zip(ctl, label, strict=True):
                i = idx[k]
                d = self.decisions[i]
                d["ct"].append(self.t[i])
                d["cl"].append(int(lab))
                d["cr"].append(len(d["pt"]) - 1)
                if lab:
                    out[k] = self.action[i]
                    self.repeats[i] += 1
                else:
                    self.action[i] = -1
        # Planner: episodes without a run (new, or just handed back) choose the next action.
        plan = np.flatnonzero(out < 0)
        if len(plan):
            ep = torch.from_numpy(idx[plan])
            prev = self.prev[ep] + FORCED * self.forced[ep]
            logits, _, h = self.model.plan(
                feats[plan][:, None], prev[:, None], self.q[ep], self.h[:, ep].contiguous()
            )
            self.forced[ep] = 0
            self.h[:, ep] = h
            if forced is not None:
                a = np.asarray(forced)[plan]
            else:
                a = self._choose(logits[:, 0]).numpy()
            for k, ak in zip(plan, a, strict=True):
                i = idx[k]
                out[k] = ak
                self.action[i] = ak
                self.repeats[i] = 0
                self.decisions[i]["pt"].append(self.t[i])
                self.decisions[i]["pa"].append(int(ak))
        self.prev[torch.from_numpy(idx)] = torch.from_numpy(out)
        self.t[idx] += 1
        return out

    def hierarchy(self, i: int) -> Hierarchy:
        """The decisions episode ``i`` took (forced ones included), as a :class:`Hierarchy`."""
        d = self.decisions[i]
        a = lambda v: np.asarray(v, dtype=np.int64)  # noqa: E731
        return Hierarchy(a(d["pt"]), a(d["pa"]), a(d["ct"]), a(d["cl"]), a(d["cr"]))


def make_agent(model: torch.nn.Module, **kw) -> Agent:
    """The agent that drives a trained navigator."""
    if isinstance(model, Pacman):
        return PacmanAgent(model, **kw)
    if isinstance(model, LSTMNav):
        return LSTMAgent(model, **kw)
    if isinstance(model, ReactiveNav):
        return ReactiveAgent(model, **kw)
    raise TypeError(f"no agent for {type(model).__name__}")


REPLAYED = ("ShortestPath+VQA", "HumanNav")  # rows that replay given actions
QUESTION_ONLY = "Question-only"  # the row that answers with the question-only (blind) model


def row_agent(row: str, models: dict[str, torch.nn.Module], seed: int, sample: bool) -> Agent:
    """The agent of an evaluation row: a baseline by name, else the row's loaded navigator."""
    if row == "Forward-only":
        return ForwardAgent()
    if row == "Random":
        return RandomAgent()
    if row == QUESTION_ONLY:
        return StayAgent()
    if row in REPLAYED:
        return ReplayAgent()
    if row not in models:
        raise KeyError(f"no navigator loaded for row {row!r}; loaded: {', '.join(models)}")
    return make_agent(models[row], seed=seed, sample=sample)
