"""The question engine: templates (data) instantiated on a house and answered by their programs.

For every template, the engine enumerates its placeholder values over what the house holds
(object categories, room types, relations), fills the program, and executes it
(:func:`eqa.questions.operators.execute`). Programs that fail a filter (uniqueness, blacklist,
size, ambiguity) yield no question; the engine counts them per reason so the build can report
what each filter removed.
"""

from __future__ import annotations

import copy
import json
from collections import Counter
from dataclasses import asdict, dataclass
from functools import lru_cache
from importlib import resources
from typing import Any

import numpy as np

from eqa.house.catalog import CATEGORY, ROOM_TYPES
from eqa.house.model import House
from eqa.questions.operators import ProgramError, Scene, execute

PRESET_TYPES = {
    "eqa-v1": ("location", "color", "color_room", "preposition"),
    "eqa-full": (
        "location",
        "color",
        "color_room",
        "preposition",
        "existence",
        "logical",
        "count",
        "room_count",
        "distance",
    ),
}


@dataclass
class Question:
    """One question with its filled program, answer and what it is about."""

    id: str
    house: str
    type: str
    template: int
    question: str
    answer: str
    program: list[dict]
    target_object: int | None
    target_room: int | None
    view_also: int | None = None
    """A second object the target view should show (the answer of a preposition question)."""

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready form."""
        return asdict(self)


@lru_cache(maxsize=1)
def load_templates() -> dict[str, Any]:
    """The template file shipped with the package (``eqa/questions/templates.json``)."""
    text = resources.files("eqa.questions").joinpath("templates.json").read_text()
    return json.loads(text)


def display(name: str) -> str:
    """Catalogue name to words: ``kitchen_counter`` -> ``kitchen counter``."""
    return name.replace("_", " ")


def plural(name: str) -> str:
    """English plural of a display name (last word)."""
    words = display(name).split()
    w = words[-1]
    if w.endswith("shelf"):
        w = w[:-1] + "ves"
    elif w.endswith(("s", "sh", "ch", "x")):
        w += "es"
    elif w.endswith("y") and w[-2] not in "aeiou":
        w = w[:-1] + "ies"
    else:
        w += "s"
    return " ".join([*words[:-1], w])


def make_scene(house: House) -> Scene:
    """The :class:`Scene` of ``house`` under the shipped blacklists."""
    t = load_templates()
    bl = t["blacklists"]
    return Scene(house, bl["objects"], frozenset(bl["rooms"]), bl["min_volume"])


def fill(template: dict, params: dict[str, str]) -> tuple[str, list[dict]]:
    """Question text and program of ``template`` with placeholders replaced by ``params``."""
    text = template["text"]
    for k, v in params.items():
        text = text.replace(f"<{k}S>", plural(v)).replace(f"<{k}>", display(v))
    program = copy.deepcopy(template["program"])
    for node in program:
        args = []
        for a in node.get("args", ()):
            if isinstance(a, str) and a.startswith("<") and a.endswith(">"):
                args.append(params[a[1:-1]])
            else:
                args.append(a)
        if node["op"] == "blacklist":
            args = [template["type"]]
        if args:
            node["args"] = args
    return text, program


def _absent_favourite(house: House, room_id: int) -> str | None:
    """The category most at home in this room's type that the room lacks (for "no" answers)."""
    rtype = house.rooms[room_id].type
    present = {o.category for o in house.objects if o.room == room_id}
    ranked = sorted(
        (c for c in CATEGORY.values() if rtype in c.rooms and c.name not in present),
        key=lambda c: (-c.rooms[rtype], c.name),
    )
    return ranked[0].name if ranked else None


def _param_sets(scene: Scene, template: dict, rng: np.random.Generator) -> list[dict[str, str]]:
    """Placeholder values to try for ``template`` on this house."""
    h = scene.house
    relations = load_templates()["relations"]
    kind = template["type"]
    text = template["text"]
    house_cats = sorted({o.category for o in h.objects})
    room_types = sorted({h.rooms[r].type for r in scene.rooms})

    def cats_in(rtype: str) -> list[str]:
        return sorted({o.category for o in h.objects if h.rooms[o.room].type == rtype})

    def room_of(rtype: str) -> int | None:
        ids = [r for r in scene.rooms if h.rooms[r].type == rtype]
        return ids[0] if len(ids) == 1 else None

    if kind in ("location", "color"):
        return [{"OBJ": c} for c in house_cats]
    if kind == "color_room":
        return [{"ROOM": r, "OBJ": c} for r in room_types for c in cats_in(r)]
    if kind == "preposition":
        if "<ROOM>" in text:
            return [
                {"ROOM": r, "OBJ": c, "REL": rel}
                for r in room_types
                for c in cats_in(r)
                for rel in relations
            ]
        return [{"OBJ": c, "REL": rel} for c in house_cats for rel in relations]
    if kind in ("existence", "count"):
        out = []
        for r in room_types:
            out += [{"ROOM": r, "OBJ": c} for c in cats_in(r)]
            rid = room_of(r)
            absent = _absent_favourite(h, rid) if rid is not None else None
            if absent:
                out.append({"ROOM": r, "OBJ": absent})
        return out
    if kind == "logical":
        out = []
        for r in room_types:
            present = cats_in(r)
            rid = room_of(r)
            absent = _absent_favourite(h, rid) if rid is not None else None
            if len(present) >= 2:
                a, b = rng.choice(present, 2, replace=False)
                out.append({"ROOM": r, "OBJ": str(a), "OBJ2": str(b)})
            if present and absent:
                a = str(rng.choice(present))
                pair = [a, absent] if rng.random() < 0.5 else [absent, a]
                out.append({"ROOM": r, "OBJ": pair[0], "OBJ2": pair[1]})
        return out
    if kind == "room_count":
        return [{"ROOM": r} for r in ROOM_TYPES if r not in scene.room_blacklist]
    if kind == "distance":
        out = []
        for r in room_types:
            cats = [c for c in cats_in(r) if c != "none"]
            triples = [
                {"ROOM": r, "OBJ": a, "OBJ2": b, "OBJ3": c}
                for a in cats
                for b in cats
                for c in cats
                if len({a, b, c}) == 3 and b < c
            ]
            if triples:
                picks = rng.choice(len(triples), min(len(triples), 6), replace=False)
                out += [triples[int(i)] for i in sorted(picks)]
        return out
    raise ValueError(f"unknown template type {kind!r}")


def _why_missing(scene: Scene, category: str) -> str | None:
    """Why no eligible object of ``category`` exists although the house has some."""
    h = scene.house
    present = [o for o in h.objects if o.category == category]
    if not present or any(o.id in set(scene.objects) for o in present):
        return None
    if all(h.rooms[o.room].type in scene.room_blacklist for o in present):
        return "room blacklisted"
    return "too small"


def _target(scene: Scene, template: dict, values: list) -> tuple[int | None, int | None]:
    """(room, object) a question is about: the value of its template's ``target`` node.

    Object templates name an object (its room follows); room templates a room, or for
    room_count the list of counted rooms (the largest is the target; the house's largest
    room when there are none).
    """
    house = scene.house
    target = values[template["target"]]
    if template["target_kind"] == "object":
        return house.objects[target].room, int(target)
    if isinstance(target, list):
        pool = target or scene.rooms
        return max(pool, key=lambda r: house.rooms[r].area, default=None), None
    return int(target), None


def house_questions(
    house: House, types: tuple[str, ...], seed: int = 0
) -> tuple[list[Question], Counter]:
    """Every question of the given ``types`` that has a well-defined answer on ``house``.

    Returns:
        The questions, and a Counter of how many candidate programs each filter removed.
    """
    templates = load_templates()["templates"]
    scene = make_scene(house)
    rng = np.random.default_rng(np.random.SeedSequence([seed, house.seed, house.index]))
    removed: Counter = Counter()
    out: list[Question] = []
    seen: set[str] = set()
    for t_idx, template in enumerate(templates):
        if template["type"] not in types:
            continue
        for params in _param_sets(scene, template, rng):
            text, program = fill(template, params)
            if text in seen:
                continue
            try:
                values = execute(scene, program)
            except ProgramError as e:
                if e.reason == "absent":
                    why = _why_missing(scene, params.get("OBJ", ""))
                    if why:
                        removed[why] += 1
                    continue  # nothing to ask about
                removed[e.reason] += 1
                continue
            target_room, target_obj = _target(scene, template, values)
            also = values[template["view_also"]] if "view_also" in template else None
            seen.add(text)
            out.append(
                Question(
                    id=f"{house.id}/{len(out):03d}",
                    house=house.id,
                    type=template["type"],
                    template=t_idx,
                    question=text,
                    answer=str(values[-1]),
                    program=program,
                    target_object=target_obj,
                    target_room=target_room,
                    view_also=None if also is None else int(also),
                )
            )
    return out, removed


def entropy_filter(
    questions: list[Question], min_entropy: float = 0.5, min_count: int = 4
) -> tuple[list[Question], dict[str, int]]:
    """Keep questions whose string's answers across houses have normalised entropy >= min.

    H = -sum_a p(a) log_n p(a) over the n distinct answers of the string (H = 0 when n = 1);
    strings asked fewer than ``min_count`` times are dropped too (REFERENCE.md, after the
    public EQA release).
    """
    by_text: dict[str, Counter] = {}
    for q in questions:
        by_text.setdefault(q.question, Counter())[q.answer] += 1
    keep_text = {
        t
        for t, c in by_text.items()
        if sum(c.values()) >= min_count and normalised_entropy(c) >= min_entropy
    }
    kept = [q for q in questions if q.question in keep_text]
    low_count = sum(1 for q in questions if sum(by_text[q.question].values()) < min_count)
    return kept, {
        "rare question string": low_count,
        "low answer entropy": len(questions) - len(kept) - low_count,
    }


def normalised_entropy(counts: Counter) -> float:
    """Entropy of an answer distribution in base n (n distinct answers), 0 for one answer."""
    n = len(counts)
    if n <= 1:
        return 0.0
    p = np.array(list(counts.values()), dtype=float)
    p /= p.sum()
    return float(-(p * np.log(p)).sum() / np.log(n))
