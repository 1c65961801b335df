"""The habitat-lab export: read back as habitat's EQA loader does; poses and actions round-trip."""

import gzip
import json
import math

import numpy as np
import pytest
import trimesh
from typer.testing import CliRunner

from eqa.cli.main import app
from eqa.data.export import (
    from_habitat_position,
    from_habitat_rotation,
    habitat_tokens,
    to_habitat_position,
    to_habitat_rotation,
)
from eqa.data.format import house_path, load_dataset
from eqa.house.model import load_house
from eqa.sim.agent import N_HEADINGS, Collider, Pose, step_pose

runner = CliRunner()
HABITAT = {1: 0, 2: 1, 3: 2, 0: 3}  # habitat's action -> ours

# The fields habitat-lab's MP3DEQA-v1 loader passes to its attrs classes (which refuse others):
EPISODE = {"episode_id", "scene_id", "start_position", "start_rotation", "info", "goals",
           "start_room", "shortest_paths", "question"}  # fmt: skip
QUESTION = {"question_text", "answer_text", "question_tokens", "answer_token", "question_type"}
GOAL = {"position", "radius", "object_id", "object_name", "object_category", "room_id",
        "room_name", "view_points"}  # fmt: skip
AGENT_STATE = {"position", "rotation"}
PATH_POINT = {"position", "rotation", "action"}


def load_like_habitat(path):
    """What Matterport3dDatasetV1.from_json does, without habitat: check every field and type."""
    with gzip.open(path, "rt") as f:
        d = json.loads(f.read())
    qwords, answers = d["question_vocab"]["word_list"], d["answer_vocab"]["word_list"]
    assert qwords[:4] == ["<pad>", "<unk>", "<s>", "</s>"] and answers[0] == "<unk>"
    for ep in d["episodes"]:
        assert set(ep) <= EPISODE and isinstance(ep["episode_id"], str)
        assert isinstance(ep["scene_id"], str) and len(ep["start_position"]) == 3
        assert len(ep["start_rotation"]) == 4
        assert set(ep["question"]) == QUESTION
        q = ep["question"]
        assert all(isinstance(t, int) and 0 <= t < len(qwords) for t in q["question_tokens"])
        assert answers[q["answer_token"]] == q["answer_text"]
        for g in ep["goals"]:
            assert set(g) <= GOAL and isinstance(g["object_id"], str) and len(g["position"]) == 3
            assert all(set(v) == AGENT_STATE for v in g["view_points"])
        for path in ep["shortest_paths"]:
            assert all(set(p) == PATH_POINT and p["action"] in (0, 1, 2, 3) for p in path)
    return d


def test_pose_conversions_round_trip():
    for x, y in ((0.0, 0.0), (3.25, -1.5), (12.0, 7.75)):
        assert from_habitat_position(to_habitat_position(x, y, 0.4)) == pytest.approx((x, y, 0.4))
    for k in range(N_HEADINGS):
        yaw = Pose(0, 0, k).yaw
        q = to_habitat_rotation(yaw)
        assert math.isclose(sum(c * c for c in q), 1.0)
        assert from_habitat_rotation(q) == pytest.approx(yaw, abs=1e-9)
        # Habitat's agent looks along its local -Z: rotated by q, that is our heading's direction.
        theta = 2 * math.atan2(q[1], q[3])
        look = np.array([-math.sin(theta), 0.0, -math.cos(theta)])
        ours = to_habitat_position(math.cos(yaw), math.sin(yaw))
        assert look == pytest.approx(ours, abs=1e-9)
    assert habitat_tokens("What color is the car?") == ["what", "color", "is", "the", "car"]


def test_habitat_export_reads_back_and_replays_the_expert(tiny, tmp_path):
    out = tmp_path / "habitat"
    r = runner.invoke(
        app, ["dataset", "export", str(tiny), "--format", "habitat", "--out", str(out)]
    )
    assert r.exit_code == 0, r.output
    ds = load_dataset(tiny)
    by_id = {q["id"]: q for qs in ds["questions"].values() for q in qs}
    total = 0
    for split in ("train", "val", "test"):
        d = load_like_habitat(out / "episodes" / f"{split}.json.gz")
        total += len(d["episodes"])
        qwords = d["question_vocab"]["word_list"]
        for ep in d["episodes"][:6]:
            q = by_id[ep["info"]["question_id"]]
            spawn = q["expert"]["spawns"][ep["info"]["spawn"]]
            assert ep["scene_id"] == f"eqa/{q['house']}/{q['house']}.glb"
            assert (out / "scene_datasets" / ep["scene_id"]).is_file()
            words = [qwords[t] for t in ep["question"]["question_tokens"]]
            assert " ".join(words) == q["question"].rstrip("?").strip()
            # Replay habitat's actions with our motion model from the exported start pose: it
            # ends at the question's best view, and every point matches the pose it records.
            house = load_house(house_path(tiny, ds, q["house"]))
            collider = Collider(house)
            x, y, _ = from_habitat_position(ep["start_position"])
            heading = round(
                from_habitat_rotation(ep["start_rotation"]) / (2 * math.pi) * N_HEADINGS
            )
            pose = Pose(x, y, heading % N_HEADINGS)
            assert [pose.x, pose.y, pose.heading] == pytest.approx(q["expert"]["poses"][spawn])
            for point in ep["shortest_paths"][0]:
                px, py, _ = from_habitat_position(point["position"])
                assert (px, py) == pytest.approx((pose.x, pose.y), abs=1e-6)
                pose, _ = step_pose(pose, HABITAT[point["action"]], collider)
            assert ep["shortest_paths"][0][-1]["action"] == 0  # stop
            assert [pose.x, pose.y, pose.heading] == pytest.approx(q["target"]["pose"], abs=1e-6)
            view = ep["goals"][0]["view_points"][0]
            vx, vy, _ = from_habitat_position(view["position"])
            assert (vx, vy) == pytest.approx(q["target"]["pose"][:2])
        by_spawn = {}
        for ep in d["episodes"]:
            g = ep["info"]["geodesic_distance"]
            assert math.isfinite(g) and g >= 0
            by_spawn.setdefault(ep["info"]["spawn"], []).append(g)
        if "T10" in by_spawn and "T50" in by_spawn:  # from farther spawns, farther to go
            assert np.mean(by_spawn["T50"]) > np.mean(by_spawn["T10"])
    assert total == sum(
        1 for q in by_id.values() for s in ("T10", "T30", "T50") if s in q["expert"]["spawns"]
    )
    # The scenes: the GLB's per-object nodes, and a semantic table naming every key.
    hid = ds["splits"]["test"][0]
    folder = out / "scene_datasets" / "eqa" / hid
    scene = trimesh.load(folder / f"{hid}.glb")
    house = load_house(house_path(tiny, ds, hid))
    assert {f"{o.category}_{o.id}" for o in house.objects} <= set(scene.geometry)
    lines = (folder / f"{hid}.semantic.txt").read_text().splitlines()
    assert lines[0] == "HM3D Semantic Annotations"
    o = house.objects[0]
    assert any(line.startswith(f"{o.id + 1},") and f'"{o.category}"' in line for line in lines)
    # Deterministic: a second export writes the same bytes.
    again = tmp_path / "again"
    assert runner.invoke(app, ["dataset", "export", str(tiny), "--format", "habitat",
                               "--out", str(again)]).exit_code == 0  # fmt: skip
    for f in ("episodes/test.json.gz", f"scene_datasets/eqa/{hid}/{hid}.semantic.glb"):
        assert (out / f).read_bytes() == (again / f).read_bytes()


def test_unknown_export_format_is_refused(tiny, tmp_path):
    r = runner.invoke(
        app, ["dataset", "export", str(tiny), "--format", "ai2thor", "--out", str(tmp_path)]
    )
    assert r.exit_code == 2 and "habitat" in r.output
