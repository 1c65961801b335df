"""The question engine on hand-built houses, the entropy filter and the vocabularies."""

from collections import Counter

import pytest

from eqa.house.catalog import COLORS, ROOM_TYPES
from eqa.house.generate import generate_house
from eqa.house.model import House, HouseObject, Room
from eqa.questions.engine import (
    PRESET_TYPES,
    Question,
    entropy_filter,
    fill,
    house_questions,
    load_templates,
    make_scene,
    normalised_entropy,
    plural,
)
from eqa.questions.operators import ARITY, OPERATORS, ProgramError, execute
from eqa.questions.vocab import answer_vocab, encode_question, question_vocab

GREY = (128, 128, 128)


def obj(i, cat, room, color, pos, size, support=None, relation=None, yaw=0):
    return HouseObject(
        i, cat, room, color, COLORS[color], pos, size, yaw, "middle", support, relation
    )


def hand_house() -> House:
    """Living room with a red sofa, a table with a vase on it and a painting above the sofa;
    a kitchen with a blue kettle on a counter; a bedroom with two beds; a hallway with a plant."""
    rooms = (
        Room(0, "living_room", (0.0, 0.0, 6.0, 5.0), GREY, GREY),
        Room(1, "kitchen", (6.0, 0.0, 10.0, 5.0), GREY, GREY),
        Room(2, "bedroom", (0.0, 5.0, 6.0, 10.0), GREY, GREY),
        Room(3, "hallway", (6.0, 5.0, 10.0, 10.0), GREY, GREY),
    )
    objects = (
        obj(0, "sofa", 0, "red", (3.0, 0.5, 0.0), (2.0, 0.9, 0.8)),
        obj(1, "coffee_table", 0, "brown", (3.0, 2.5, 0.0), (1.0, 0.6, 0.45)),
        obj(2, "vase", 0, "green", (3.0, 2.5, 0.45), (0.2, 0.2, 0.3), support=1, relation="on"),
        obj(
            3,
            "painting",
            0,
            "yellow",
            (3.0, 0.08, 1.2),
            (0.8, 0.05, 0.6),
            support=0,
            relation="above",
        ),
        obj(4, "kitchen_counter", 1, "white", (8.0, 0.35, 0.0), (2.0, 0.6, 0.9)),
        obj(5, "kettle", 1, "blue", (8.0, 0.35, 0.9), (0.2, 0.18, 0.25), support=4, relation="on"),
        obj(6, "bed", 2, "white", (1.5, 6.0, 0.0), (1.5, 2.0, 1.0)),
        obj(7, "bed", 2, "pink", (4.5, 6.0, 0.0), (1.5, 2.0, 1.0)),
        obj(8, "plant", 3, "green", (9.0, 9.0, 0.0), (0.5, 0.5, 1.0)),
        obj(9, "armchair", 0, "blue", (4.4, 0.5, 0.0), (0.8, 0.8, 0.9)),
        obj(10, "fireplace", 0, "gray", (3.0, 4.7, 0.0), (1.4, 0.45, 1.1)),
    )
    return House("hand", 0, 0, 1, 2.7, 0.1, rooms, (), objects)


def ask(house, text) -> str:
    qs, _ = house_questions(house, PRESET_TYPES["eqa-full"])
    found = [q for q in qs if q.question == text]
    assert found, f"no question {text!r}; have e.g. {[q.question for q in qs[:5]]}"
    return found[0].answer


def test_each_type_answers_correctly_on_a_hand_built_house():
    h = hand_house()
    assert ask(h, "what room is the sofa located in?") == "living_room"
    assert ask(h, "what color is the kettle?") == "blue"
    assert ask(h, "what color is the sofa in the living room?") == "red"
    assert ask(h, "what is on the coffee table?") == "vase"
    assert ask(h, "what is on the kitchen counter?") == "kettle"
    assert ask(h, "what is above the sofa?") == "painting"
    assert ask(h, "what is below the painting?") == "sofa"
    assert ask(h, "what is next to the sofa?") == "armchair"
    assert ask(h, "is there a sofa in the living room?") == "yes"
    assert ask(h, "how many beds are in the bedroom?") == "2"
    assert ask(h, "how many bedrooms are in the house?") == "1"
    assert ask(h, "how many garages are in the house?") == "0"


def run(house, qtype, params, which=0):
    """Execute the ``which``-th template of ``qtype`` with ``params`` and return the answer."""
    tpl = [t for t in load_templates()["templates"] if t["type"] == qtype][which]
    _, program = fill(tpl, params)
    return execute(make_scene(house), program)[-1]


def test_logical_and_distance_programs():
    h = hand_house()
    both = {"ROOM": "living_room", "OBJ": "sofa", "OBJ2": "armchair"}
    assert run(h, "logical", both) == "yes"
    assert run(h, "logical", {**both, "OBJ2": "piano"}) == "no"
    near_far = {"ROOM": "living_room", "OBJ": "sofa", "OBJ2": "armchair", "OBJ3": "fireplace"}
    assert run(h, "distance", near_far) == "yes"
    assert run(h, "distance", {**near_far, "OBJ2": "fireplace", "OBJ3": "armchair"}) == "no"
    with pytest.raises(ProgramError, match="ambiguous"):  # coffee table: neither near nor far
        run(h, "distance", {**near_far, "OBJ3": "coffee_table"})


def test_no_answers_and_zero_counts_use_the_absent_favourite():
    h = hand_house()
    qs, _ = house_questions(h, PRESET_TYPES["eqa-full"])
    no = [q for q in qs if q.type == "existence" and q.answer == "no"]
    assert {q.question for q in no} >= {"is there a refrigerator in the kitchen?"}
    zero = [q for q in qs if q.type == "count" and q.answer == "0"]
    assert "how many refrigerators are in the kitchen?" in {q.question for q in zero}
    logical = [q for q in qs if q.type == "logical"]
    assert logical and all(q.answer in ("yes", "no") for q in logical)


def test_filters_uniqueness_blacklist_and_hallways():
    h = hand_house()
    qs, removed = house_questions(h, PRESET_TYPES["eqa-full"])
    texts = {q.question for q in qs}
    # Two beds: no "what color is the bed?"; hallway plant: the hallway is blacklisted.
    assert "what color is the bed?" not in texts
    assert not any("plant" in t for t in texts)
    assert removed["not unique"] > 0 and removed["room blacklisted"] > 0
    scene = make_scene(h)
    tpl = load_templates()["templates"][0]
    _, program = fill(tpl, {"OBJ": "bed"})
    with pytest.raises(ProgramError, match="not unique"):
        execute(scene, program)


def test_every_program_reexecuted_gives_its_answer():
    for i in range(5):
        h = generate_house(2, i)
        scene = make_scene(h)
        qs, _ = house_questions(h, PRESET_TYPES["eqa-full"])
        assert qs
        for q in qs:
            assert str(execute(scene, q.program)[-1]) == q.answer


def test_templates_match_the_operator_catalogue():
    t = load_templates()
    assert {x["type"] for x in t["templates"]} == set(PRESET_TYPES["eqa-full"])
    for tpl in t["templates"]:
        for k, node in enumerate(tpl["program"]):
            assert node["op"] in OPERATORS
            assert len(node.get("inputs", ())) == ARITY[node["op"]], (tpl["text"], node)
            assert all(i < k for i in node.get("inputs", ()))
        assert 0 <= tpl["target"] < len(tpl["program"])
        assert tpl["target_kind"] in ("object", "room")


def test_entropy_filter_on_a_crafted_distribution():
    def q(text, answer, i):
        return Question(str(i), "h", "color", 0, text, answer, [], None, None)

    qs = []
    qs += [q("always red?", "red", i) for i in range(10)]  # H = 0: dropped
    qs += [q("even?", a, i) for i, a in enumerate(["red", "blue"] * 3)]  # H = 1: kept
    qs += [q("skewed?", a, i) for i, a in enumerate(["red"] * 9 + ["blue"])]  # H = 0.47: dropped
    qs += [q("rare?", a, i) for i, a in enumerate(["red", "blue", "green"])]  # 3 < 4: dropped
    kept, removed = entropy_filter(qs)
    assert {x.question for x in kept} == {"even?"}
    assert removed == {"rare question string": 3, "low answer entropy": 20}
    assert normalised_entropy(Counter({"a": 9, "b": 1})) == pytest.approx(0.469, abs=1e-3)
    assert normalised_entropy(Counter({"a": 5})) == 0.0


def test_vocabularies_cover_every_question_and_answer():
    qv, av = question_vocab(), answer_vocab()
    assert list(qv)[:4] == ["<NULL>", "<START>", "<END>", "<UNK>"]
    assert {"yes", "no", "0", "5", "living_room", "kitchen_counter", "red"} <= set(av)
    assert not {r for r in ROOM_TYPES if r == "hallway"} & set(av)
    for i in range(5):
        for q in house_questions(generate_house(4, i), PRESET_TYPES["eqa-full"])[0]:
            ids = encode_question(q.question, qv, 24)
            assert qv["<UNK>"] not in ids, q.question
            assert q.answer in av
    assert plural("bookshelf") == "bookshelves" and plural("bench") == "benches"
