"""Answer-aware stopping: stop once the answer the agent would give is sure and settled.

A row named with :data:`ANSWER_STOP_SUFFIX` ("Modular-CNN+AnswerStop") is its navigator with one
more reason to stop. From :data:`AFTER` poses on (the prefix of the way that :data:`AFTER` - 1
actions leave), the runner answers the question every step from what the agent has seen so
far, as the table would answer had the agent stopped there: its answerer over the last 5
frames (the paper's VQA, or vqa-nav with ``--nav-answerer``), and with ``--colour-answerer``
colour questions read off the object's pixels, in those frames or else on the way. Where that
answer's probability reaches :data:`CONFIDENCE` and it is the answer of each of the
:data:`STABLE` prefixes before too, the agent stops. The navigator's own stops stand, and the
episode's answer is made at its end as for every row. The relation answerer's weighing of
preposition answers is not part of the rule's answer.

The rule was measured offline before it ran (docs/NAVIGATION.md item 27, ``bench/answer_stop.py
--stable``): on val it stops Modular-CNN far more often at about the same accuracy, where a
stop on confidence alone (or on a search budget, item 23) costs T-50 answers. Most of its
stops come soon after :data:`AFTER`: it is a search that may end once the answer has stopped
changing.
"""

from __future__ import annotations

ANSWER_STOP_SUFFIX = "+AnswerStop"
ANSWER_STOP_ROWS = ("Modular-CNN" + ANSWER_STOP_SUFFIX,)
AFTER = 70  # the first prefix (poses seen, spawn included) at which the rule may stop
CONFIDENCE = 0.7  # the answer's probability it needs
STABLE = 5  # the prefixes before it that must have given the same answer


def answer_stop_base(row: str) -> str:
    """The row whose navigator ``row`` runs ("Modular-CNN+AnswerStop" -> "Modular-CNN")."""
    return row[: -len(ANSWER_STOP_SUFFIX)] if row.endswith(ANSWER_STOP_SUFFIX) else row


def watching(prefix: int) -> bool:
    """Whether the rule needs the answer of ``prefix`` (its own, or a later one's history)."""
    return prefix >= AFTER - STABLE


def settled(named: dict[int, int], prefix: int, confidence: float) -> bool:
    """Whether an episode stops at ``prefix``.

    ``named``: prefix -> the answer (index) it gives; ``confidence``: the probability of the
    answer at ``prefix``.
    """
    if prefix < max(AFTER, STABLE + 1) or confidence < CONFIDENCE:
        return False
    now = named[prefix]
    return all(named.get(prefix - k) == now for k in range(1, STABLE + 1))


__all__ = [
    "AFTER",
    "ANSWER_STOP_ROWS",
    "ANSWER_STOP_SUFFIX",
    "CONFIDENCE",
    "STABLE",
    "answer_stop_base",
    "settled",
    "watching",
]
