"""Preposition questions weighed by what the agent's camera shows beside the object.

``eqa eval nav --relation-answerer``. A preposition question ("what is on the side table?",
"what is next to the sofa in the living room?") asks for the category of a second object placed
relative to the question's object. The paper's VQA answers it from the CNN's features of the
last 5 frames, little better than the question alone. This answerer reads those frames through
the modular navigator's perception network (:class:`~eqa.rollout.modular.CnnPerception`, the
agent's own RGB; nothing from the simulator): in each frame where the network marks at least
:data:`MIN_TARGET` pixels of the question's category, it counts the pixels of every other
object category (the network's argmax) in the relation's part of the image (:func:`region`)
whose predicted depth lies within :data:`DEPTH_GAP` of the object's median depth, and adds
:data:`BETA` ``* log(1 + count)`` to the answerer's log-probability of each counted category
(:func:`fused_scores`). Where no answer frame marks the object the answerer's scores stand: the
agent's way, read as the colour answerer reads it, did not pay (docs/NAVIGATION.md item 21).

Val, docs/NAVIGATION.md item 21: Modular-CNN with vqa-nav +1.0 / +1.3 / +0.7 points over all
questions at T-10 / T-30 / T-50 on val houses 0-26, where :data:`BETA` was chosen, and +0.9 /
+1.8 / +2.0 on houses 27-66; walking forward +1.1 / +0.2 / 0.0 there. On test it moved
Modular-CNN by 0.0 / +0.6 / 0.0 (``results/cpu-nav-answerer-colour-relation``), within noise.
The same rule on the simulator's semantic render names the right neighbour in 9 of 10 episodes
that show the object, on the network's argmax in 3 to 4: the network's recognition of the
neighbours is its limit.
"""

from __future__ import annotations

import json

import numpy as np

from eqa.house import catalog
from eqa.house.catalog import SEMANTIC_ID, SEMANTIC_NAMES

RELATION_TYPES = ("preposition",)  # the question types it weighs
RELATIONS = ("on", "above", "below", "next to")
BETA = 1.0  # weight of log(1 + pixels) beside the answerer's log-probabilities (val 0-26)
DEPTH_GAP = 1.0  # m from the object's median depth that a neighbour's pixel may lie
MIN_TARGET = 4  # pixels (perception's resolution) of the object a frame needs to be read
STRUCTURE = ("none", *catalog.STRUCTURE)  # semantic ids that are never an answer


def region(relation: str, target: np.ndarray) -> np.ndarray:
    """(h, w) bool: where ``relation``'s other object shows in a frame, around ``target``.

    ``target`` (h, w) bool marks the question's object (at least one pixel). With the object's
    box of rows r0..r1 (height th) and columns c0..c1 (width tw): ``on`` is the box and th rows
    above it; ``above`` the 2 th rows above its top; ``below`` the box and 2 th rows under it,
    widened by tw / 2 each side; ``next to`` tw columns either side, at its rows and th / 2
    under them. The object's own pixels are left out.
    """
    if relation not in RELATIONS:
        raise ValueError(f"unknown relation {relation!r}; expected one of {RELATIONS}")
    h, w = target.shape
    rows, cols = np.nonzero(target)
    if not len(rows):
        raise ValueError("the target mask marks no pixel")
    r0, r1, c0, c1 = rows.min(), rows.max(), cols.min(), cols.max()
    th, tw = r1 - r0 + 1, c1 - c0 + 1
    out = np.zeros((h, w), bool)
    if relation == "on":
        out[max(0, r0 - th) : r1 + 1, c0 : c1 + 1] = True
    elif relation == "above":
        out[max(0, r0 - 2 * th) : r0 + 1, c0 : c1 + 1] = True
    elif relation == "below":
        out[r0 : min(h, r1 + 1 + 2 * th), max(0, c0 - tw // 2) : c1 + 1 + tw // 2] = True
    else:
        low = min(h, r1 + 1 + th // 2)
        out[r0:low, max(0, c0 - tw) : c0] = True
        out[r0:low, c1 + 1 : c1 + 1 + tw] = True
    return out & ~target


def neighbour_counts(
    depth: np.ndarray, target: np.ndarray, labels: np.ndarray, relation: str, category: int
) -> np.ndarray:
    """(len(semantic ids),) pixels of each category in ``relation``'s region, over the frames.

    ``depth`` (N, h, w) metres, ``target`` (N, h, w) bool and ``labels`` (N, h, w) semantic ids,
    as the perception gives them; frames marking under :data:`MIN_TARGET` pixels are skipped.
    The question's own ``category`` and :data:`STRUCTURE` count nothing.
    """
    k = len(SEMANTIC_NAMES)
    out = np.zeros(k, np.int64)
    for d, t, lab in zip(depth, target, labels, strict=True):
        if t.sum() < MIN_TARGET:
            continue
        near = np.abs(d - np.median(d[t])) < DEPTH_GAP
        out += np.bincount(lab[region(relation, t) & near].ravel(), minlength=k)[:k]
    out[category] = 0
    for name in STRUCTURE:
        out[SEMANTIC_ID[name]] = 0
    return out


def answer_ids(answers: dict[str, int]) -> np.ndarray:
    """Per semantic id, its index in the answer vocabulary ``answers`` (-1: not an answer)."""
    out = np.full(len(SEMANTIC_NAMES), -1)
    for name, sid in SEMANTIC_ID.items():
        if name in answers and name not in STRUCTURE:
            out[sid] = answers[name]
    return out


def fused_scores(
    scores: np.ndarray, counts: np.ndarray, to_answer: np.ndarray, beta: float = BETA
) -> np.ndarray:
    """The answerer's log-softmax ``scores`` plus ``beta * log(1 + count)`` per counted answer."""
    s = np.asarray(scores, np.float64)
    out = s - np.logaddexp.reduce(s)
    for sid in np.flatnonzero(counts):
        if to_answer[sid] >= 0:
            out[to_answer[sid]] += beta * np.log1p(counts[sid])
    return out.astype(np.float32)


def cache_key() -> str:
    """The rule's constants, as a resumed table's key: a changed rule runs its houses again."""
    return json.dumps(
        {
            "beta": BETA,
            "depth_gap": DEPTH_GAP,
            "min_target": MIN_TARGET,
            "structure": STRUCTURE,
            "regions": "box+th, 2th above, box+2th below, tw beside (1)",
        },
        sort_keys=True,
    )


__all__ = [
    "BETA",
    "RELATION_TYPES",
    "answer_ids",
    "cache_key",
    "fused_scores",
    "neighbour_counts",
    "region",
]
