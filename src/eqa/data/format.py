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
import math
import os
from collections import Counter
from collections.abc import Mapping
from dataclasses import asdict
from pathlib import Path
from typing import Any, NotRequired, TypedDict, cast

import numpy as np

from eqa.fileio import atomic_write_text, file_digest
from eqa.house.generate import GENERATOR_VERSION, house_filename
from eqa.house.model import House
from eqa.questions.engine import Question
from eqa.questions.vocab import answer_vocab, question_tokens, question_vocab
from eqa.sim.agent import N_HEADINGS

FORMAT_NAME = "eqa-dataset"
FORMAT_VERSION = 1
SPLITS = ("train", "val", "test")
LEGACY_TARGET_MARGIN = 1.0  # the target margin of builds before version 3 of the build


Pose = list[float]  # [x, y, heading index]: yaw = 9 degrees x heading, from +x


class TargetRecord(TypedDict):
    """``question["target"]``: what the question is about and the expert's best view of it."""

    object: int | None  # object id, None for a question about a room
    room: int  # room id (the object's room for object questions)
    also: int | None  # preposition questions: the answer object the view also shows
    pose: Pose  # the best view, where the expert path ends
    visible_share: float  # share of the semantic frame the object covers from there


class ExpertRecord(TypedDict):
    """``question["expert"]``: the shortest action sequence to the best view."""

    actions: list[int]  # 0 forward, 1 left, 2 right, 3 stop (the last one)
    poses: list[Pose]  # len(actions) + 1: before each action, then the end
    geodesic_m: float  # geodesic distance from the source to the target view
    spawns: dict[str, int]  # "T10" -> index into poses, 10 actions before the end


class BoxRecord(TypedDict):
    """One entry of ``question["bbox"]`` (as in the EQA v1 release)."""

    type: str  # "object" or "room"
    name: str  # category or room type
    id: int
    box: list[float]  # object: [x0, y0, z0, x1, y1, z1]; room: [x0, y0, x1, y1]


class QuestionRecord(TypedDict):
    """One question of ``dataset["questions"][house]``."""

    id: str  # "s0_00000/007"
    house: str
    type: str  # location, color, color_room, preposition, ...
    template: int
    question: str
    answer: str  # multi-word answers use "_"
    program: list[dict[str, Any]]  # functional program: [{"op", "inputs", "args"}, ...]
    bbox: list[BoxRecord]
    target: TargetRecord
    expert: ExpertRecord


class DatasetRecord(TypedDict):
    """``dataset.json`` as :func:`load_dataset` returns it (see docs/FORMATS.md)."""

    format: str
    version: int
    config: dict[str, Any]  # eqa.data.config.DatasetConfig as a dict
    generator_version: int
    houses_dir: str
    house_sha256: dict[str, str]
    splits: dict[str, list[str]]  # train / val / test -> house ids
    vocab: dict[str, dict[str, int]]  # "questions" and "answers": token / answer -> id
    filters: dict[str, int]  # questions each filter removed
    summary: dict[str, Any]
    questions: dict[str, list[QuestionRecord]]  # by house id
    fingerprint: NotRequired[str]  # added by load_dataset: a hash of the file's bytes


class DatasetFormatError(ValueError):
    """A dataset file is corrupt, of another version, or does not match its houses."""


def house_digest(path: str | os.PathLike) -> str:
    """SHA-256 of a house file's bytes."""
    return file_digest(path)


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
    dataset: dict[str, Any] = {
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


def summarise(dataset: Mapping[str, Any]) -> dict[str, Any]:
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


def save_dataset(dataset: DatasetRecord, path: str | os.PathLike) -> None:
    """Write the dataset atomically."""
    atomic_write_text(path, json.dumps(dataset, separators=(",", ":")) + "\n")


def load_dataset(folder: str | os.PathLike, check_houses: bool = True) -> DatasetRecord:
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
    except IsADirectoryError:
        raise DatasetFormatError(f"{path}: is a folder, not a dataset.json; {fix}") from None
    except UnicodeDecodeError as e:
        raise DatasetFormatError(f"{path}: not UTF-8 text ({e.reason}); {fix}") from None
    except json.JSONDecodeError as e:
        raise DatasetFormatError(
            f"{path}: corrupt JSON ({e.msg} at line {e.lineno}); {fix}"
        ) from None
    validate_dataset(d, str(path))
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
    return cast(DatasetRecord, d)


def target_margin(dataset: DatasetRecord) -> float:
    """The dataset's target margin (m); datasets built before it was a config value used 1 m."""
    return float(dataset["config"].get("target_margin", LEGACY_TARGET_MARGIN))


class _Check:
    """Raises DatasetFormatError naming the file, the field and the fix."""

    fix = "rebuild it with `eqa dataset build`"

    def __init__(self, source: str):
        self.source = source

    def fail(self, where: str, problem: str) -> DatasetFormatError:
        return DatasetFormatError(f"{self.source}: {where} {problem}; {self.fix}")

    def dict_(self, v: Any, where: str) -> dict:
        if not isinstance(v, dict):
            raise self.fail(where, f"must be an object, got {type(v).__name__}")
        return v

    def list_(self, v: Any, where: str) -> list:
        if not isinstance(v, list):
            raise self.fail(where, f"must be a list, got {type(v).__name__}")
        return v

    def int_(self, v: Any, where: str, lo: int, hi: int) -> int:
        if isinstance(v, bool) or not isinstance(v, int) or not lo <= v <= hi:
            raise self.fail(where, f"must be an integer in {lo}..{hi}, got {v!r}")
        return v

    def num(self, v: Any, where: str) -> float:
        if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(v):
            raise self.fail(where, f"must be a finite number, got {v!r}")
        return float(v)

    def str_(self, v: Any, where: str) -> str:
        if not isinstance(v, str):
            raise self.fail(where, f"must be a string, got {type(v).__name__}")
        return v

    def pose(self, v: Any, where: str) -> None:
        if not isinstance(v, list) or len(v) != 3:
            raise self.fail(where, "must be a pose [x, y, heading]")
        self.num(v[0], f"{where}[0]")
        self.num(v[1], f"{where}[1]")
        self.int_(v[2], f"{where}[2]", 0, N_HEADINGS - 1)


def validate_dataset(d: Any, source: str = "<dataset>") -> None:
    """Check a parsed ``dataset.json``: layout, types and values of every question.

    Raises:
        DatasetFormatError: naming the file, the field (``questions.HOUSE[i].expert.actions[j]``)
            and the fix.
    """
    c = _Check(source)
    if not isinstance(d, dict):
        raise DatasetFormatError(
            f"{source}: not an {FORMAT_NAME} file (not a JSON object); {c.fix}"
        )
    if d.get("format") != FORMAT_NAME:
        raise DatasetFormatError(
            f"{source}: not an {FORMAT_NAME} file (field 'format' is {d.get('format')!r}); {c.fix}"
        )
    if d.get("version") != FORMAT_VERSION:
        raise DatasetFormatError(
            f"{source}: version {d.get('version')!r}, this eqa reads version {FORMAT_VERSION}; "
            f"{c.fix}"
        )
    for key in ("config", "splits", "vocab", "questions", "house_sha256"):
        if key not in d:
            raise c.fail(f"field '{key}'", "is missing")
    config = c.dict_(d["config"], "config")
    c.int_(config.get("seed"), "config.seed", 0, 2**63)
    if "target_margin" in config:
        margin = c.num(config["target_margin"], "config.target_margin")
        if margin <= 0:
            raise c.fail("config.target_margin", f"must be positive, got {margin}")
    splits = c.dict_(d["splits"], "splits")
    digests = c.dict_(d["house_sha256"], "house_sha256")
    for h, digest in digests.items():
        c.str_(digest, f"house_sha256.{h}")
    seen: set[str] = set()
    for split in SPLITS:
        if split not in splits:
            raise c.fail(f"split '{split}'", "is missing")
        houses = c.list_(splits[split], f"splits.{split}")
        for i, h in enumerate(houses):
            where = f"splits.{split}[{i}]"
            c.str_(h, where)
            if h in seen:
                raise c.fail(where, f"names house {h!r}, which is in two splits")
            if h not in digests:
                raise c.fail(
                    where, f"names house {h!r}, which has no entry in house_sha256 (unchecked)"
                )
            seen.add(h)
    vocab = c.dict_(d["vocab"], "vocab")
    for name in ("questions", "answers"):
        table = c.dict_(vocab.get(name), f"vocab.{name}")
        for word, idx in table.items():
            c.int_(idx, f"vocab.{name}[{word!r}]", 0, len(table) - 1)
    answers = vocab["answers"]
    questions = c.dict_(d["questions"], "questions")
    for hid, qs in questions.items():
        if hid not in seen:
            raise c.fail(
                f"questions.{hid}", "is about a house in no split (splits.train, val, test)"
            )
        for i, q in enumerate(c.list_(qs, f"questions.{hid}")):
            _check_question(c, q, f"questions.{hid}[{i}]", hid, answers)


def _check_question(c: _Check, q: Any, where: str, hid: str, answers: dict) -> None:
    q = c.dict_(q, where)
    for key in ("id", "question", "answer", "type", "program", "target", "expert"):
        if key not in q:
            raise c.fail(f"{where} ({q.get('id', '?')})", f"lacks '{key}'")
    qid = c.str_(q["id"], f"{where}.id")
    c.str_(q["question"], f"{where}.question")
    c.str_(q["type"], f"{where}.type")
    if q.get("house", hid) != hid:
        raise c.fail(f"{where}.house", f"is {q.get('house')!r} but the question is under {hid}")
    if c.str_(q["answer"], f"{where}.answer") not in answers:
        raise c.fail(f"{where}.answer", f"{q['answer']!r} of {qid} is not in the vocabulary")
    t = c.dict_(q["target"], f"{where}.target")
    if t.get("object") is not None:
        c.int_(t["object"], f"{where}.target.object", 0, 10**6)
    c.int_(t.get("room"), f"{where}.target.room", 0, 10**6)
    e = c.dict_(q["expert"], f"{where}.expert")
    for key in ("actions", "poses"):
        if key not in e:
            raise c.fail(f"{where}.expert ({qid})", f"lacks '{key}'")
    actions = c.list_(e["actions"], f"{where}.expert.actions")
    if not all(type(a) is int and 0 <= a <= 3 for a in actions):  # fast path, then the culprit
        for k, a in enumerate(actions):
            c.int_(a, f"{where}.expert.actions[{k}]", 0, 3)
    poses = c.list_(e["poses"], f"{where}.expert.poses")
    if len(poses) != len(actions) + 1:
        raise c.fail(f"{where}.expert ({qid})", "has poses and actions that do not match")
    num = (int, float)
    if not all(
        type(p) is list
        and len(p) == 3
        and type(p[0]) in num
        and type(p[1]) in num
        and type(p[2]) is int
        and 0 <= p[2] < N_HEADINGS
        and math.isfinite(p[0])
        and math.isfinite(p[1])
        for p in poses
    ):
        for k, p in enumerate(poses):
            c.pose(p, f"{where}.expert.poses[{k}]")
    for name, idx in c.dict_(e.get("spawns", {}), f"{where}.expert.spawns").items():
        c.int_(idx, f"{where}.expert.spawns.{name}", 0, len(actions))


def house_path(folder: str | os.PathLike, dataset: DatasetRecord, house_id: str) -> Path:
    """Path of a dataset's house file."""
    seed = dataset["config"]["seed"]
    index = int(house_id.rsplit("_", 1)[1])
    return Path(folder) / dataset.get("houses_dir", "houses") / house_filename(seed, index)


def question_table(dataset: DatasetRecord, ids: list[str]) -> dict[str, Any]:
    """Token ids, answer ids, types, splits and texts of the questions, in the order of ``ids``.

    ``tokens`` is (N, QUESTION_LENGTH) int64 and ``answers`` (N,) int64 (numpy arrays).
    """
    qv, av = dataset["vocab"]["questions"], dataset["vocab"]["answers"]
    split_of = {h: s for s, hs in dataset["splits"].items() for h in hs}
    by_id = {q["id"]: q for qs in dataset["questions"].values() for q in qs}
    qs = [by_id[i] for i in ids]
    return {
        "tokens": question_tokens([q["question"] for q in qs], qv),
        "answers": np.array([av[q["answer"]] for q in qs], dtype=np.int64),
        "types": [q["type"] for q in qs],
        "splits": np.array([split_of[q["house"]] for q in qs]),
        "questions": [q["question"] for q in qs],
    }
