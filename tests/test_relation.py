"""The relation answerer: preposition questions weighed by what is marked beside the object."""

from types import SimpleNamespace

import numpy as np
import pytest

from eqa.data.format import load_dataset
from eqa.house.catalog import SEMANTIC_ID
from eqa.rollout import relation
from eqa.rollout.modular import TruePerception, question_category

SOFA, LAMP, VASE, TABLE = (SEMANTIC_ID[n] for n in ("sofa", "table_lamp", "vase", "side_table"))
WALL = SEMANTIC_ID["wall"]


def _box(h=20, w=20, rows=(8, 12), cols=(8, 12)) -> np.ndarray:
    t = np.zeros((h, w), bool)
    t[rows[0] : rows[1], cols[0] : cols[1]] = True
    return t


def test_each_relation_looks_where_its_other_object_stands():
    t = _box()  # rows 8-11, columns 8-11: 4 x 4
    on, above = relation.region("on", t), relation.region("above", t)
    below, beside = relation.region("below", t), relation.region("next to", t)
    assert not (on | above | below | beside)[t].any()  # never the object itself
    assert on[4, 10] and not on[3, 10] and not on[10, 13]  # over it, up to its height
    assert above[0, 10] and not above[13, 10]  # higher above, not under it
    assert below[19, 10] and below[14, 6] and not below[5, 10]  # under it, a little wider
    assert beside[10, 4] and beside[10, 15] and not beside[5, 10] and not beside[10, 0]
    with pytest.raises(ValueError, match="unknown relation 'inside'"):
        relation.region("inside", t)
    with pytest.raises(ValueError, match="marks no pixel"):
        relation.region("on", np.zeros((4, 4), bool))


def test_neighbours_count_by_category_near_the_object_s_depth():
    t = _box()
    labels = np.full((20, 20), WALL)
    labels[t] = TABLE
    labels[5:8, 9:11] = VASE  # 6 pixels on the table
    labels[0:2, 9:11] = LAMP  # 4 pixels higher up, but far behind it
    depth = np.full((20, 20), 2.0, np.float32)
    depth[0:2] = 2.0 + relation.DEPTH_GAP + 0.5
    got = relation.neighbour_counts(depth[None], t[None], labels[None], "above", TABLE)
    assert got[VASE] == 6 and got[LAMP] == 0  # the lamp lies beyond the depth gap
    assert got[WALL] == 0 and got[TABLE] == 0  # structure and the object's own category
    # a frame marking too little of the object is not read
    few = np.zeros_like(t)
    few[10, 10] = True
    assert relation.MIN_TARGET > 1
    none = relation.neighbour_counts(depth[None], few[None], labels[None], "above", TABLE)
    assert not none.any()


def test_counted_categories_rise_and_an_uncounted_answer_keeps_its_order():
    answers = {"sofa": 0, "vase": 1, "yes": 2, "table_lamp": 3}
    to_answer = relation.answer_ids(answers)
    assert to_answer[VASE] == 1 and to_answer[WALL] == -1
    scores = np.array([2.0, 0.5, 1.0, 0.0], np.float32)
    counts = np.zeros(len(to_answer), np.int64)
    same = relation.fused_scores(scores, counts, to_answer)
    assert np.allclose(np.exp(same).sum(), 1.0) and same.argmax() == 0
    assert np.array_equal(np.argsort(same), np.argsort(scores))
    counts[VASE] = 30
    got = relation.fused_scores(scores, counts, to_answer)
    assert got.argmax() == 1  # log(31) > 1.5 + the gap of the log-softmax
    assert np.allclose(np.delete(got, 1), np.delete(same, 1))


def _expert_runs(ds, hid):
    qs = [q for q in ds["questions"].get(hid, []) if q["type"] in relation.RELATION_TYPES]
    last = [q["expert"]["poses"][-5:] for q in qs]
    runs = [
        SimpleNamespace(q=q, row="Forward-only", poses=p) for q, p in zip(qs, last, strict=True)
    ]
    return qs, last, runs


def test_on_true_semantics_the_worker_names_the_neighbour_the_expert_s_view_shows(
    tiny, tiny_run, monkeypatch
):
    from eqa.rollout import episodes
    from eqa.rollout.episodes import RolloutWorker

    render = episodes.render_poses
    monkeypatch.setattr(  # TruePerception reads the semantic render and its depth
        episodes,
        "render_poses",
        lambda r, poses, semantic=False, depth=True: render(r, poses, True),
    )
    w = RolloutWorker(
        tiny, str(tiny_run / "cnn.pt"), str(tiny_run / "vqa.pt"), {}, relation_answer=True
    )
    w._perceptions["Modular-CNN"] = TruePerception()
    ds = load_dataset(tiny, check_houses=False)
    answers = ds["vocab"]["answers"]
    right, flat = [], []
    for hid in sorted(ds["splits"]["test"]) + sorted(ds["splits"]["val"]):
        qs, last, runs = _expert_runs(ds, hid)
        if not qs:
            continue
        w.renderer.load(w.house(hid)[3])
        scores = np.zeros((len(qs), len(answers)), np.float32)  # an answerer with no opinion
        w._read_relations(runs, last, scores)
        for s, q in zip(scores, qs, strict=True):
            if np.ptp(s) > 0:
                right.append(int(s.argmax()) == answers[q["answer"]])
            else:
                flat.append(q["id"])
    assert len(right) >= 5 and np.mean(right) >= 0.8, (right, flat)


class _Neighbour:
    """A stand-in perception: every frame shows the object amid category ``sid``."""

    def __init__(self, sid: int):
        self.sid = sid

    def __call__(self, frames, categories):
        t = np.zeros((len(frames), 20, 20), bool)
        t[:, 8:12, 4:16] = True
        labels = np.where(t, 0, self.sid)
        return np.ones(t.shape, np.float32), t, None, labels, None


def test_the_worker_weighs_only_own_rows_preposition_answers(tiny, tiny_run):
    from eqa.rollout.episodes import HouseJob, RolloutWorker

    ds = load_dataset(tiny, check_houses=False)
    hid = next(
        h
        for h in sorted(ds["splits"]["test"])
        if any(q["type"] in relation.RELATION_TYPES for q in ds["questions"].get(h, []))
    )
    rows = ["Forward-only", "Question-only", "ShortestPath+VQA"]
    job = HouseJob(hid, [q["id"] for q in ds["questions"][hid]], ["T10"], rows)
    args = (tiny, str(tiny_run / "cnn.pt"), str(tiny_run / "vqa.pt"), {})
    blind = str(tiny_run / "blind.pt")
    plain = RolloutWorker(*args, blind_ckpt=blind).run_house(job)[0]
    answers = ds["vocab"]["answers"]
    name = next(
        n for n in sorted(answers) if relation.answer_ids(answers)[SEMANTIC_ID.get(n, 0)] >= 0
    )
    w = RolloutWorker(*args, blind_ckpt=blind, relation_answer=True)
    w._perceptions["Modular-CNN"] = _Neighbour(SEMANTIC_ID[name])
    got = w.run_house(job)[0]
    qs = {q["id"]: q for q in ds["questions"][hid]}
    vase = answers[name]
    weighed = 0
    for a, b in zip(plain, got, strict=True):
        assert (a.question, a.row) == (b.question, b.row)
        q = qs[a.question]
        if q["type"] in relation.RELATION_TYPES and a.row == "Forward-only":
            if question_category(q["program"]) == name:  # its own category never counts
                assert np.array_equal(np.argsort(a.scores), np.argsort(b.scores))
                continue
            weighed += 1
            assert b.scores[vase] - np.delete(b.scores, vase).max() > (
                a.scores[vase] - np.delete(a.scores, vase).max()
            )
        else:  # another type, the expert's row or the blind one
            assert np.array_equal(a.scores, b.scores)
    assert weighed > 0


def test_the_table_refuses_the_relation_answerer_without_a_perception_network(tiny, tiny_run):
    from eqa.evaluate.nav import eval_nav

    with pytest.raises(FileNotFoundError, match="--relation-answerer"):
        eval_nav(tiny, tiny_run, "test", rows=["Forward-only"], relation_answerer=True, workers=1)
