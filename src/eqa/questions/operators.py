"""Program operators: small pure functions over a house's annotations (as in CLEVR).

Each operator takes the :class:`Scene`, its input values and its arguments, and returns a value:
a list of object ids, a list of room ids, one id, or an answer string. An operator that cannot
give a well-defined value raises :class:`ProgramError` with the reason, which the engine counts
per filter ("not unique", "blacklisted", ...).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

from eqa.house.model import House
from eqa.questions.relations import closer_answer, relations


class ProgramError(ValueError):
    """A program has no well-defined answer on this house; ``reason`` names the filter."""

    def __init__(self, reason: str, detail: str = ""):
        """Record the filter ``reason`` and an optional detail."""
        super().__init__(f"{reason}: {detail}" if detail else reason)
        self.reason = reason


@dataclass
class Scene:
    """What programs see of a house: eligible objects and rooms, relations, blacklists."""

    house: House
    blacklists: dict[str, list[str]]
    room_blacklist: frozenset[str]
    min_volume: float
    objects: list[int] = field(init=False)
    rooms: list[int] = field(init=False)
    relations: dict[str, dict[int, list[int]]] = field(init=False)

    def __post_init__(self):
        h = self.house
        self.rooms = [r.id for r in h.rooms if r.type not in self.room_blacklist]
        ok_rooms = set(self.rooms)
        self.objects = [
            o.id
            for o in h.objects
            if o.room in ok_rooms and o.size[0] * o.size[1] * o.size[2] >= self.min_volume
        ]
        self.relations = relations(h, set(self.objects))


Operator = Callable[..., object]


def _objects(s: Scene) -> list[int]:
    return list(s.objects)


def _rooms(s: Scene) -> list[int]:
    return list(s.rooms)


def _filter_category(s: Scene, objs: list[int], category: str) -> list[int]:
    return [o for o in objs if s.house.objects[o].category == category]


def _filter_room_type(s: Scene, rooms: list[int], room_type: str) -> list[int]:
    return [r for r in rooms if s.house.rooms[r].type == room_type]


def _objects_in(s: Scene, room: int) -> list[int]:
    return [o for o in s.objects if s.house.objects[o].room == room]


def _unique(s: Scene, items: list[int]) -> int:
    if len(items) != 1:
        raise ProgramError("not unique" if items else "absent", f"{len(items)} candidates")
    return items[0]


def _blacklist(s: Scene, obj: int, template_type: str) -> int:
    if s.house.objects[obj].category in s.blacklists.get(template_type, ()):
        raise ProgramError("blacklisted", s.house.objects[obj].category)
    return obj


def _query_room(s: Scene, obj: int) -> str:
    return s.house.rooms[s.house.objects[obj].room].type


def _query_color(s: Scene, obj: int) -> str:
    return s.house.objects[obj].color


def _query_category(s: Scene, obj: int) -> str:
    return s.house.objects[obj].category


def _relate(s: Scene, obj: int, relation: str) -> list[int]:
    return list(s.relations[relation].get(obj, ()))


def _count(s: Scene, items: list[int], max_count: int) -> str:
    if len(items) > max_count:
        raise ProgramError("count too large", str(len(items)))
    return str(len(items))


def _exist(s: Scene, items: list[int]) -> str:
    return "yes" if items else "no"


def _and(s: Scene, a: str, b: str) -> str:
    return "yes" if a == b == "yes" else "no"


def _closer(s: Scene, a: int, b: int, c: int) -> str:
    answer = closer_answer(s.house, a, b, c)
    if answer is None:
        raise ProgramError("ambiguous distance")
    return answer


OPERATORS: dict[str, Operator] = {
    "objects": _objects,
    "rooms": _rooms,
    "filter_category": _filter_category,
    "filter_room_type": _filter_room_type,
    "objects_in": _objects_in,
    "unique": _unique,
    "blacklist": _blacklist,
    "query_room": _query_room,
    "query_color": _query_color,
    "query_category": _query_category,
    "relate": _relate,
    "count": _count,
    "exist": _exist,
    "and": _and,
    "closer": _closer,
}
# Number of inputs each operator takes (checked against the templates by a test).
ARITY = {
    "objects": 0,
    "rooms": 0,
    "filter_category": 1,
    "filter_room_type": 1,
    "objects_in": 1,
    "unique": 1,
    "blacklist": 1,
    "query_room": 1,
    "query_color": 1,
    "query_category": 1,
    "relate": 1,
    "count": 1,
    "exist": 1,
    "and": 2,
    "closer": 3,
}


def execute(scene: Scene, program: list[dict]) -> list[object]:
    """Run ``program`` (nodes with ``op``, ``inputs``, ``args``, all placeholders filled).

    Returns:
        The value of every node; the last one is the answer.

    Raises:
        ProgramError: when some node has no well-defined value.
    """
    values: list[object] = []
    for node in program:
        fn = OPERATORS[node["op"]]
        ins = [values[i] for i in node.get("inputs", ())]
        values.append(fn(scene, *ins, *node.get("args", ())))
    return values
