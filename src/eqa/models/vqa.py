"""Question encoder, VQA with attention over the last 5 frames, and the question-only model."""

from __future__ import annotations

import numpy as np
import torch
from torch import nn

N_FRAMES = 5


class QuestionEncoder(nn.Module):
    """Word embeddings and a 2-layer LSTM; the state at the last real token is the question."""

    def __init__(self, vocab_size: int, embed: int = 64, hidden: int = 128, layers: int = 2):
        """Embeddings of size ``embed`` (NULL = 0 is padding), LSTM of ``hidden`` units."""
        super().__init__()
        self.embed = nn.Embedding(vocab_size, embed, padding_idx=0)
        self.lstm = nn.LSTM(embed, hidden, num_layers=layers, batch_first=True)
        self.hidden = hidden

    def forward(self, tokens: torch.Tensor) -> torch.Tensor:
        """(B, L) token ids, NULL-padded -> (B, hidden)."""
        lengths = (tokens != 0).sum(1).clamp(min=1)  # (B,)
        out, _ = self.lstm(self.embed(tokens))  # (B, L, H)
        return out[torch.arange(len(tokens)), lengths - 1]  # (B, H): state at the last token


class VQAModel(nn.Module):
    """Attention over the last 5 frames' CNN features, conditioned on the question (paper 4.2).

    Each frame feature goes through linear + ReLU to ``frame_dim``; the attention score of a frame
    is from tanh of the projected question and frame; the softmax-weighted sum of frames is
    multiplied elementwise with the question vector and classified over the answers.
    """

    def __init__(
        self,
        vocab_size: int,
        n_answers: int,
        feature_dim: int,
        hidden: int = 128,
        frame_dim: int = 64,
    ):
        """Sizes: question vocabulary, answers, CNN feature length, LSTM units, frame units."""
        super().__init__()
        self.question = QuestionEncoder(vocab_size, hidden=hidden)
        self.frame = nn.Sequential(nn.Linear(feature_dim, frame_dim), nn.ReLU())
        self.q_to_frame = nn.Linear(hidden, frame_dim)
        self.score = nn.Linear(frame_dim, 1)
        self.q_out = nn.Linear(hidden, frame_dim)
        self.classifier = nn.Sequential(
            nn.Linear(frame_dim, frame_dim), nn.ReLU(), nn.Linear(frame_dim, n_answers)
        )

    def forward(
        self, tokens: torch.Tensor, features: torch.Tensor
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """Tokens (B, L), features (B, 5, D) -> answer logits (B, A), attention (B, 5)."""
        q = self.question(tokens)  # (B, H)
        f = self.frame(features)  # (B, 5, F)
        att = self.score(torch.tanh(f * self.q_to_frame(q)[:, None])).squeeze(-1)  # (B, 5)
        att = att.softmax(dim=1)
        pooled = (att[..., None] * f).sum(1)  # (B, F)
        return self.classifier(pooled * self.q_out(q)), att


class BlindModel(nn.Module):
    """The question-only baseline: the same question encoder, then a classifier."""

    def __init__(self, vocab_size: int, n_answers: int, hidden: int = 128):
        """Sizes: question vocabulary, answers, LSTM units."""
        super().__init__()
        self.question = QuestionEncoder(vocab_size, hidden=hidden)
        self.classifier = nn.Sequential(
            nn.Linear(hidden, hidden), nn.ReLU(), nn.Linear(hidden, n_answers)
        )

    def forward(self, tokens: torch.Tensor, features: torch.Tensor | None = None):
        """Tokens (B, L) -> answer logits (B, A), and None for attention."""
        return self.classifier(self.question(tokens)), None


@torch.no_grad()
def predict_answers(model: nn.Module, tokens, feats, batch: int = 512) -> np.ndarray:
    """Answer scores (N, A) of an answerer for questions ``tokens`` (N, L) and frames (N, 5, D)."""
    tokens, feats = torch.as_tensor(tokens), torch.as_tensor(feats)
    was_training = model.training
    model.eval()
    out = [
        model(tokens[i : i + batch], feats[i : i + batch])[0] for i in range(0, len(tokens), batch)
    ]
    model.train(was_training)
    return torch.cat(out).numpy()
