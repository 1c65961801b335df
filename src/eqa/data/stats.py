"""Dataset statistics: the paper's Figure 2 table, type breakdown and the blind prior."""

from __future__ import annotations

from collections import Counter
from typing import Any

from eqa.data.format import SPLITS, DatasetRecord, QuestionRecord, target_margin
from eqa.questions.engine import normalised_entropy


def split_questions(dataset: DatasetRecord, split: str) -> list[QuestionRecord]:
    """All questions of a split's houses."""
    return [q for h in dataset["splits"][split] for q in dataset["questions"].get(h, [])]


def blind_prior(
    train: list[QuestionRecord], test: list[QuestionRecord]
) -> tuple[float, dict[str, float]]:
    """Accuracy on ``test`` of answering from the question string alone.

    The answer is the most frequent ``train`` answer for the same string, else the most frequent
    train answer of the question's type (ties broken alphabetically, so it is deterministic).

    Returns:
        Overall accuracy and accuracy per type.
    """
    by_text: dict[str, Counter] = {}
    by_type: dict[str, Counter] = {}
    for q in train:
        by_text.setdefault(q["question"], Counter())[q["answer"]] += 1
        by_type.setdefault(q["type"], Counter())[q["answer"]] += 1

    def top(c: Counter) -> str:
        return min(c.items(), key=lambda kv: (-kv[1], kv[0]))[0]

    hits: dict[str, list[bool]] = {}
    for q in test:
        c = by_text.get(q["question"]) or by_type.get(q["type"])
        guess = top(c) if c else None
        hits.setdefault(q["type"], []).append(guess == q["answer"])
    flat = [h for v in hits.values() for h in v]
    overall = sum(flat) / len(flat) if flat else 0.0
    return overall, {t: sum(v) / len(v) for t, v in sorted(hits.items())}


def dataset_stats(dataset: DatasetRecord) -> dict[str, Any]:
    """Everything ``eqa dataset stats --json`` prints."""
    out: dict[str, Any] = {"splits": {}}
    for split in SPLITS:
        qs = split_questions(dataset, split)
        out["splits"][split] = {
            "houses": len(dataset["splits"][split]),
            "unique_questions": len({q["question"] for q in qs}),
            "questions": len(qs),
            "by_type": dict(sorted(Counter(q["type"] for q in qs).items())),
        }
    all_q = [q for qs in dataset["questions"].values() for q in qs]
    out["questions"] = len(all_q)
    out["by_type"] = dict(sorted(Counter(q["type"] for q in all_q).items()))
    out["answers"] = len(dataset["vocab"]["answers"])
    out["answers_used"] = len({q["answer"] for q in all_q})
    out["question_tokens"] = len(dataset["vocab"]["questions"])
    objects = {b["name"] for q in all_q for b in q["bbox"] if b["type"] == "object"}
    rooms = {b["name"] for q in all_q for b in q["bbox"] if b["type"] == "room"}
    out["objects"] = len(objects)
    out["rooms"] = len(rooms)
    out["object_names"] = sorted(objects)
    out["room_names"] = sorted(rooms)
    acc, per_type = blind_prior(split_questions(dataset, "train"), split_questions(dataset, "test"))
    out["blind_prior_accuracy"] = round(acc, 4)
    out["blind_prior_by_type"] = {k: round(v, 4) for k, v in per_type.items()}
    lengths = [len(q["expert"]["actions"]) for q in all_q]
    out["expert_actions"] = {
        "min": min(lengths, default=0),
        "median": sorted(lengths)[len(lengths) // 2] if lengths else 0,
        "max": max(lengths, default=0),
    }
    out["filters"] = dataset.get("filters", {})
    out["target_margin_m"] = target_margin(dataset)
    by_text: dict[str, Counter] = {}
    for q in all_q:
        by_text.setdefault(q["question"], Counter())[q["answer"]] += 1
    entropies = [normalised_entropy(c) for c in by_text.values()]
    out["kept_min_entropy"] = round(min(entropies), 4) if entropies else None
    out["config"] = dataset["config"]
    return out
