"""The answer-stop rows: a navigator that also stops once the answer it would give has settled."""

import re

import numpy as np
import pytest

from eqa.data.format import load_dataset
from eqa.evaluate.nav import eval_nav
from eqa.models.nav import STOP
from eqa.rollout import answer_stop
from eqa.rollout.answer_stop import answer_stop_base, settled, watching
from eqa.rollout.colour import COLOUR_TYPES
from eqa.rollout.modular import TruePerception

ROW = "Modular-CNN+AnswerStop"


def test_the_rule_waits_for_its_first_pose_and_an_answer_sure_and_unchanged(monkeypatch):
    monkeypatch.setattr(answer_stop, "AFTER", 5)
    monkeypatch.setattr(answer_stop, "STABLE", 2)
    monkeypatch.setattr(answer_stop, "CONFIDENCE", 0.6)
    same = {3: 1, 4: 1, 5: 1, 6: 1}
    assert settled(same, 5, 0.7)
    assert not settled(same, 5, 0.5), "not sure enough"
    assert not settled(same, 4, 0.9), "before its first pose"
    assert not settled({3: 2, 4: 1, 5: 1}, 5, 0.9), "the answer changed two poses before"
    assert settled({3: 2, 4: 1, 5: 1, 6: 1}, 6, 0.9)
    assert not settled({4: 1, 5: 1}, 5, 0.9), "a pose before it was never answered"
    assert watching(3) and not watching(2), "the history starts STABLE poses before AFTER"
    assert (
        answer_stop_base(ROW) == "Modular-CNN" and answer_stop_base("Modular-CNN") == "Modular-CNN"
    )


class _Sure(TruePerception):
    """The simulator's perception, its weak target the sure one (the colour reader reads it)."""

    def __call__(self, frames, categories):
        depth, target, floor, labels, _ = super().__call__(frames, categories)
        return depth, target, floor, labels, target


@pytest.fixture
def worker(tiny, tiny_run, monkeypatch):
    """A colour-answering worker whose Modular-CNN sees through the simulator's render."""
    from eqa.rollout import episodes
    from eqa.rollout.episodes import RolloutWorker

    render = episodes.render_poses

    def full_views(renderer, poses, semantic=False, depth=True):
        return render(renderer, poses, semantic=True, depth=True)

    monkeypatch.setattr(episodes, "render_poses", full_views)
    w = RolloutWorker(
        tiny, str(tiny_run / "cnn.pt"), str(tiny_run / "vqa.pt"), {}, colour_answer=True
    )
    w._perceptions["Modular-CNN"] = _Sure()
    return w


def _pairs(w, tiny, hid):
    from eqa.rollout.episodes import HouseJob

    ds = load_dataset(tiny, check_houses=False)
    job = HouseJob(
        hid, [q["id"] for q in ds["questions"][hid]], ["T10", "T30"], ["Modular-CNN", ROW]
    )
    eps = w.run_house(job)[0]
    base = {(e.question, e.spawn): e for e in eps if e.row == "Modular-CNN"}
    return [(base[e.question, e.spawn], e) for e in eps if e.row == ROW]


def test_an_answer_stop_row_walks_as_its_navigator_and_stops_once_its_answer_settles(
    tiny, worker, monkeypatch
):
    ds = load_dataset(tiny, check_houses=False)
    # A house with a colour question: the rule reads its colour off the object's pixels.
    hid = next(
        h
        for h in sorted(ds["splits"]["test"])
        if len(ds["questions"].get(h, [])) >= 2
        and {q["type"] for q in ds["questions"][h]} & set(COLOUR_TYPES)
    )
    monkeypatch.setattr(answer_stop, "CONFIDENCE", 2.0)  # never sure: the navigator alone
    never = _pairs(worker, tiny, hid)
    assert never
    for a, b in never:
        assert (a.actions, a.poses, a.stopped) == (b.actions, b.poses, b.stopped)
        assert np.array_equal(a.scores, b.scores)

    after = 4
    monkeypatch.setattr(answer_stop, "AFTER", after)
    monkeypatch.setattr(answer_stop, "CONFIDENCE", 0.0)
    monkeypatch.setattr(answer_stop, "STABLE", 0)  # any answer at the 4th pose stops it
    for a, b in _pairs(worker, tiny, hid):
        # The 4th pose follows 3 moves; the stop is the 4th action. Where the navigator ended
        # sooner it ended as the navigator did.
        n = min(after, len(a.actions))
        assert b.actions[: n - 1] == a.actions[: n - 1] and b.poses[:n] == a.poses[:n]
        assert len(b.actions) == n and b.stopped and b.actions[-1] == STOP

    monkeypatch.setattr(answer_stop, "STABLE", 3)  # now the same answer at 3 poses before too
    late = 0
    for a, b in _pairs(worker, tiny, hid):
        n = len(b.actions)
        assert b.actions[: n - 1] == a.actions[: n - 1]
        assert n >= min(after, len(a.actions))
        assert b.stopped or (not a.stopped and b.actions == a.actions)
        late += n > after
    assert late < len(never), "an answer that does not change stops it at its first chance"


def test_the_table_takes_the_row_only_when_asked_and_with_the_perception_network(tiny, tiny_run):
    with pytest.raises(FileNotFoundError, match=re.escape(f"the {ROW} row's perception network")):
        eval_nav(tiny, tiny_run, "test", rows=[ROW], workers=1)
    # Not among the rows a plain table runs.
    assert ROW not in eval_nav(tiny, tiny_run, "test", max_questions=1, workers=1)["rows"]
