"""Smoke runs of the commands no other test drives: demo, sim snapshot, dataset show, bench."""

import json

import imageio.v3 as iio
import numpy as np
from PIL import Image
from typer.testing import CliRunner

from eqa.cli.main import app
from eqa.data.format import house_path, load_dataset
from eqa.house.generate import generate_house
from eqa.house.grid import OccupancyGrid
from eqa.house.model import load_house, save_house
from eqa.models.checkpoint import SHIPPED

runner = CliRunner()


def test_demo_writes_every_artefact_and_answers(tmp_path):
    out = tmp_path / "demo"
    r = runner.invoke(app, ["demo", "--out", str(out)])
    assert r.exit_code == 0, r.output
    for name in ("view.png", "walk.gif", "walk_map.png", "houses"):
        assert (out / name).exists(), name
    assert len(list(out.glob("s0_*_map.png"))) == 4 and len(list(out.glob("*.glb"))) == 4
    assert (out / "data" / "dataset.json").exists()
    if (SHIPPED / "vqa.pt").exists():
        assert "VQA" in r.output and "% correct" in r.output
    if (SHIPPED / "nav_pacman.pt").exists():
        gifs = sorted(out.glob("episode_*.gif"))
        assert gifs and "animations (PACMAN" in r.output
        n = Image.open(gifs[0]).n_frames
        assert n >= 2
        # The same animation as H.264 MP4 (the GIF merges repeated frames; the MP4 keeps them).
        video = iio.imread(gifs[0].with_suffix(".mp4"), extension=".mp4")
        assert video.shape[0] >= n and video.shape[-1] == 3
    walk = iio.imread(out / "walk.mp4", extension=".mp4")
    assert walk.shape[0] == 61 and walk.shape[1:3] == (224, 224)  # the start and 60 actions
    assert not list(out.rglob("*.tmp*")), "no temporary file is left behind"


def test_sim_snapshot_renders_the_three_sensors(tmp_path):
    house = generate_house(3, 0)
    path = tmp_path / "h.json"
    save_house(house, path)
    grid = OccupancyGrid(house)
    i, j = np.argwhere(grid.free)[len(np.argwhere(grid.free)) // 2]
    x, y = grid.cell_to_world(int(i), int(j))
    png = tmp_path / "view.png"
    r = runner.invoke(app, ["sim", "snapshot", str(path), "--x", str(x), "--y", str(y),
                            "--yaw", "45", "--size", "64", "--out", str(png)])  # fmt: skip
    assert r.exit_code == 0, r.output
    img = np.asarray(Image.open(png).convert("RGB"))
    assert img.shape[1] > 2 * img.shape[0] and img.std() > 5  # three panels side by side
    x0, y0, x1, y1 = house.bounds
    r = runner.invoke(app, ["sim", "snapshot", str(path), "--x", str(x1 + 5), "--y", str(y0),
                            "--out", str(tmp_path / "no.png")])  # fmt: skip
    assert r.exit_code == 2 and "outside house" in r.output
    assert not (tmp_path / "no.png").exists()


def test_dataset_show_draws_chosen_questions(tiny, tmp_path):
    d = load_dataset(tiny)
    qid = next(q["id"] for h in d["splits"]["val"] for q in d["questions"].get(h, []))
    png = tmp_path / "q.png"
    r = runner.invoke(app, ["dataset", "show", str(tiny), "--split", "val", "--id", qid,
                            "--out", str(png)])  # fmt: skip
    assert r.exit_code == 0, r.output
    assert qid in r.output and png.read_bytes()[:4] == b"\x89PNG"
    r = runner.invoke(app, ["dataset", "show", str(tiny), "--split", "nope"])
    assert r.exit_code == 2 and "'nope' is not one of train, val" in " ".join(r.output.split())


def test_bench_houses_reports_json():
    r = runner.invoke(app, ["bench", "houses", "--n", "3", "--workers", "1", "--json"])
    assert r.exit_code == 0, r.output
    s = json.loads(r.stdout)
    assert s["houses"] == 3 and s["houses_per_second"] > 0 and "cpu" in s["machine"]


def test_bench_rl_reports_steps_per_second(tiny):
    r = runner.invoke(app, ["bench", "rl", "--data", str(tiny), "--iterations", "1",
                            "--workers", "1", "--preset", "tiny", "--json"])  # fmt: skip
    assert r.exit_code == 0, r.output
    s = json.loads(r.stdout)
    assert s["preset"] == "tiny" and s["iterations"] == 1
    assert s["steps"] > 0 and s["steps_per_second"] > 0
    assert 0 < s["rollout_share"] <= 1 and s["one_core"]["cnn_ms_per_frame"] > 0


def test_episode_animation_has_a_frame_per_pose(tiny, tmp_path):
    from eqa.evaluate.animate import episode_animation
    from eqa.rollout.episodes import Episode

    d = load_dataset(tiny)
    q = next(q for qs in d["questions"].values() for q in qs if q["target"]["object"] is not None)
    house = load_house(house_path(tiny, d, q["house"]))
    poses = q["expert"]["poses"][-6:]
    scores = np.zeros(len(d["vocab"]["answers"]))
    answer = d["vocab"]["answers"][q["answer"]]
    scores[answer] = 3.0
    e = Episode(question=q["id"], spawn="T5", row="ShortestPath+VQA", poses=poses,
                actions=q["expert"]["actions"][-5:], stopped=True, distances=[0.0] * len(poses),
                rooms=[q["target"]["room"]] * len(poses), target_room=q["target"]["room"],
                scores=scores, answer=answer)  # fmt: skip
    names = sorted(d["vocab"]["answers"], key=d["vocab"]["answers"].get)
    xy = tuple(house.objects[q["target"]["object"]].position[:2])
    gif = tmp_path / "e.gif"
    n = episode_animation(house, e, q["question"], names, xy, gif, size=64)
    assert n == len(poses) + 10  # one frame per pose, then the answer held
    # GIF writers merge identical frames: one per pose, the last shown longer.
    assert Image.open(gif).n_frames == len(poses)
