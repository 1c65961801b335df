"""The dataset file (``dataset.json``, format ``eqa-dataset`` version 1): assembly, I/O, checks.

The layout follows the public EQA v1 release: ``questions`` grouped by house, ``splits`` of house
ids, per question ``id``, ``question``, ``answer``, ``type``, ``house`` and ``bbox`` (target
object and room boxes), plus ``program``, ``target`` and ``expert``. Houses live beside it in
``houses/``; ``house_sha256`` pins each one, so a dataset never silently meets other houses.
See docs/FORMATS.md.
"""

from __future__ import annotations

import hashlib
import json
import os
from collections import Counter
from dataclasses import asdict
from pathlib import Path
from typing import Any

import numpy as np

from eqa.house.generate import GENERATOR_VERSION, house_filename
from eqa.house.model import House, atomic_write_text
from eqa.questions.engine import Question
from eqa.questions.vocab import answer_vocab, question_vocab

FORMAT_NAME = "eqa-dataset"
FORMAT_VERSION = 1
SPLITS = ("train", "val", "test")


class DatasetFormatError(ValueError):
    """A dataset file is corrupt, of another version, or does not match its houses."""


def house_digest(path: str | os.PathLike) -> str:
    """SHA-256 of a house file's bytes."""
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()


def _bbox(house: House, q: Question) -> list[dict[str, Any]]:
    out = []
    if q.target_object is not None:
        o = house.objects[q.target_object]
        out.append({"type": "object", "name": o.category, "id": o.id, "box": list(o.bbox3d)})
    if q.target_room is not None:
        r = house.rooms[q.target_room]
        out.append({"type": "room", "name": r.type, "id": r.id, "box": list(r.bbox)})
    return out


def assemble(cfg, houses: list[House], selected, experts, removed: dict[str, int]) -> dict:
    """The dataset dict from the build's stages (see :func:`eqa.data.build.build_dataset`)."""
    rng = np.random.default_rng(np.random.SeedSequence([cfg.seed, 7]))
    order = [houses[i].id for i in rng.permutation(len(houses))]
    n_train, n_val, _ = cfg.splits
    splits = {
        "train": sorted(order[:n_train]),
        "val": sorted(order[n_train : n_train + n_val]),
        "test": sorted(order[n_train + n_val :]),
    }
    by_id = {h.id: h for h in houses}
    questions: dict[str, list[dict]] = {}
    for hid in sorted(by_id):
        res = experts.get(hid, {})
        out = []
        for q in selected.get(hid, []):
            r = res.get(q.id)
            if r is None or "dropped" in r:
                continue
            d = q.to_dict()
            d["bbox"] = _bbox(by_id[hid], q)
            d["target"] = {"object": q.target_object, "room": q.target_room, **r["target"]}
            d["expert"] = r["expert"]
            d["target"]["also"] = d.pop("view_also")
            for k in ("target_object", "target_room"):
                d.pop(k)
            out.append(d)
        questions[hid] = out
    dataset = {
        "format": FORMAT_NAME,
        "version": FORMAT_VERSION,
        "config": asdict(cfg),
        "generator_version": GENERATOR_VERSION,
        "houses_dir": "houses",
        "house_sha256": {h.id: hashlib.sha256(h.to_json().encode()).hexdigest() for h in houses},
        "splits": splits,
        "vocab": {"questions": question_vocab(), "answers": answer_vocab()},
        "filters": dict(sorted(removed.items())),
        "questions": questions,
    }
    dataset["summary"] = summarise(dataset)
    return dataset


def summarise(dataset: dict) -> dict[str, Any]:
    """Counts per split and type (the numbers of the paper's Figure 2 table)."""
    out: dict[str, Any] = {"splits": {}}
    all_q = [q for qs in dataset["questions"].values() for q in qs]
    for split in SPLITS:
        qs = [q for h in dataset["splits"][split] for q in dataset["questions"].get(h, [])]
        out["splits"][split] = {
            "houses": len(dataset["splits"][split]),
            "questions": len(qs),
            "unique_questions": len({q["question"] for q in qs}),
        }
    out["questions"] = len(all_q)
    out["by_type"] = dict(sorted(Counter(q["type"] for q in all_q).items()))
    return out


def save_dataset(dataset: dict, path: str | os.PathLike) -> None:
    """Write the dataset atomically."""
    atomic_write_text(path, json.dumps(dataset, separators=(",", ":")) + "\n")


def load_dataset(folder: str | os.PathLike, check_houses: bool = True) -> dict:
    """Read and validate ``folder/dataset.json`` (and, by default, its houses' digests).

    The returned dict gains ``fingerprint``: a hash of the file, which caches and checkpoints
    record so that they are never used with another dataset.

    Raises:
        DatasetFormatError: naming the problem and the fix.
    """
    folder = Path(folder)
    path = folder / "dataset.json" if folder.is_dir() else folder
    folder = path.parent
    fix = "rebuild it with `eqa dataset build`"
    try:
        raw = path.read_bytes()
        d = json.loads(raw)
    except FileNotFoundError:
        raise DatasetFormatError(f"{path}: no dataset here; {fix}") from None
    except json.JSONDecodeError as e:
        raise DatasetFormatError(
            f"{path}: corrupt JSON ({e.msg} at line {e.lineno}); {fix}"
        ) from None
    if not isinstance(d, dict) or d.get("format") != FORMAT_NAME:
        raise DatasetFormatError(f"{path}: not an {FORMAT_NAME} file; {fix}")
    if d.get("version") != FORMAT_VERSION:
        raise DatasetFormatError(
            f"{path}: version {d.get('version')!r}, this eqa reads version {FORMAT_VERSION}; {fix}"
        )
    for key in ("config", "splits", "vocab", "questions", "house_sha256"):
        if key not in d:
            raise DatasetFormatError(f"{path}: field '{key}' is missing; {fix}")
    for split in SPLITS:
        if split not in d["splits"]:
            raise DatasetFormatError(f"{path}: split '{split}' is missing; {fix}")
    seen: set[str] = set()
    for split in SPLITS:
        overlap = seen & set(d["splits"][split])
        if overlap:
            raise DatasetFormatError(f"{path}: house {sorted(overlap)[0]} is in two splits; {fix}")
        seen |= set(d["splits"][split])
    answers = d["vocab"]["answers"]
    for hid, qs in d["questions"].items():
        for q in qs:
            for key in ("id", "question", "answer", "type", "program", "target", "expert"):
                if key not in q:
                    raise DatasetFormatError(f"{path}: question {q.get('id', hid)} lacks '{key}'")
            if q["answer"] not in answers:
                raise DatasetFormatError(
                    f"{path}: answer {q['answer']!r} of {q['id']} not in vocab"
                )
            e = q["expert"]
            if len(e["poses"]) != len(e["actions"]) + 1:
                raise DatasetFormatError(f"{path}: {q['id']}: poses and actions do not match")
    d["fingerprint"] = hashlib.sha256(raw).hexdigest()[:16]
    if check_houses:
        seed = d["config"]["seed"]
        for hid, digest in d["house_sha256"].items():
            hpath = folder / d.get("houses_dir", "houses") / f"{hid}.json"
            if not hpath.exists():
                raise DatasetFormatError(f"{path}: house file {hpath} is missing; {fix}")
            if house_digest(hpath) != digest:
                raise DatasetFormatError(
                    f"{path}: house {hpath.name} differs from the one the dataset was built on "
                    f"(seed {seed}); {fix}"
                )
    return d


def house_path(folder: str | os.PathLike, dataset: dict, house_id: str) -> Path:
    """Path of a dataset's house file."""
    seed = dataset["config"]["seed"]
    index = int(house_id.rsplit("_", 1)[1])
    return Path(folder) / dataset.get("houses_dir", "houses") / house_filename(seed, index)
