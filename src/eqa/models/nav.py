"""Navigators over frozen CNN features: Reactive, LSTM (each with or without the question), PACMAN.

Actions are 0 forward, 1 left, 2 right, 3 stop (``eqa.sim.agent``); a fifth token, START, is the
"previous action" before the first step of a path.

- :class:`ReactiveNav`: the last 5 frames (and the question) -> MLP -> action.
- :class:`LSTMNav`: per step [frame, question, previous action] -> 1-layer LSTM -> action.
- :class:`Pacman`: a planner GRU over [frame, question, previous action] picks an action; a
  controller MLP over [frame, that action, planner state] decides to repeat it (1) or to return
  control to the planner (0), at most :data:`MAX_REPEATS` times in a row.

Hierarchical imitation targets come from the flat expert actions (:func:`hierarchical_targets`):
the path is cut into runs of one action, each run at most ``1 + MAX_REPEATS`` long; the planner
sees the first step of every run, the controller every later step (label 1) and the step after
the run (label 0, "return"), where the planner then decides again on that same frame.

The planner's GRU steps only at its own decisions, so it cannot count the controller's repeats:
after a run cut at ``MAX_REPEATS`` it would take the return for an action change (most returns
are) and turn. Its previous-action input therefore tells a forced return apart (token
``FORCED + action``), a small addition to the paper's model.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch
from torch import nn

from eqa.models.vqa import QuestionEncoder

N_ACTIONS = 4
STOP = 3
START = 4  # previous-action token at the start of a path
MAX_REPEATS = 5
FORCED = 5  # added to the planner's previous-action token after a forced return (5 repeats)
N_FRAMES = 5  # frames the reactive navigator sees
MODELS = ("reactive", "lstm", "reactive-q", "lstm-q", "pacman")


@dataclass(frozen=True)
class Hierarchy:
    """The planner / controller decomposition of a flat action sequence (time indices into it).

    ``planner_t[k]`` is the step where the planner chose ``planner_action[k]``; the controller
    decided at every step in ``controller_t`` with ``controller_label`` (1 repeat, 0 return) and
    ``controller_run`` the index of the planner decision whose action it repeats or ends.
    """

    planner_t: np.ndarray
    planner_action: np.ndarray
    controller_t: np.ndarray
    controller_label: np.ndarray
    controller_run: np.ndarray


def hierarchical_targets(actions, max_repeats: int = MAX_REPEATS) -> Hierarchy:
    """Split flat actions into planner decisions and controller repeat / return labels.

    Example: F F F L S (0 0 0 1 3) gives planner steps 0 (F), 3 (L), 4 (S); controller steps
    1 (repeat), 2 (repeat), 3 (return), 4 (return). After ``max_repeats`` repeats control goes
    back to the planner without a controller decision (the agent cannot repeat again), and the
    planner chooses on that step.
    """
    actions = [int(a) for a in actions]
    pt, pa, ct, cl, cr = [], [], [], [], []
    repeats = 0
    for t, a in enumerate(actions):
        if t > 0 and repeats < max_repeats:  # at the limit the hand-back is forced, no decision
            same = a == actions[t - 1] and actions[t - 1] != STOP
            ct.append(t)
            cl.append(1 if same else 0)
            cr.append(len(pt) - 1)
            if same:
                repeats += 1
                continue
        pt.append(t)
        pa.append(a)
        repeats = 0
    arr = lambda v: np.asarray(v, dtype=np.int64)  # noqa: E731
    return Hierarchy(arr(pt), arr(pa), arr(ct), arr(cl), arr(cr))


class FrameEmbed(nn.Module):
    """CNN features -> a small vector (linear + ReLU)."""

    def __init__(self, feature_dim: int, dim: int = 128):
        """``feature_dim`` CNN features to ``dim`` units."""
        super().__init__()
        self.net = nn.Sequential(nn.Linear(feature_dim, dim), nn.ReLU())

    def forward(self, f: torch.Tensor) -> torch.Tensor:
        """(..., feature_dim) -> (..., dim)."""
        return self.net(f)


class _WithQuestion(nn.Module):
    def __init__(self, vocab_size: int | None, q_dim: int):
        super().__init__()
        self.question = QuestionEncoder(vocab_size, hidden=q_dim) if vocab_size else None
        self.q_dim = q_dim if vocab_size else 0

    def encode_question(self, tokens: torch.Tensor | None, n: int) -> torch.Tensor:
        """(B, L) tokens -> (B, q_dim); an empty (B, 0) tensor for question-blind models."""
        if self.question is None:
            return torch.zeros(n, 0)
        return self.question(tokens)


class ReactiveNav(_WithQuestion):
    """The last 5 frames' features concatenated (and the question) -> MLP -> action logits."""

    def __init__(self, feature_dim: int, vocab_size: int | None = None, hidden: int = 256):
        """``vocab_size`` None: no question (the paper's "Reactive"); else "Reactive+Q"."""
        super().__init__(vocab_size, 64)
        self.frame = FrameEmbed(feature_dim)
        self.mlp = nn.Sequential(
            nn.Linear(N_FRAMES * 128 + self.q_dim, hidden), nn.ReLU(), nn.Linear(hidden, N_ACTIONS)
        )

    def forward(self, frames: torch.Tensor, q: torch.Tensor) -> torch.Tensor:
        """Frames (B, 5, D), question vectors (B, q_dim) -> logits (B, 4)."""
        f = self.frame(frames).flatten(1)
        return self.mlp(torch.cat([f, q], dim=1))


class LSTMNav(_WithQuestion):
    """Per step [frame, question, previous action] -> 1-layer LSTM -> action logits."""

    def __init__(self, feature_dim: int, vocab_size: int | None = None, hidden: int = 128):
        """``vocab_size`` None: no question ("LSTM"); else "LSTM+Q"."""
        super().__init__(vocab_size, 64)
        self.frame = FrameEmbed(feature_dim)
        self.action = nn.Embedding(N_ACTIONS + 1, 32)
        self.rnn = nn.LSTM(128 + self.q_dim + 32, hidden, batch_first=True)
        self.head = nn.Linear(hidden, N_ACTIONS)

    def outputs(self, frames, prev_actions, q, state=None):
        """The LSTM's outputs (B, T, hidden) and state, before the action head."""
        x = torch.cat(
            [
                self.frame(frames),
                q[:, None].expand(-1, frames.shape[1], -1),
                self.action(prev_actions),
            ],
            dim=-1,
        )
        return self.rnn(x, state)

    def padded_outputs(
        self, frames, prev_actions, q, lengths: torch.Tensor, groups: int = 4
    ) -> torch.Tensor:
        """The LSTM's outputs (B, T, hidden) of padded episodes of ``lengths`` (B,) steps.

        The same as :meth:`outputs` on every step before an episode's length, faster where the
        lengths differ: the episodes are run in ``groups`` groups of similar length, each cut
        at its longest (a batch of RL episodes from a few steps to a hundred is mostly
        padding). Steps after a group's longest are zeros.
        """
        b, t = frames.shape[:2]
        order = torch.argsort(lengths, stable=True)
        parts = []
        for idx in order.tensor_split(min(groups, b)):
            tg = int(lengths[idx].max())
            out, _ = self.outputs(frames[idx, :tg], prev_actions[idx, :tg], q[idx])
            parts.append(nn.functional.pad(out, (0, 0, 0, t - tg)))
        return torch.cat(parts)[torch.argsort(order)]

    def forward(self, frames, prev_actions, q, state=None):
        """Frames (B, T, D), previous actions (B, T), question (B, q_dim) -> (B, T, 4), state."""
        out, state = self.outputs(frames, prev_actions, q, state)
        return self.head(out), state


class Pacman(_WithQuestion):
    """PACMAN+Q: planner GRU and controller MLP (paper section 4.1)."""

    def __init__(self, feature_dim: int, vocab_size: int, hidden: int = 128):
        """Planner of ``hidden`` GRU units; controller MLP of ``hidden`` units."""
        super().__init__(vocab_size, 64)
        self.frame = FrameEmbed(feature_dim)
        self.action = nn.Embedding(FORCED + N_ACTIONS, 32)  # actions, START, forced returns
        self.planner = nn.GRU(128 + self.q_dim + 32, hidden, batch_first=True)
        self.planner_head = nn.Linear(hidden, N_ACTIONS)
        self.controller = nn.Sequential(
            nn.Linear(128 + 32 + hidden, hidden), nn.ReLU(), nn.Linear(hidden, 2)
        )

    def plan(self, frames, prev_actions, q, state=None):
        """Planner steps: frames (B, K, D), previous actions (B, K) -> logits (B, K, 4), states.

        Returns the planner's output states too (B, K, H), which the controller reads.
        """
        x = torch.cat(
            [
                self.frame(frames),
                q[:, None].expand(-1, frames.shape[1], -1),
                self.action(prev_actions),
            ],
            dim=-1,
        )
        out, state = self.planner(x, state)
        return self.planner_head(out), out, state

    def control(self, frames, actions, planner_out):
        """Controller: frames (..., D), run action (...), planner state (..., H) -> (..., 2)."""
        return self.controller(
            torch.cat([self.frame(frames), self.action(actions), planner_out], dim=-1)
        )


def make_navigator(model: str, feature_dim: int, vocab_size: int) -> nn.Module:
    """A fresh navigator by name (one of :data:`MODELS`)."""
    if model not in MODELS:
        raise ValueError(f"unknown navigator {model!r}; choose one of {', '.join(MODELS)}")
    vocab = vocab_size if model.endswith("-q") or model == "pacman" else None
    if model.startswith("reactive"):
        return ReactiveNav(feature_dim, vocab)
    if model.startswith("lstm"):
        return LSTMNav(feature_dim, vocab)
    return Pacman(feature_dim, vocab_size)


def pacman_logprobs(
    model: Pacman,
    q: torch.Tensor,
    frames: torch.Tensor,
    actions: torch.Tensor,
    first_prev: torch.Tensor,
    hier: list[Hierarchy],
    state=None,
) -> tuple[list[torch.Tensor], list[torch.Tensor]]:
    """Log-probabilities of every planner and controller decision of a batch of episodes.

    Args:
        model: the PACMAN navigator.
        q: (B, q_dim) question vectors.
        frames: (B, T, D) features of the frame seen at each step.
        actions: (B, T) the flat actions taken (padding beyond an episode's end is ignored).
        first_prev: (B,) the action before step 0 (START at the start of a path).
        hier: per episode, its decisions.
        state: initial planner state (zero when None).

    Returns:
        Per episode, the log-probabilities of its planner decisions (K,) and of its controller
        decisions (C,), in the order of ``hier``.
    """
    b = len(hier)
    k_max = max(1, max(len(h.planner_t) for h in hier))
    idx = torch.zeros(b, k_max, dtype=torch.long)
    for i, h in enumerate(hier):
        idx[i, : len(h.planner_t)] = torch.from_numpy(h.planner_t)
    prev_flat = torch.cat([first_prev[:, None], actions[:, :-1]], dim=1)  # action before step t
    p_frames = torch.gather(frames, 1, idx[..., None].expand(-1, -1, frames.shape[-1]))
    p_prev = torch.gather(prev_flat, 1, idx)
    for i, h in enumerate(hier):  # a run of 1 + MAX_REPEATS steps ended in a forced return
        forced = np.flatnonzero(np.diff(h.planner_t) == 1 + MAX_REPEATS) + 1
        p_prev[i, torch.from_numpy(forced)] += FORCED
    logits, out, _ = model.plan(p_frames, p_prev, q, state)
    logp = logits.log_softmax(-1)
    planner, controller = [], []
    for i, h in enumerate(hier):
        k = len(h.planner_t)
        pa = torch.from_numpy(h.planner_action)
        planner.append(logp[i, torch.arange(k), pa])
        if len(h.controller_t) == 0:
            controller.append(torch.zeros(0))
            continue
        ct = torch.from_numpy(h.controller_t)
        run = torch.from_numpy(h.controller_run)
        c_logits = model.control(frames[i, ct], pa[run], out[i, run])
        lab = torch.from_numpy(h.controller_label)
        controller.append(c_logits.log_softmax(-1)[torch.arange(len(ct)), lab])
    return planner, controller
