"""Dataset build, format and expert paths (on the tiny preset, built once per test session)."""

import json
import math
import shutil

import pytest
from typer.testing import CliRunner

from eqa.cli.main import app
from eqa.data.build import build_dataset
from eqa.data.config import load_config
from eqa.data.format import DatasetFormatError, house_path, load_dataset
from eqa.data.stats import blind_prior
from eqa.expert.planner import replay
from eqa.house.mesh import house_mesh
from eqa.house.model import load_house
from eqa.questions.engine import make_scene
from eqa.questions.operators import execute
from eqa.sim.agent import Collider, Pose
from eqa.sim.render import Renderer

runner = CliRunner()


def test_build_is_deterministic_and_resumable(tiny, tmp_path):
    again = tmp_path / "again"
    build_dataset(load_config("tiny", seed=0), again, workers=1)
    assert (again / "dataset.json").read_bytes() == (tiny / "dataset.json").read_bytes()
    # Resume: remove the final file and one expert cache; the rebuild gives the same bytes.
    (again / "dataset.json").unlink()
    next((again / "work" / "expert").glob("*.json")).unlink()
    build_dataset(load_config("tiny", seed=0), again, workers=1)
    assert (again / "dataset.json").read_bytes() == (tiny / "dataset.json").read_bytes()


def test_splits_are_disjoint_by_house_and_in_proportion(tiny):
    d = load_dataset(tiny)
    splits = d["splits"]
    assert [len(splits[s]) for s in ("train", "val", "test")] == [8, 2, 2]
    assert not set(splits["train"]) & set(splits["test"])
    for hid, qs in d["questions"].items():
        assert all(q["house"] == hid for q in qs)
    cfg = load_config("eqa-v1", houses=100)
    assert sum(cfg.splits) == 100 and cfg.splits[1] >= 1 and cfg.splits[2] >= 1


def test_programs_reexecute_and_expert_paths_replay_exactly(tiny):
    d = load_dataset(tiny)
    renderer = Renderer(64)
    n = 0
    for hid, qs in d["questions"].items():
        if not qs:
            continue
        house = load_house(house_path(tiny, d, hid))
        scene = make_scene(house)
        collider = Collider(house)
        renderer.load(house_mesh(house))
        for q in qs:
            assert str(execute(scene, q["program"])[-1]) == q["answer"]
            e = q["expert"]
            assert e["actions"][-1] == 3 and 3 not in e["actions"][:-1]  # stop once, at the end
            x, y, k = e["poses"][0]
            poses = replay(collider, Pose(x, y, k), e["actions"])
            assert [[p.x, p.y, p.heading] for p in poses] == e["poses"], q["id"]
            assert e["poses"][-1][:2] == pytest.approx(q["target"]["pose"][:2], abs=1e-9)
            for t in (10, 30, 50):
                if len(e["actions"]) >= t:
                    assert e["spawns"][f"T{t}"] == len(e["actions"]) - t
            if q["target"]["object"] is not None:
                x, y, k = e["poses"][-1]
                f = renderer.render(x, y, k * 2 * math.pi / 40, depth=False)
                share = (f.instance == q["target"]["object"] + 1).mean()
                assert share > 0.0, f"{q['id']}: target not in view at the end of its path"
            n += 1
    renderer.release()
    assert n >= 50


def test_loader_fails_clearly(tiny, tmp_path):
    bad = tmp_path / "bad"
    shutil.copytree(tiny, bad, ignore=shutil.ignore_patterns("work"))
    d = json.loads((bad / "dataset.json").read_text())
    # A house that changed under the dataset.
    hid = next(iter(d["house_sha256"]))
    hp = house_path(bad, d, hid)
    hp.write_text(hp.read_text().replace('"wall_height": 2.7', '"wall_height": 2.8'))
    with pytest.raises(DatasetFormatError, match="differs from the one the dataset was built on"):
        load_dataset(bad)
    (bad / "dataset.json").write_text('{"format": "eqa-dataset", "version": 9}')
    with pytest.raises(DatasetFormatError, match="version 9"):
        load_dataset(bad)
    (bad / "dataset.json").write_text("{ not json")
    with pytest.raises(DatasetFormatError, match="corrupt JSON"):
        load_dataset(bad)
    with pytest.raises(DatasetFormatError, match="no dataset here"):
        load_dataset(tmp_path / "nowhere")


def test_blind_prior_on_hand_made_questions():
    train = [
        {"question": "what color is the car?", "answer": "red", "type": "color"},
        {"question": "what color is the car?", "answer": "red", "type": "color"},
        {"question": "what color is the car?", "answer": "blue", "type": "color"},
        {"question": "what color is the bed?", "answer": "white", "type": "color"},
    ]
    test = [
        {"question": "what color is the car?", "answer": "red", "type": "color"},  # string prior
        {"question": "what color is the sofa?", "answer": "red", "type": "color"},  # type prior
        {"question": "what color is the car?", "answer": "blue", "type": "color"},
    ]
    acc, per_type = blind_prior(train, test)
    assert acc == pytest.approx(2 / 3) and per_type == {"color": pytest.approx(2 / 3)}


def test_cli_build_and_stats(tiny, tmp_path):
    r = runner.invoke(app, ["dataset", "stats", str(tiny), "--json"])
    assert r.exit_code == 0, r.output
    s = json.loads(r.stdout)
    for split in ("train", "val", "test"):
        assert {"houses", "unique_questions", "questions"} <= set(s["splits"][split])
    assert {"by_type", "answers", "objects", "rooms", "blind_prior_accuracy"} <= set(s)
    assert s["questions"] == sum(s["by_type"].values()) > 0
    assert 0.0 <= s["blind_prior_accuracy"] < 0.6
    r = runner.invoke(app, ["dataset", "build", "--preset", "nope", "--out", str(tmp_path)])
    assert r.exit_code == 2 and "'nope' is not one of tiny" in " ".join(r.output.split())
    r = runner.invoke(app, ["dataset", "stats", str(tmp_path / "none")])
    assert r.exit_code == 2 and "eqa dataset build" in r.output


def test_stats_report_the_margin_and_the_entropy_of_the_final_set(tiny):
    r = runner.invoke(app, ["dataset", "stats", str(tiny), "--json"])
    assert r.exit_code == 0, r.output
    s = json.loads(r.stdout)
    assert s["target_margin_m"] == load_config("tiny").target_margin
    assert s["kept_min_entropy"] >= 0.5
    assert "low answer entropy (final set)" in s["filters"]


def test_near_views_keep_their_random_heading_into_walls(tiny, tmp_path):
    """Near views are the random poses that skip the open-view search, so the network sees
    walls up close as an agent does; without them the poses are those of the old caches."""
    import numpy as np

    from eqa.data.cache import MIN_VIEW_DEPTH, build_frames, frame_poses

    ds = load_dataset(tiny)
    plain = frame_poses(tiny, ds, "train", 60, 3)
    near = frame_poses(tiny, ds, "train", 60, 3, near_views=0.5)
    assert [p[:4] for p in near] == [p[:4] for p in plain]  # the same draws, only kept headings
    assert not any(p[4] for p in plain)
    assert sum(p[4] for p in near) == pytest.approx(30, abs=len(ds["splits"]["train"]))
    with pytest.raises(ValueError, match="near_views"):
        frame_poses(tiny, ds, "train", 10, 0, near_views=-0.1)
    with pytest.raises(ValueError, match="at most 1"):
        frame_poses(tiny, ds, "train", 10, 0, object_views=0.6, near_views=0.6)
    # Rendered: only near views look into a wall (median depth under the open-view limit).
    a = build_frames(tiny, ds, "train", 60, 32, 3, tmp_path / "open")
    b = build_frames(tiny, ds, "train", 60, 32, 3, tmp_path / "near", near_views=1.0)

    def closed(arrays) -> float:  # the share of frames looking into a wall
        return float(np.mean(np.median(arrays["depth"].reshape(60, -1), 1) < MIN_VIEW_DEPTH))

    assert closed(b) > closed(a) + 0.1, (closed(a), closed(b))
    key = json.loads((tmp_path / "near" / "meta.json").read_text())["key"]
    assert key["near_views"] == 1.0


def test_object_views_look_at_the_house_objects_from_their_room(tiny, tmp_path):
    """The perception network's object views: free poses in an object's room that see objects
    up close far more often than random poses do; their share is part of the cache's key."""
    import numpy as np

    from eqa.data.cache import build_frames, frame_poses
    from eqa.house.catalog import STRUCTURE
    from eqa.house.grid import OccupancyGrid
    from eqa.sim.agent import N_HEADINGS

    ds = load_dataset(tiny)
    poses = frame_poses(tiny, ds, "train", 60, 3, object_views=0.5)
    assert len(poses) == 60
    assert sum(p[4] for p in poses) == pytest.approx(30, abs=len(ds["splits"]["train"]))
    assert poses == frame_poses(tiny, ds, "train", 60, 3, object_views=0.5)  # deterministic

    def shows_object(share: float) -> float:
        seen, current = [], None
        with Renderer(96) as r:
            for hid, x, y, heading, at_object in frame_poses(tiny, ds, "train", 40, 1, share):
                if hid != current:
                    house = load_house(house_path(tiny, ds, hid))
                    grid, current = OccupancyGrid(house), hid
                    r.load(house_mesh(house))
                j, i = grid.world_to_cell(x, y)
                assert grid.free[i, j] and at_object == (share == 1.0)
                f = r.render(x, y, heading * 2 * math.pi / N_HEADINGS)
                counts = np.bincount(f.category.ravel()) / f.category.size
                seen.append(bool((counts[len(STRUCTURE) + 1 :] >= 0.01).any()))
        return float(np.mean(seen))

    looking, random = shows_object(1.0), shows_object(0.0)
    assert looking >= 0.8 and looking > random + 0.2, (looking, random)
    with pytest.raises(ValueError, match="object_views"):
        frame_poses(tiny, ds, "train", 10, 0, object_views=1.5)
    # A cache built with another share is rebuilt, not reused.
    build_frames(tiny, ds, "train", 8, 32, 0, tmp_path / "f", object_views=0.0)
    meta = json.loads((tmp_path / "f" / "meta.json").read_text())
    build_frames(tiny, ds, "train", 8, 32, 0, tmp_path / "f", object_views=0.5)
    assert json.loads((tmp_path / "f" / "meta.json").read_text())["key"] != meta["key"]
