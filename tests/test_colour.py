"""The colour answerer: colour questions answered from the object's own pixels."""

import math
import shutil

import numpy as np
import pytest

from eqa.data.format import house_path, load_dataset
from eqa.house.catalog import SEMANTIC_ID
from eqa.house.mesh import house_mesh
from eqa.house.model import load_house
from eqa.models.cnn import OUTPUT_STRIDE
from eqa.rollout import colour
from eqa.rollout.modular import question_category
from eqa.sim.agent import N_HEADINGS
from eqa.sim.render import Renderer


def test_the_histogram_counts_the_masked_pixels_in_their_colour_bins():
    k = OUTPUT_STRIDE
    rgb = np.zeros((2, 8 * k, 8 * k, 3), np.uint8)
    rgb[0, :, :] = (255, 0, 0)
    rgb[1, :, :] = (0, 0, 255)
    mask = np.zeros((2, 8, 8), bool)
    mask[0, :2, :3] = True  # 6 red pixels
    mask[1, 5, 5] = True  # 1 blue one
    h = colour.histogram(rgb, mask)
    top = colour.LEVELS - 1
    assert h.sum() == 7 and h[top * colour.LEVELS**2] == 6 and h[top] == 1
    with pytest.raises(ValueError, match="does not match"):
        colour.histogram(rgb, mask[:, :4])


def _expert_views(data, ds, split):
    """(histogram of the target's true pixels in one of the last 5 expert frames, answer) per
    frame and colour question of ``split``."""
    out = []
    k = OUTPUT_STRIDE
    with Renderer(160) as r:
        for hid in sorted(ds["splits"][split]):
            qs = [q for q in ds["questions"].get(hid, []) if q["type"] in colour.COLOUR_TYPES]
            if not qs:
                continue
            r.load(house_mesh(load_house(house_path(data, ds, hid))))
            for q in qs:
                views = [
                    r.render(x, y, h * 2 * math.pi / N_HEADINGS, depth=False)
                    for x, y, h in q["expert"]["poses"][-5:]
                ]
                for v in views:
                    inst = v.instance[None, k // 2 :: k, k // 2 :: k]
                    hist = colour.histogram(v.rgb[None], inst == q["target"]["object"] + 1)
                    if hist.sum() >= colour.MIN_PIXELS:
                        out.append((hist, q["answer"]))
    return out


def test_the_colour_reader_names_the_colour_of_objects_in_houses_it_was_not_fit_on(
    tiny, tmp_path, monkeypatch
):
    data = tmp_path / "data"
    shutil.copytree(tiny, data, ignore=shutil.ignore_patterns("cache"))
    ds = load_dataset(data, check_houses=False)
    reader = colour.object_colours(data, ds, 160)
    cached = data / "cache" / colour.COLOURS_FILE.format(size=160)
    assert cached.exists() and not list(cached.parent.glob("*.tmp*"))
    views = _expert_views(data, ds, "test") + _expert_views(data, ds, "val")
    assert len(views) >= 10
    hists = np.stack([h for h, _ in views])
    named = [colour.NAMES[i] for i in reader.log_probs(hists).argmax(1)]
    right = np.mean([n == a for n, (_, a) in zip(named, views, strict=True)])
    assert right >= 0.8, right  # the objects' own pixels say their colour
    answers = ds["vocab"]["answers"]
    scores = reader.answer_scores(hists[0], answers, len(answers))
    colours = [answers[n] for n in colour.NAMES]
    others = np.setdiff1d(np.arange(len(answers)), colours)
    assert scores[colours].min() > scores[others].max()  # colours rank first
    assert np.isclose(np.logaddexp.reduce(scores[colours]), 0.0, atol=1e-4)

    calls = []
    fit = colour.fit_object_colours
    monkeypatch.setattr(colour, "fit_object_colours", lambda *a: calls.append(a) or fit(*a))
    again = colour.object_colours(data, ds, 160)  # read back, not refitted
    assert not calls and np.array_equal(again.weight, reader.weight)
    assert colour.cache_key(ds, 160) != colour.cache_key(ds, 128)  # a size of its own
    monkeypatch.setattr(colour, "FIT_STEPS", 50)  # another recipe: fitted again
    colour.object_colours(data, ds, 160)
    assert len(calls) == 1


class _Masks:
    """A stand-in perception whose weak target covers every pixel, or none."""

    def __init__(self, on: bool):
        self.on = on

    def __call__(self, frames, categories):
        k = OUTPUT_STRIDE
        h, w = frames[0].rgb.shape[0] // k, frames[0].rgb.shape[1] // k
        weak = np.full((len(frames), h, w), self.on)
        return None, None, None, None, weak


def test_the_worker_answers_colour_questions_from_the_masked_pixels_alone(tiny, tiny_run):
    from eqa.rollout.episodes import HouseJob, RolloutWorker

    ds = load_dataset(tiny, check_houses=False)
    hid = next(
        h
        for h in sorted(ds["splits"]["test"])
        if {q["type"] for q in ds["questions"].get(h, [])} & set(colour.COLOUR_TYPES)
    )
    rows = ["Forward-only", "Question-only", "ShortestPath+VQA"]
    job = HouseJob(hid, [q["id"] for q in ds["questions"][hid]], ["T10"], rows)
    args = (tiny, str(tiny_run / "cnn.pt"), str(tiny_run / "vqa.pt"), {})
    blind = str(tiny_run / "blind.pt")
    plain = RolloutWorker(*args, blind_ckpt=blind).run_house(job)[0]
    types = {q["id"]: q["type"] for q in ds["questions"][hid]}
    answers = ds["vocab"]["answers"]
    colours = [answers[n] for n in colour.NAMES]
    for on in (True, False):
        w = RolloutWorker(*args, blind_ckpt=blind, colour_answer=True)
        w._perceptions["Modular-CNN"] = _Masks(on)
        got = w.run_house(job)[0]
        changed = 0
        for a, b in zip(plain, got, strict=True):
            assert (a.question, a.row) == (b.question, b.row)
            asked = types[a.question] in colour.COLOUR_TYPES and a.row == "Forward-only"
            if asked and on:  # read off the frames: only colours are in the running
                changed += 1
                assert b.scores[colours].min() > np.delete(b.scores, colours).max()
            else:  # not a colour question, the expert's or the blind row, or no pixels
                assert np.array_equal(a.scores, b.scores)
        asked = sum(types[e.question] in colour.COLOUR_TYPES for e in plain if e.row == rows[0])
        assert changed == asked * on and asked > 0


class _TrueCategory:
    """A stand-in perception whose weak target is the semantic render's category."""

    def __call__(self, frames, categories):
        k = OUTPUT_STRIDE
        weak = np.stack(
            [
                f.category[k // 2 :: k, k // 2 :: k] == c
                for f, c in zip(frames, categories, strict=True)
            ]
        )
        return None, None, None, None, weak


@pytest.fixture
def truthful(tiny, tiny_run, monkeypatch):
    """A colour-answering worker whose perception masks the true category, and its renderer.

    The worker's frames carry their semantic render, which :class:`_TrueCategory` reads.
    """
    from eqa.rollout import episodes
    from eqa.rollout.episodes import RolloutWorker

    def semantic_views(renderer, poses, semantic=False, depth=True):
        return render(renderer, poses, semantic=True, depth=depth)

    render = episodes.render_poses
    monkeypatch.setattr(episodes, "render_poses", semantic_views)
    w = RolloutWorker(
        tiny, str(tiny_run / "cnn.pt"), str(tiny_run / "vqa.pt"), {}, colour_answer=True
    )
    w._perceptions["Modular-CNN"] = _TrueCategory()
    return w, semantic_views


def test_the_worker_reads_the_colour_of_the_question_s_object_in_its_answer_frames(tiny, truthful):
    from types import SimpleNamespace

    w, _ = truthful
    ds = load_dataset(tiny, check_houses=False)
    answers = ds["vocab"]["answers"]
    right = []
    for hid in sorted(ds["splits"]["test"]) + sorted(ds["splits"]["val"]):
        qs = [q for q in ds["questions"].get(hid, []) if q["type"] in colour.COLOUR_TYPES]
        if not qs:
            continue
        w.renderer.load(w.house(hid)[3])
        last = [q["expert"]["poses"][-5:] for q in qs]  # the expert's view of the object
        runs = [
            SimpleNamespace(q=q, row="Forward-only", poses=p) for q, p in zip(qs, last, strict=True)
        ]
        scores = np.zeros((len(qs), len(answers)), np.float32)
        w._read_colours(runs, last, scores)
        read = scores.any(1)
        for s, q, r in zip(scores, qs, read, strict=True):
            if r:
                right.append(int(s.argmax()) == answers[q["answer"]])
    assert len(right) >= 5 and np.mean(right) >= 0.7, right


def test_where_the_answer_frames_miss_the_object_the_worker_reads_its_way(tiny, truthful):
    from types import SimpleNamespace

    w, semantic_views = truthful
    truth = w._perceptions["Modular-CNN"]
    ds = load_dataset(tiny, check_houses=False)
    answers = ds["vocab"]["answers"]
    right, blind = [], []
    for hid in sorted(ds["splits"]["test"]) + sorted(ds["splits"]["val"]):
        w.renderer.load(w.house(hid)[3])
        for q in ds["questions"].get(hid, []):
            cat = SEMANTIC_ID.get(question_category(q["program"]))
            if q["type"] not in colour.COLOUR_TYPES or cat is None:
                continue
            start = [q["expert"]["poses"][0]] * 5  # answer frames at the spawn
            frames = semantic_views(w.renderer, start, depth=False)
            if truth(frames, [cat] * 5)[4].sum() >= colour.MIN_PIXELS:
                continue  # the spawn already shows the object
            for way, out in ((q["expert"]["poses"], right), (start, blind)):
                scores = np.zeros((1, len(answers)), np.float32)
                run = SimpleNamespace(q=q, row="Forward-only", poses=way)
                w._read_colours([run], [start], scores)
                if scores.any():
                    out.append(int(scores[0].argmax()) == answers[q["answer"]])
    # the expert's way ends on the object: read there, and mostly right; a way that never
    # left the spawn (its frames, fewer than the answer frames', show too few pixels) shows
    # nothing to read, so the VQA's answer stands
    assert len(right) >= 5 and np.mean(right) >= 0.7, right
    assert blind == []


def test_the_table_refuses_the_colour_answerer_without_a_perception_network(tiny, tiny_run):
    from eqa.evaluate.nav import eval_nav

    with pytest.raises(FileNotFoundError, match="--colour-answerer"):
        eval_nav(tiny, tiny_run, "test", rows=["Forward-only"], colour_answerer=True, workers=1)
