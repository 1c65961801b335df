"""Vocabularies of question tokens and answers, derived from the templates and the catalogue.

Both depend only on the templates and catalogue (never on sampled questions), so a model trained
on one build works on any build of the same version: new seeds give unseen houses, not unseen
words. Question tokens start with NULL 0, START 1, END 2, UNK 3 (as in the EQA release);
multi-word answers are joined with "_" ("living_room", "kitchen_counter").
"""

from __future__ import annotations

import re
from collections.abc import Sequence

import numpy as np

from eqa.house.catalog import CATEGORIES, COLORS, ROOM_TYPES
from eqa.questions.engine import display, load_templates, plural

SPECIAL = ("<NULL>", "<START>", "<END>", "<UNK>")
QUESTION_LENGTH = 24  # token slots of an encoded question (NULL-padded): the env's and models'
MAX_COUNT = 5


def tokenize(text: str) -> list[str]:
    """Lower-case words, with "?" as a token of its own."""
    return re.findall(r"[a-z0-9]+|\?", text.lower())


def question_vocab() -> dict[str, int]:
    """Token -> id for every word a question can contain."""
    t = load_templates()
    words: set[str] = set()
    for tpl in t["templates"]:
        words.update(tokenize(re.sub(r"<[A-Z0-9]+>", " ", tpl["text"])))
    for name in [c.name for c in CATEGORIES] + list(ROOM_TYPES):
        words.update(tokenize(display(name)))
        words.update(tokenize(plural(name)))
    for rel in t["relations"]:
        words.update(tokenize(rel))
    return {w: i for i, w in enumerate([*SPECIAL, *sorted(words)])}


def answer_vocab() -> dict[str, int]:
    """Answer -> id: colours, room types, object categories, yes / no, counts 0..5."""
    blacklisted = set(load_templates()["blacklists"]["rooms"])
    rooms = [r for r in ROOM_TYPES if r not in blacklisted]
    answers = [
        *sorted(COLORS),
        *sorted(rooms),
        *sorted(c.name for c in CATEGORIES),
        "no",
        "yes",
        *(str(k) for k in range(MAX_COUNT + 1)),
    ]
    return {a: i for i, a in enumerate(answers)}


def encode_question(text: str, vocab: dict[str, int], length: int = QUESTION_LENGTH) -> list[int]:
    """START + tokens + END, NULL-padded to ``length`` (unknown words -> UNK).

    Raises:
        ValueError: when the question does not fit in ``length`` tokens.
    """
    ids = [
        vocab["<START>"],
        *(vocab.get(w, vocab["<UNK>"]) for w in tokenize(text)),
        vocab["<END>"],
    ]
    if len(ids) > length:
        raise ValueError(f"question has {len(ids)} tokens, more than {length}: {text!r}")
    return ids + [vocab["<NULL>"]] * (length - len(ids))


def question_tokens(texts: Sequence[str], vocab: dict[str, int]) -> np.ndarray:
    """Encoded questions (N, QUESTION_LENGTH) int64, one row per text: what the models read."""
    rows = [encode_question(t, vocab) for t in texts]
    return np.array(rows, dtype=np.int64).reshape(len(rows), QUESTION_LENGTH)
