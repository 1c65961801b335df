"""The modular navigator: its map, its perception network and its rows in the table."""

import math

import numpy as np
import pytest

from eqa.data.format import house_path, load_dataset
from eqa.evaluate.nav import eval_nav
from eqa.house.catalog import SEMANTIC_ID
from eqa.house.grid import OccupancyGrid
from eqa.house.mesh import house_mesh
from eqa.house.model import load_house
from eqa.rollout.modular import (
    CELL,
    ModularAgent,
    TruePerception,
    _between,
    _Map,
    category_ids,
    question_category,
    question_relation,
)
from eqa.sim.agent import N_HEADINGS
from eqa.sim.render import Renderer


def test_the_category_comes_from_the_questions_program():
    program = [
        {"op": "objects"},
        {"op": "filter_category", "inputs": [0], "args": ["sofa"]},
        {"op": "unique", "inputs": [1]},
        {"op": "query_color", "inputs": [2]},
    ]
    assert question_category(program) == "sofa"
    assert category_ids([program, [{"op": "rooms"}]]) == [SEMANTIC_ID["sofa"], -1]


def test_a_preposition_question_faces_between_its_object_and_the_one_beside_it():
    program = [
        {"op": "objects"},
        {"op": "filter_category", "inputs": [0], "args": ["exercise_bike"]},
        {"op": "unique", "inputs": [1]},
        {"op": "relate", "inputs": [2], "args": ["next to"]},
        {"op": "query_category", "inputs": [3]},
    ]
    assert question_relation(program) == "next to"
    assert question_relation([{"op": "objects"}, {"op": "query_color", "inputs": [0]}]) is None
    tgt = np.zeros((40, 40), bool)
    tgt[20:23, 10:13] = True  # the X, centre (21, 11)
    others = np.zeros((40, 40), np.float32)
    others[20:23, 16:19] = 1.0  # an object 0.6 m beside it, centre (21, 17)
    others[20:23, 35:38] = 5.0  # one 2.4 m away, past RELATE_RADIUS: not counted
    assert _between(21.0, 11.0, tgt, others) == pytest.approx((21.0, 14.0))
    assert _between(21.0, 11.0, tgt, np.zeros_like(others)) == (21.0, 11.0)


def test_the_map_puts_the_wall_ahead_where_the_depth_says_and_free_space_before_it(tiny):
    ds = load_dataset(tiny, check_houses=False)
    hid = sorted(ds["questions"])[0]
    house = load_house(house_path(tiny, ds, hid))
    grid = OccupancyGrid(house)
    # A free cell and a heading whose view's centre is a structure 1.5 to 3.5 m away.
    with Renderer(64) as r:
        r.load(house_mesh(house))
        for i, j in zip(*np.nonzero(grid.free), strict=True):
            x, y = grid.cell_to_world(int(i), int(j))
            for h in range(0, N_HEADINGS, 5):
                f = r.render(x, y, h * 2 * math.pi / N_HEADINGS)
                if 1.5 < f.depth[32, 32] < 3.5 and f.category[32, 30:35].max() == 0:
                    break
            else:
                continue
            break
    agent = ModularAgent(TruePerception())
    agent.start(np.zeros((1, 4), dtype=np.int64), categories=[SEMANTIC_ID["sofa"]])
    agent.observe(np.array([0]), [f], [[x, y, h]])
    m: _Map = agent.maps[0]
    yaw = h * 2 * math.pi / N_HEADINGS
    d = float(f.depth[32, 32])

    def state(dist):
        i, j = m.cell(x + dist * math.cos(yaw), y + dist * math.sin(yaw))
        return m.free[i, j], m.occupied[i, j]

    assert all(state(s)[0] > 0 and state(s)[1] == 0 for s in np.arange(0.3, d - 0.3, CELL))
    near_wall = [state(d + e)[1] for e in (-CELL, 0.0, CELL)]
    assert max(near_wall) > 0, "the wall the depth sees is not on the map"
    assert state(d + 1.0) == (0, 0), "nothing behind the wall is mapped"


def test_modular_rows_run_in_the_table_and_the_true_perception_one_finds_objects(
    tiny, tiny_run, tmp_path
):
    res = eval_nav(tiny, tiny_run, "test", rows=["Modular-True", "Forward-only"], workers=1)
    mod, fwd = res["rows"]["Modular-True"]["T10"], res["rows"]["Forward-only"]["T10"]
    # From 10 actions away, it sees the object, walks to it and stops in most episodes.
    assert mod["stop"] >= 0.6
    assert mod["visible"] > fwd["visible"]
    again = eval_nav(tiny, tiny_run, "test", rows=["Modular-True"], workers=2)
    # The same episodes, so the same cells; only the paired differences from Forward-only,
    # which this run left out, are missing.
    alone = again["rows"]["Modular-True"]
    assert all("paired" not in c for c in alone.values())
    assert alone == {
        sp: {k: v for k, v in c.items() if k != "paired"}
        for sp, c in res["rows"]["Modular-True"].items()
    }


def test_perception_trains_and_drives_the_modular_cnn_row(tiny, tiny_run, tmp_path):
    import shutil

    from typer.testing import CliRunner

    from eqa.cli.main import app

    run = tmp_path / "run"
    shutil.copytree(tiny_run, run)
    with pytest.raises(FileNotFoundError, match="eqa train perception"):
        eval_nav(tiny, run, "test", rows=["Modular-CNN"], workers=1)
    assert "Modular-CNN" not in eval_nav(tiny, run, "test", max_questions=1, workers=1)["rows"]
    r = CliRunner().invoke(
        app, ["train", "perception", "--data", str(tiny), "--run", str(run), "--preset", "tiny"]
    )
    assert r.exit_code == 0, r.output
    assert (run / "perception.pt").exists() and (run / "perception_predictions.png").exists()
    res = eval_nav(tiny, run, "test", rows=["Modular-CNN"], workers=1)
    cells = res["rows"]["Modular-CNN"]
    assert set(cells) == {"T10", "T30", "T50"} and all(c["episodes"] > 0 for c in cells.values())
    # With it the colour answerer runs too: the table says so, and its reader is cached.
    res = eval_nav(tiny, run, "test", rows=["Forward-only"], workers=2, colour_answerer=True)
    assert "colour" in res["answerers"] and any("colour questions" in n for n in res["notes"])
    assert list((tiny / "cache").glob("object_colours_*.npz"))


def test_cnn_perception_marks_the_target_only_where_the_network_is_confident():
    import torch

    from eqa.rollout.modular import FLOOR, CnnPerception
    from eqa.sim.render import Frame

    sofa, k = SEMANTIC_ID["sofa"], len(SEMANTIC_ID)

    class Fixed(torch.nn.Module):
        def forward(self, rgb):
            logits = torch.zeros(len(rgb), k, 2, 2)
            logits[:, sofa, 0, 0] = 10.0  # sure: a sofa
            logits[:, sofa, 0, 1] = 3.4  # the argmax, but with a probability of about 0.3
            logits[:, FLOOR, 1, :] = 10.0  # floor
            return {"seg": logits, "depth": torch.full((len(rgb), 2, 2), 2.0)}

    frame = Frame(np.zeros((4, 4, 3), np.uint8), None, None, None, None)
    depth, target, floor, labels, weak = CnnPerception(Fixed())([frame], [sofa])
    assert target[0].tolist() == [[True, False], [False, False]]
    assert floor[0].tolist() == [[False, False], [True, True]]
    assert labels[0].tolist() == [[sofa, sofa], [FLOOR, FLOOR]]  # the argmax, for the lure
    assert np.all(depth == 2.0)
    assert weak[0].tolist() == [[True, True], [False, False]]  # the fallback's best guess
    _, none, _, _, weak_none = CnnPerception(Fixed())([frame], [-1])  # a question naming no object
    assert not none.any() and not weak_none.any()
    # A category with a calibrated threshold below its pixels' probability gets them; the
    # others keep the default.
    _, low, _, _, _ = CnnPerception(Fixed(), thresholds={sofa: 0.25})([frame], [sofa])
    assert low[0].tolist() == [[True, True], [False, False]]
    _, other, _, _, _ = CnnPerception(Fixed(), thresholds={sofa + 1: 0.25})([frame], [sofa])
    assert other[0].tolist() == [[True, False], [False, False]]


def test_calibrated_thresholds_find_the_categories_the_network_is_unsure_of():
    from eqa.rollout.modular import CNN_CONFIDENCE, FIRST_OBJECT, calibrate_thresholds, shown

    vase, sofa, bed, lamp = range(FIRST_OBJECT, FIRST_OBJECT + 4)
    labels = np.zeros((40, 20, 20), np.int64)
    labels[:10, 0, :] = vase  # 5% of the frame: shown
    labels[10:20, :5, :] = sofa
    labels[20:22, :5, :] = bed  # shown in too few frames to calibrate on
    labels[30:, 0, :4] = sofa  # 1%: shown
    labels[25:30, 0, :3] = vase  # 0.75%: not shown
    labels[35:, 1, :] = lamp
    truth = shown(labels, FIRST_OBJECT + 4)
    assert truth[:10, vase].all() and truth[30:, sofa].all() and not truth[10:30, vase].any()
    scores = np.full((40, FIRST_OBJECT + 4), 0.02)
    scores[:10, vase] = 0.2  # ranks right, never reaches one half
    scores[truth[:, sofa], sofa] = 0.9
    scores[~truth[:, sofa], sofa] = 0.35
    scores[20:22, bed] = 0.12
    # 2 of the lamp's 5 frames at 0.45, 3 at 0.2, and 4 frames without it at 0.25: 0.4 finds
    # 2 with no false alarm (F1 4/7, F0.5 0.77), 0.2 finds all 5 with 4 (F1 5/7, F0.5 0.61).
    scores[35:37, lamp], scores[37:40, lamp], scores[:4, lamp] = 0.45, 0.2, 0.25
    thr = calibrate_thresholds(scores, truth)
    assert thr[vase] == 0.2  # every threshold up to 0.2 is perfect: the highest is kept
    assert thr[sofa] == 0.5  # above what it gives the frames that do not show it
    assert bed not in thr and not set(thr) & set(range(FIRST_OBJECT))
    assert thr[lamp] == 0.2 and calibrate_thresholds(scores, truth, beta=0.5)[lamp] == 0.4
    assert CNN_CONFIDENCE == 0.5


def test_perception_training_keeps_its_best_val_epoch_and_anneals_the_rate(
    tiny, tmp_path, monkeypatch
):
    import torch

    from eqa.models.checkpoint import load_checkpoint
    from eqa.train import cnn
    from eqa.train.common import make_config

    scores = iter([0.4, 0.1])  # val mIoU of epochs 1 and 2: the first is the one to keep
    real = cnn.evaluate_cnn
    monkeypatch.setattr(
        cnn, "evaluate_cnn", lambda model, val: {**real(model, val), "seg_miou": next(scores)}
    )
    frames = {"train_frames": 64, "val_frames": 16}
    cfg = make_config(cnn.CNNConfig, "tiny", "perception", epochs=2, **frames)
    assert cfg.keep_best and cfg.cosine
    metrics = cnn.train_cnn(cfg, tiny, tmp_path, kind="perception")
    assert metrics["epoch"] == 1 and metrics["seg_miou"] == 0.4
    shipped = load_checkpoint(tmp_path / "perception.pt")
    last = load_checkpoint(tmp_path / "perception_last.pt")
    assert shipped["metrics"]["epoch"] == 1 and last["epoch"] == 2
    differs = [not torch.equal(shipped["model"][k], v) for k, v in last["model"].items()]
    assert any(differs)  # the second epoch's weights were not shipped
    assert last["optimizer"]["param_groups"][0]["lr"] < cfg.lr / 2  # annealed (4 steps here)


def test_perception_fine_tunes_from_init_and_refuses_another_kind(tiny, tiny_run, tmp_path):
    import torch

    from eqa.models.checkpoint import CheckpointError, load_checkpoint
    from eqa.train import cnn
    from eqa.train.common import make_config

    def train(name: str, **overrides) -> dict:
        cfg = make_config(
            cnn.CNNConfig, "tiny", "perception", epochs=1, train_frames=32, val_frames=16,
            **overrides,
        )  # fmt: skip
        (tmp_path / name).mkdir()
        cnn.train_cnn(cfg, tiny, tmp_path / name, kind="perception")
        return load_checkpoint(tmp_path / name / "perception.pt")["model"]

    def weights(state: dict) -> dict:  # the learned tensors (not BatchNorm's running stats)
        return {k: v for k, v in state.items() if "running" not in k and "batches" not in k}

    first = train("first")
    init = str(tmp_path / "first" / "perception.pt")
    kept = train("kept", init=init, lr=0.0)  # a zero rate keeps what it starts from
    fresh = train("fresh", lr=0.0)
    assert all(torch.equal(v, weights(kept)[k]) for k, v in weights(first).items())
    assert not all(torch.equal(v, weights(fresh)[k]) for k, v in weights(first).items())
    moved = train("moved", init=init)
    assert not all(torch.equal(v, weights(moved)[k]) for k, v in weights(first).items())
    with pytest.raises(CheckpointError, match="a perception checkpoint is needed"):
        train("wrong", init=str(tiny_run / "cnn.pt"))
    # The command line passes --init and --lr through: a zero rate keeps the weights again.
    from typer.testing import CliRunner

    from eqa.cli.main import app

    cli = tmp_path / "cli"
    args = ["train", "perception", "--data", str(tiny), "--run", str(cli), "--preset", "tiny"]
    r = CliRunner().invoke(app, [*args, "--init", init, "--lr", "0"])
    assert r.exit_code == 0, r.output
    again = load_checkpoint(cli / "perception.pt")["model"]
    assert all(torch.equal(v, weights(again)[k]) for k, v in weights(first).items())


def test_context_lets_a_pixel_see_the_whole_frame_and_is_rebuilt_from_its_checkpoint(
    tiny, tmp_path
):
    import torch

    from eqa.models.checkpoint import load_checkpoint, load_perception
    from eqa.models.perception import PerceptionNet

    torch.manual_seed(0)
    frame = torch.rand(1, 3, 160, 160)
    floor = frame.clone()
    floor[..., 140:, :] = 0.2  # the bottom rows change: a bare wall up close or a room
    for context, reaches in ((False, False), (True, True)):
        net = PerceptionNet(5, context=context).eval()
        with torch.no_grad():
            top = [net(x)["depth"][0, :10] for x in (frame, floor)]
        assert (not torch.equal(*top)) == reaches  # the top rows see the bottom's change
    # `--context --depth-loss log_l1` train, and the checkpoint rebuilds the same network.
    from typer.testing import CliRunner

    from eqa.cli.main import app

    run = tmp_path / "ctx"
    args = ["train", "perception", "--data", str(tiny), "--run", str(run), "--preset", "tiny"]
    r = CliRunner().invoke(app, [*args, "--context", "--depth-loss", "log_l1"])
    assert r.exit_code == 0, r.output
    ck = load_checkpoint(run / "perception.pt")
    assert ck["config"]["context"] and ck["config"]["depth_loss"] == "log_l1"
    net = load_perception(run / "perception.pt")
    assert net.context is not None and net(frame[:, :, :80, :80])["depth"].shape == (1, 40, 40)
    r = CliRunner().invoke(app, [*args, "--depth-loss", "l2"])
    assert r.exit_code != 0 and "smooth_l1, log_l1" in r.output


def test_a_wider_bfloat16_network_trains_and_is_rebuilt_as_it_was_trained(tiny, tmp_path):
    import torch

    from eqa.models.checkpoint import load_perception
    from eqa.models.perception import PerceptionNet
    from eqa.train import cnn
    from eqa.train.common import make_config

    torch.manual_seed(0)
    exact = PerceptionNet(5, width=16, stages=(8, 16, 24, 32)).eval()
    fast = PerceptionNet(5, width=16, stages=(8, 16, 24, 32), bf16=True).eval()
    fast.load_state_dict(exact.state_dict())  # the same float32 weights, computed in bfloat16
    frame = torch.rand(2, 3, 80, 80)
    with torch.no_grad():
        a, b = exact(frame), fast(frame)
    for k in ("seg", "depth", "rgb"):
        assert b[k].dtype == torch.float32 and b[k].shape == a[k].shape
        assert not torch.equal(a[k], b[k])  # it does compute in bfloat16 ...
        assert torch.allclose(a[k], b[k], rtol=0.05, atol=0.05)  # ... to about 2-3 digits
    # `--stages --decoder-width --bf16` train, and the checkpoint rebuilds the same network.
    from typer.testing import CliRunner

    from eqa.cli.main import app

    run = tmp_path / "wide"
    args = ["train", "perception", "--data", str(tiny), "--run", str(run), "--preset", "tiny"]
    wide = ["--stages", "8,16,24,32", "--decoder-width", "16", "--bf16"]
    r = CliRunner().invoke(app, [*args, *wide])
    assert r.exit_code == 0, r.output
    net = load_perception(run / "perception.pt")
    assert net.bf16 and net.lateral[0].in_channels == 8 and net.seg.in_channels == 16
    with torch.no_grad():
        assert net(frame)["seg"].shape[-2:] == (40, 40)
    r = CliRunner().invoke(app, [*args, "--stages", "8,16,24"])
    assert r.exit_code != 0 and "four positive channel counts" in r.output
    # The paper's CNN has none of these options; the error says whose they are.
    wrong = make_config(cnn.CNNConfig, "tiny", "cnn", bf16=True)
    with pytest.raises(ValueError, match="bf16: options of the perception network only"):
        cnn.train_cnn(wrong, tiny, tmp_path / "cnn", kind="cnn")


def test_log_depth_loss_weighs_an_error_by_its_share_of_the_distance():
    import torch

    from eqa.train import cnn
    from eqa.train.common import make_config

    cfg = make_config(cnn.CNNConfig, "tiny", "perception", depth_loss="log_l1")
    plain = make_config(cnn.CNNConfig, "tiny", "perception")

    class Fixed(torch.nn.Module):  # predicts 1.5 m where the truth is 1 m, 15 m where 10 m
        def forward(self, rgb):
            return {
                "seg": torch.zeros(1, 2, 1, 2),
                "depth": torch.tensor([[[1.5, 15.0]]]),
                "rgb": torch.zeros(1, 3, 1, 2),
            }

    rgb, seg = torch.zeros(1, 3, 2, 4), torch.zeros(1, 1, 2, dtype=torch.long)
    # each case has one wrong pixel of two: 50% too far at 1 m, or at 10 m
    near_loss = cnn.losses(Fixed(), rgb, seg, torch.tensor([[[1.0, 15.0]]]), cfg)["depth"]
    far_loss = cnn.losses(Fixed(), rgb, seg, torch.tensor([[[1.5, 10.0]]]), cfg)["depth"]
    assert torch.isclose(near_loss, far_loss)
    assert near_loss.item() == pytest.approx(0.5 * torch.log(torch.tensor(1.5)).item())
    near_plain = cnn.losses(Fixed(), rgb, seg, torch.tensor([[[1.0, 15.0]]]), plain)["depth"]
    far_plain = cnn.losses(Fixed(), rgb, seg, torch.tensor([[[1.5, 10.0]]]), plain)["depth"]
    assert far_plain > 5 * near_plain  # in metres the far error is what counts


def _corridor() -> tuple[_Map, int, int]:
    """A map of an east-west corridor around the spawn, open at both ends, whose west end is
    one cell nearer; and the spawn's cell."""
    m = _Map(origin=(0.0, 0.0), heading=0)
    i0, j0 = m.cell(0.05, 0.05)
    js = np.arange(j0 - 14, j0 + 16)
    for di in range(-3, 4):
        m.add(m.free, np.full(len(js), i0 + di), js)
    for di in (-4, 4):
        m.add(m.occupied, np.full(len(js), i0 + di), js, 3.0)
    return m, int(i0), int(j0)


def _first_action(agent: ModularAgent, m: _Map) -> int:
    """Episode 0's decision on map ``m`` after one frame: at the spawn cell, facing north."""
    agent.maps[0] = m
    m.goal, m.seen = None, 1
    agent.pose[0] = (0.05, 0.05, N_HEADINGS // 4)
    return agent._decide(0)


def test_exploration_prefers_the_way_the_agent_faced_at_its_spawn(monkeypatch):
    from eqa.rollout import modular
    from eqa.sim.agent import TURN_LEFT, TURN_RIGHT

    # The agent spawned facing east (heading 0) and now faces north.
    m, _, _ = _corridor()
    agent = ModularAgent(TruePerception())
    agent.start(np.zeros((1, 4), dtype=np.int64), categories=[-1])

    assert _first_action(agent, m) == TURN_RIGHT  # the east end, ahead of the spawn's heading
    monkeypatch.setattr(modular, "HEADING_PRIOR", 0.0)
    assert _first_action(agent, m) == TURN_LEFT  # without the prior: the nearer, west end


def test_exploration_reaches_away_from_the_spawn_with_the_far_bonus(monkeypatch):
    from eqa.rollout import modular
    from eqa.sim.agent import TURN_LEFT, TURN_RIGHT

    # The corridor, the heading prior off, the agent at its spawn facing north: the west end is
    # one cell nearer, so the east end is also one cell farther from the spawn.
    monkeypatch.setattr(modular, "HEADING_PRIOR", 0.0)
    monkeypatch.setattr(modular, "FAR_WEIGHT", 0.0)
    m, _, _ = _corridor()
    agent = ModularAgent(TruePerception())
    agent.start(np.zeros((1, 4), dtype=np.int64), categories=[-1])

    assert _first_action(agent, m) == TURN_LEFT  # the nearer west end
    monkeypatch.setattr(modular, "FAR_WEIGHT", 2.0)
    assert _first_action(agent, m) == TURN_RIGHT  # 0.4 actions more to walk, 0.8 less for being far
    monkeypatch.setattr(modular, "FAR_WEIGHT", 0.5)
    assert _first_action(agent, m) == TURN_LEFT  # 0.2 less does not pay for the walk


def test_the_lure_maps_objects_that_share_a_room_and_draws_exploration_to_them(tiny, monkeypatch):
    from eqa.rollout import modular
    from eqa.rollout.modular import room_affinity
    from eqa.sim.agent import TURN_LEFT, TURN_RIGHT

    # Affinity: the share of rooms holding a c that also hold a t, from the houses' rooms.
    ds = load_dataset(tiny, check_houses=False)
    houses = [load_house(house_path(tiny, ds, h)) for h in ds["splits"]["train"]]
    aff = room_affinity(houses)
    rooms = [{SEMANTIC_ID[o.category] for o in h.objects if o.room == r.id} for h in houses
             for r in h.rooms]  # fmt: skip
    t, c = SEMANTIC_ID["sofa"], SEMANTIC_ID["coffee_table"]
    with_c = [r for r in rooms if c in r]
    assert with_c and aff[t, c] == pytest.approx(sum(t in r for r in with_c) / len(with_c))
    present = sorted(set().union(*rooms))
    assert np.allclose(aff[present, present], 1.0) and aff.min() >= 0 and aff.max() <= 1

    # A frame showing a c 2 m straight ahead maps its affinity there; a few pixels do not.
    monkeypatch.setattr(modular, "LURE", 20.0)
    weights = np.zeros(len(aff))
    weights[c] = 0.8
    right, _ = modular._rays(32, 32)
    depth = np.full((32, 32), 2.0)
    cats = np.full((32, 32), SEMANTIC_ID["wall"])
    few = cats.copy()
    cats[12:20, 14:18], few[15:17, 15:17] = c, c
    m = _Map(origin=(0.0, 0.0), heading=0)
    ModularAgent._lure(m, weights, depth, few, right, 0.0, 0.0, 0)
    assert m.lure is None or m.lure.max() == 0
    ModularAgent._lure(m, weights, depth, cats, right, 0.0, 0.0, 0)
    assert m.lure is not None and m.lure.max() == pytest.approx(0.8)
    i, j = np.nonzero(m.lure)
    x, _ = m.centre(i, j)
    assert np.all(np.abs(x - 2.0) < 0.3)

    # The corridor of the heading-prior test, the prior off: the nearer west end wins, unless
    # an object of the target's rooms was seen near the east end.
    monkeypatch.setattr(modular, "HEADING_PRIOR", 0.0)
    m, i0, j0 = _corridor()
    agent = ModularAgent(TruePerception(), affinity=aff)
    agent.start(np.zeros((1, 4), dtype=np.int64), categories=[t])

    assert _first_action(agent, m) == TURN_LEFT
    m.lure = np.zeros_like(m.free)
    m.lure[i0, j0 + 14] = 0.8
    assert _first_action(agent, m) == TURN_RIGHT
    monkeypatch.setattr(modular, "LURE", 0.0)
    assert _first_action(agent, m) == TURN_LEFT


def test_an_episode_that_finds_nothing_in_time_ends_at_its_best_guess(monkeypatch):
    from eqa.rollout import modular
    from eqa.sim.agent import STOP, TURN_LEFT, TURN_RIGHT

    # The corridor, the prior off: exploring turns to the nearer west end; a weak target (the
    # network unsure) lies 1-1.3 m east and is ignored until FALLBACK_AFTER frames are seen.
    monkeypatch.setattr(modular, "HEADING_PRIOR", 0.0)
    monkeypatch.setattr(modular, "FALLBACK_AFTER", 5)
    m, i0, j0 = _corridor()
    m.weak = np.zeros_like(m.free)
    m.weak[i0 - 1 : i0 + 2, j0 + 10 : j0 + 14] = 2.0
    agent = ModularAgent(TruePerception())
    agent.start(np.zeros((1, 4), dtype=np.int64), categories=[SEMANTIC_ID["vase"]])

    def action(seen: int, pose=(0.05, 0.05, N_HEADINGS // 4)) -> int:
        agent.maps[0], agent.pose[0] = m, pose
        m.goal, m.seen = None, seen
        return agent._decide(0)

    assert action(3) == TURN_LEFT  # still exploring
    assert action(6) == TURN_RIGHT  # late: off to the best guess
    x, y = m.centre(i0, j0 + 9)
    assert action(6, (float(x), float(y), 0)) == STOP  # there, facing it
    m.target[i0, j0 - 12 : j0 - 8] = 5.0  # a sure target beats the guess
    assert action(6) == TURN_LEFT
    monkeypatch.setattr(modular, "FALLBACK_AFTER", 0)
    m.target[:] = 0
    assert action(6) == TURN_LEFT


def test_a_search_budget_stops_an_episode_with_nothing_to_go_to(monkeypatch):
    from eqa.rollout import modular
    from eqa.sim.agent import STOP, TURN_LEFT

    # Off by default (measured: it costs T-50 answers); on, an episode that has mapped nothing
    # to go to stops once it has seen GIVE_UP_AFTER frames, and only in a room it wants when
    # GIVE_UP_ROOM asks for one. A target it can reach keeps it going.
    monkeypatch.setattr(modular, "HEADING_PRIOR", 0.0)
    m, i0, j0 = _corridor()
    agent = ModularAgent(TruePerception())
    agent.start(np.zeros((1, 4), dtype=np.int64), categories=[SEMANTIC_ID["vase"]])

    def action(seen: int) -> int:
        agent.maps[0], agent.pose[0] = m, (0.05, 0.05, N_HEADINGS // 4)
        m.goal, m.seen = None, seen
        return agent._decide(0)

    assert modular.GIVE_UP_AFTER == 0 and action(90) == TURN_LEFT
    monkeypatch.setattr(modular, "GIVE_UP_AFTER", 5)
    assert action(3) == TURN_LEFT  # still within the budget
    assert action(6) == STOP
    monkeypatch.setattr(modular, "GIVE_UP_ROOM", 0.5)
    monkeypatch.setattr(agent, "room_here", lambda i: 0.2)
    assert action(6) == TURN_LEFT  # not a room it wants: searches on
    monkeypatch.setattr(agent, "room_here", lambda i: float("nan"))
    assert action(6) == TURN_LEFT  # no floor mapped here
    monkeypatch.setattr(agent, "room_here", lambda i: 0.8)
    assert action(6) == STOP
    m.target[i0, j0 - 12 : j0 - 8] = 5.0  # a sure target: go to it
    assert action(6) == TURN_LEFT


def test_a_target_not_in_view_at_the_goal_is_dropped_as_false(monkeypatch):
    from eqa.rollout import modular
    from eqa.sim.agent import STOP

    # A sure target 0.3-0.5 m east of an agent that faces east: it is at the goal, facing it.
    monkeypatch.setattr(modular, "HEADING_PRIOR", 0.0)
    m, i0, j0 = _corridor()
    m.target[i0, j0 + 3 : j0 + 6] = 5.0
    agent = ModularAgent(TruePerception())
    agent.start(np.zeros((1, 4), dtype=np.int64), categories=[SEMANTIC_ID["vase"]])

    def action(now: int, seen: int = 10) -> int:
        agent.maps[0], agent.pose[0] = m, (0.05, 0.05, 0)
        m.goal, m.seen, m.now = None, seen, now
        return agent._decide(0)

    assert action(0) == STOP  # off by default: it stops on what it mapped
    monkeypatch.setattr(modular, "VERIFY_PIXELS", 12)
    assert action(20) == STOP and m.vetoes == 0  # the frame shows it: a true detection
    assert action(0, seen=90) == STOP and m.vetoes == 0  # too late to look elsewhere
    assert action(0) != STOP and m.vetoes == 1  # not in view: false, explore on
    assert m.veto[i0, j0 + 3 : j0 + 6].all() and not m.veto[i0, j0 - 10]
    assert action(20) != STOP  # its cells stay dropped, whatever the frames show later
    m.target[i0, j0 - 6 : j0 - 3] = 5.0  # another target, once one was found false: kept
    monkeypatch.setattr(modular, "VERIFY_TIMES", 1)
    agent.pose[0] = (0.05, 0.05, N_HEADINGS // 2)
    m.goal, m.seen, m.now = None, 10, 0
    assert agent._decide(0) == STOP  # no checks left


def test_at_the_goal_a_sweep_looks_for_a_target_not_in_view(monkeypatch):
    from eqa.rollout import modular
    from eqa.sim.agent import STOP, TURN_LEFT, TURN_RIGHT

    # At the goal, facing the target mapped 0.3-0.5 m east, with nothing of it in the frame.
    monkeypatch.setattr(modular, "HEADING_PRIOR", 0.0)
    monkeypatch.setattr(modular, "GOAL_SWEEP", True)
    m, i0, j0 = _corridor()
    m.target[i0, j0 + 3 : j0 + 6] = 5.0
    agent = ModularAgent(TruePerception())
    agent.start(np.zeros((1, 4), dtype=np.int64), categories=[SEMANTIC_ID["vase"]])

    def action(hd: int, view=None, seen: int = 10) -> int:
        agent.maps[0], agent.pose[0] = m, (0.05, 0.05, hd)
        m.goal, m.seen, m.view = None, seen, view
        return agent._decide(0)

    turn = 2 * math.pi / N_HEADINGS
    assert action(0, seen=70) == STOP and m.sweep == -1  # 31 actions left: no whole turn
    assert action(0, view=(0.4, 0.0)) == STOP  # in view, straight ahead
    assert action(0) == TURN_LEFT and m.sweep == 1  # not in view: look around
    assert action(1) == TURN_LEFT and m.sweep == 2
    assert action(2, view=(1.0, 2.4 * turn)) == STOP  # it shows up within half a turn
    m.sweep = -1
    assert action(0) == TURN_LEFT
    assert action(1, view=(1.0, 0.0)) == TURN_RIGHT  # seen a turn to the right
    assert action(0, view=(1.0, turn)) == STOP  # turning back left would swing: hold
    m.sweep, m.turned = -1, 0
    for k in range(N_HEADINGS):
        assert action(k % N_HEADINGS) == TURN_LEFT
    assert action(0) == STOP and m.sweep == N_HEADINGS  # a whole turn and nothing
    monkeypatch.setattr(modular, "GOAL_SWEEP", False)
    m.sweep = -1
    assert action(0) == STOP  # off: it stops facing the mapped centre


def test_the_targets_core_takes_the_largest_cells():
    from eqa.rollout.modular import _core

    t = np.array([[0, 1, 0], [5, 0, 2], [0, 0, 10]], np.float32)
    assert (_core(t, 0.5) == (t >= 10)).all()  # 10 of 18 is past half
    assert (_core(t, 0.6) == (t >= 5)).all()
    assert (_core(t, 1.0) == (t > 0)).all() and (_core(t, 0.0) == (t >= 10)).all()
    ties = np.array([[3, 3], [3, 3]], np.float32)  # ties at the cut: in row-major order
    assert (_core(ties, 0.5) == np.array([[True, True], [False, False]])).all()
    assert not _core(np.zeros((2, 2), np.float32), 0.5).any()


def _smear(half_width: int) -> tuple[_Map, ModularAgent, int, int]:
    """Open floor, the agent at its spawn facing north, a sofa's few target pixels mapped
    0.3-0.4 m ahead (2 * half_width + 1 cells wide); the map, the agent and the spawn's cell."""
    m = _Map(origin=(0.0, 0.0), heading=N_HEADINGS // 4)
    i0, j0 = (int(v) for v in m.cell(0.05, 0.05))
    for di in range(-5, 26):
        m.add(m.free, np.full(21, i0 + di), np.arange(j0 - 10, j0 + 11))
    cols = np.arange(j0 - half_width, j0 + half_width + 1)
    for di in (3, 4):
        m.add(m.target, np.full(len(cols), i0 + di), cols, 3.0)
    agent = ModularAgent(TruePerception())
    agent.start(np.zeros((1, 4), dtype=np.int64), categories=[SEMANTIC_ID["sofa"]])
    return m, agent, i0, j0


def test_with_core_share_the_goal_is_the_targets_core_not_a_short_smear(monkeypatch):
    from eqa.rollout import modular
    from eqa.sim.agent import FORWARD, STOP

    # Open floor; the agent at its spawn facing north. A predicted depth that fell short left a
    # smear of a few target pixels 0.3-0.4 m ahead; the object's near views put 200 pixels in
    # one cell 1.5 m ahead.
    m, agent, i0, j0 = _smear(half_width=1)
    m.add(m.target, np.array([i0 + 15]), np.array([j0]), 200.0)

    assert _first_action(agent, m) == STOP  # every target cell is a goal: the smear's ring
    monkeypatch.setattr(modular, "CORE_SHARE", 0.7)
    assert _first_action(agent, m) == FORWARD  # the core's ring is 1 m ahead
    monkeypatch.setattr(modular, "CORE_SHARE", 0.95)
    assert _first_action(agent, m) == STOP  # 95% of the mass needs a smear cell too


def test_with_approach_the_agent_walks_on_while_its_frame_shows_the_target_far(monkeypatch):
    from eqa.rollout import modular
    from eqa.sim.agent import FORWARD, STOP, TURN_LEFT

    # The agent stands in the ring of a short smear 0.3-0.4 m ahead (it would stop there).
    m, agent, i0, j0 = _smear(half_width=2)
    north = math.pi / 2
    m.view = (2.0, north)  # but its frame shows the sofa 2 m ahead
    assert _first_action(agent, m) == STOP  # off
    monkeypatch.setattr(modular, "APPROACH_DEPTH", 0.8)
    assert _first_action(agent, m) == FORWARD and m.approached == 1
    m.view = (2.0, north + math.radians(30))  # off to the left: turn to it first
    assert _first_action(agent, m) == TURN_LEFT
    m.view = (0.7, north)  # at hand: stop, facing it
    assert _first_action(agent, m) == STOP
    m.view, m.approached = (2.0, north), modular.APPROACH_STEPS  # out of steps
    assert _first_action(agent, m) == STOP
    m.approached = 1
    m.add(m.occupied, np.full(5, i0 + 4), np.arange(j0 - 2, j0 + 3), 10.0)  # a wall ahead
    assert _first_action(agent, m) == STOP


def test_the_sighting_is_the_targets_distance_and_bearing_in_the_frame():
    from eqa.rollout.modular import _rays

    agent = ModularAgent(TruePerception())
    h, w = 30, 40
    right, _ = _rays(h, w)
    depth = np.full((h, w), 3.0, np.float32)
    mask = np.zeros((h, w), bool)
    assert agent._sighting(depth, mask, right, 0) is None  # nothing in view
    mask[10:20, 30:34] = True  # right of centre, 2 m
    depth[mask] = 2.0
    dist, bearing = agent._sighting(depth, mask, right, N_HEADINGS // 4)
    r = right[0, 30:34]
    assert dist == pytest.approx(float(np.median(2.0 * np.sqrt(1 + r**2))))
    assert math.pi / 2 - math.radians(30) < bearing < math.pi / 2 - math.radians(10)


def test_floor_contact_puts_what_stands_on_the_floor_where_the_floor_ends(monkeypatch):
    from eqa.rollout import modular
    from eqa.rollout.modular import _contact, _rays

    # An 80 x 80 frame: the floor fills the rows from 70 down, a sofa stands in columns 35-44
    # just above it, a wall around it; the depth (a network's, too far) says 3.5 m everywhere.
    # The floor's far edge at row 70 is camera_height / tan(angle below the horizon) away.
    h = w = 80
    right, up = _rays(h, w)
    floor = np.zeros((h, w), bool)
    floor[70:] = True
    floor[75, 10] = False  # a stray pixel is no contact
    mask = np.zeros((h, w), bool)
    mask[50:70, 35:45] = True
    depth = np.full((h, w), 3.5, np.float32)
    edge = (1 - 2 * 70 / h) * math.tan(math.radians(30))  # the ray between rows 69 and 70
    at = 1.0 / -edge
    dist, low = _contact(floor, up[:, 0], right[0])
    assert dist[40] == pytest.approx(at * math.sqrt(1 + right[0, 40] ** 2))
    assert (low == 69).all()
    floor[:, 0] = True  # a column of floor up to the horizon and above: no contact
    assert not np.isfinite(_contact(floor, up[:, 0], right[0])[0][0])

    def mapped(on: bool) -> tuple[float, float]:
        """How far ahead (m) the wall's nearest and the sofa's mean cells lie, facing north."""
        monkeypatch.setattr(modular, "FLOOR_CONTACT", on)
        m = _Map(origin=(0.0, 0.0))
        ModularAgent._integrate(m, depth, mask, floor, right, up, 0.0, 0.0, N_HEADINGS // 4)
        ai = m.cell(0.0, 0.0)[0]
        wall = (np.nonzero(m.occupied)[0].min() - ai) * CELL
        ti, _ = np.nonzero(m.target)
        return float(wall), float(
            np.average(ti, weights=m.target[np.nonzero(m.target)]) - ai
        ) * CELL

    wall, sofa = mapped(False)
    assert wall > 3.0 and sofa > 3.0  # where the depth says
    wall, sofa = mapped(True)
    assert wall == pytest.approx(at, abs=0.2) and sofa == pytest.approx(at, abs=0.2)


def test_edge_jump_drops_the_pixels_a_blurred_door_jamb_floats_in_the_gap(monkeypatch):
    from eqa.rollout import modular
    from eqa.rollout.modular import _rays

    # Facing a wall 1.5 m off with a doorway onto a room whose far wall stands 3.5 m off; a
    # network's depth blurs each jamb into two columns at 2.5 m, in the doorway's gap.
    h = w = 80
    right, up = _rays(h, w)
    depth = np.full((h, w), 1.5, np.float32)
    depth[:, 30:50] = 3.5
    depth[:, [28, 29, 50, 51]] = 2.5
    none = np.zeros((h, w), bool)

    def obstacles_at(jump: float) -> np.ndarray:
        """The distances (m) of the mapped obstacle cells from the agent."""
        monkeypatch.setattr(modular, "EDGE_JUMP", jump)
        m = _Map(origin=(0.0, 0.0))
        ModularAgent._integrate(m, depth, none, none, right, up, 0.0, 0.0, N_HEADINGS // 4)
        ai, aj = m.cell(0.0, 0.0)
        oi, oj = np.nonzero(m.occupied)
        return np.hypot(oi - ai, oj - aj) * CELL

    def in_gap(d: np.ndarray) -> int:
        return int(((d > 2.1) & (d < 3.0)).sum())

    assert in_gap(obstacles_at(0.0)) > 0  # the jamb's blur closes part of the doorway
    kept = obstacles_at(0.15)
    assert in_gap(kept) == 0
    assert (np.abs(kept - 1.5) < 0.3).sum() > 0 and (np.abs(kept - 3.6) < 0.4).sum() > 0


def _room_with_three_doors() -> _Map:
    """A known room around the spawn, walled but for three gaps to the unknown: 4.2 m ahead
    (north), 2.1 m away 45 degrees to the left (north-west) and 1.6 m away 72 degrees to the
    right (east)."""
    m = _Map(origin=(0.0, 0.0), heading=0)
    i0, j0 = (int(v) for v in m.cell(0.05, 0.05))
    rows, cols = np.arange(i0 - 3, i0 + 43), np.arange(j0 - 15, j0 + 16)
    ii, jj = np.meshgrid(rows, cols, indexing="ij")
    m.add(m.free, ii.ravel(), jj.ravel())
    ring = [(i, j) for i in range(i0 - 4, i0 + 44) for j in (j0 - 16, j0 + 16)]
    ring += [(i, j) for j in range(j0 - 16, j0 + 17) for i in (i0 - 4, i0 + 43)]
    gaps = {(i0 + 43, j) for j in range(j0 - 3, j0 + 4)}  # north
    gaps |= {(i, j0 - 16) for i in range(i0 + 12, i0 + 19)}  # north-west
    gaps |= {(i, j0 + 16) for i in range(i0 + 2, i0 + 9)}  # east
    wall = np.array([c for c in ring if c not in gaps])
    m.add(m.occupied, wall[:, 0], wall[:, 1], 3.0)
    return m


def test_a_room_seen_only_from_afar_is_searched_with_the_look_range(monkeypatch):
    from eqa.rollout import modular
    from eqa.sim.agent import STOP, TURN_LEFT, TURN_RIGHT

    # A closed corridor, every cell of it mapped: nothing is left to explore, so the agent
    # stops. With LOOK_RANGE its cells count as searched only where it has seen them from that
    # near; the west end, seen only from afar, is where it goes on to look. LOOK_ROOM asks
    # that the floor there look like a room the question wants.
    monkeypatch.setattr(modular, "HEADING_PRIOR", 0.0)
    monkeypatch.setattr(modular, "LOOK_RANGE", 0.0)
    monkeypatch.setattr(modular, "LOOK_AFTER", 0)
    m, i0, j0 = _corridor()
    for dj in (-15, 16):
        m.add(m.occupied, np.arange(i0 - 4, i0 + 5), np.full(9, j0 + dj), 3.0)
    agent = ModularAgent(TruePerception())
    agent.start(np.zeros((1, 4), dtype=np.int64), categories=[SEMANTIC_ID["vase"]],
                wanted=np.array([[0.0, 1.0]]))  # fmt: skip
    assert _first_action(agent, m) == STOP  # nothing unknown
    monkeypatch.setattr(modular, "LOOK_RANGE", 2.0)
    m.looked = np.zeros_like(m.free, dtype=bool)
    m.looked[:, j0 - 8 :] = True  # the east end and the middle were seen from near
    assert _first_action(agent, m) == TURN_LEFT  # to the west end
    m.looked[:, j0 - 8 :] = False
    m.looked[:, : j0 + 8] = True
    assert _first_action(agent, m) == TURN_RIGHT  # now the east end
    monkeypatch.setattr(modular, "LOOK_AFTER", 1)
    assert _first_action(agent, m) == STOP  # not before LOOK_AFTER frames
    monkeypatch.setattr(modular, "LOOK_AFTER", 0)
    monkeypatch.setattr(modular, "LOOK_ROOM", 0.5)
    assert _first_action(agent, m) == STOP  # no floor mapped as a wanted room
    m.room, m.room_n = np.zeros_like(m.free), np.zeros_like(m.free)
    m.room_n[i0, j0 + 9 : j0 + 16] = 1.0
    m.room[i0, j0 + 9 : j0 + 16] = 0.3  # a room it hardly wants
    assert _first_action(agent, m) == STOP
    m.room[i0, j0 + 9 : j0 + 16] = 0.9
    assert _first_action(agent, m) == TURN_RIGHT
    monkeypatch.setattr(modular, "LOOK_RANGE", 0.0)
    assert _first_action(agent, m) == STOP  # off


def test_the_look_range_marks_what_the_camera_saw_near(monkeypatch):
    from eqa.rollout import modular

    monkeypatch.setattr(modular, "LOOK_RANGE", 2.0)
    h, w = 8, 5  # the middle column looks straight ahead (east)
    right, up = modular._rays(h, w)
    depth = np.full((h, w), 3.5)
    floor = np.zeros((h, w), bool)
    m = _Map(origin=(0.0, 0.0), heading=0)
    ModularAgent._integrate(m, depth, floor.copy(), floor, right, up, 0.05, 0.05, 0)
    i0, j0 = (int(v) for v in m.cell(0.05, 0.05))
    assert m.looked is not None and m.free[i0, j0 + 30] > 0  # free to about 3.4 m ...
    assert m.looked[i0, j0 + 15] and not m.looked[i0, j0 + 25]  # ... looked at to 2 m


def test_a_long_search_ignores_the_near_frontiers_and_keeps_its_heading(monkeypatch):
    from eqa.rollout import modular
    from eqa.sim.agent import FORWARD, TURN_LEFT

    # Facing north, the prior off. Exploring looks at what is near: the north-west gap (about
    # 8.5 actions' walk and 5 turns) before the one ahead (16.8 actions' walk; the east gap, 6.8
    # and 8, comes close). Once LONG_AFTER frames have found nothing, a long search counts each
    # turn twice and walks on north; it also ignores frontiers nearer than LONG_FRONTIER_MIN.
    monkeypatch.setattr(modular, "HEADING_PRIOR", 0.0)
    monkeypatch.setattr(modular, "LONG_AFTER", 10)
    m = _room_with_three_doors()
    agent = ModularAgent(TruePerception())
    agent.start(np.zeros((1, 4), dtype=np.int64), categories=[-1])

    def action(seen: int) -> int:
        agent.maps[0], agent.pose[0] = m, (0.05, 0.05, N_HEADINGS // 4)
        m.goal, m.seen = None, seen
        return agent._decide(0)

    assert action(10) == TURN_LEFT  # not yet a long search: the north-west gap
    assert action(11) == FORWARD  # the long search: straight on to the north gap
    monkeypatch.setattr(modular, "LONG_TURN_WEIGHT", 1.0)
    assert action(11) == TURN_LEFT  # turns at their cost: the north-west gap, 2.0-2.3 m away
    monkeypatch.setattr(modular, "LONG_FRONTIER_MIN", 2.5)
    assert action(11) == FORWARD  # ... unless frontiers that near are ignored
    monkeypatch.setattr(modular, "LONG_AFTER", 0)
    assert action(11) == TURN_LEFT  # off


def test_the_floors_colour_tells_the_room_type_and_the_question_names_the_room_it_wants(tiny):
    from eqa.house.catalog import ROOM_TYPES
    from eqa.rollout.rooms import colour_bins, fit_room_colours, room_prior, wanted_rooms

    ds = load_dataset(tiny, check_houses=False)
    houses = [load_house(house_path(tiny, ds, h)) for h in ds["splits"]["train"]]
    prior = room_prior(houses)
    sofa = SEMANTIC_ID["sofa"]
    where = [r.type for h in houses for o in h.objects if o.category == "sofa"
             for r in h.rooms if r.id == o.room]  # fmt: skip
    assert where and prior[sofa].sum() == pytest.approx(1.0)
    k = ROOM_TYPES.index(where[0])
    assert prior[sofa, k] == pytest.approx(where.count(where[0]) / len(where))

    # A question naming its room wants that room; one that does not, where its object stands.
    named = [{"op": "rooms"}, {"op": "filter_room_type", "args": ["garage"]},
             {"op": "objects_in"}, {"op": "filter_category", "args": ["sofa"]}]  # fmt: skip
    plain = [{"op": "objects"}, {"op": "filter_category", "args": ["sofa"]}]
    want = wanted_rooms([named, plain, [{"op": "rooms"}]], prior)
    assert want[0].tolist() == [float(t == "garage") for t in ROOM_TYPES]
    assert np.allclose(want[1], prior[sofa]) and not want[2].any()

    # The colour table, counted on train frames, names the room of the floor in val houses'
    # frames far better than the commonest type would.
    table = fit_room_colours(tiny, ds, n=200)
    assert table.shape == (16**3, len(ROOM_TYPES)) and np.allclose(table.sum(1), 1.0)
    hits = total = 0
    counts = np.zeros(len(ROOM_TYPES))
    with Renderer(64) as r:
        for hid in ds["splits"]["val"]:
            house = load_house(house_path(tiny, ds, hid))
            r.load(house_mesh(house))
            grid = OccupancyGrid(house)
            for i, j in np.argwhere(grid.free)[::97][:10]:
                x, y = grid.cell_to_world(int(i), int(j))
                for h in range(0, N_HEADINGS, 10):
                    f = r.render(x, y, h * 2 * math.pi / N_HEADINGS)
                    on = (f.category == SEMANTIC_ID["floor"]) & (f.room > 0)
                    truth = np.array([ROOM_TYPES.index(house.rooms[k - 1].type) for k in
                                      f.room[on]], dtype=int)  # fmt: skip
                    pred = table[colour_bins(f.rgb[on])].argmax(1)
                    hits, total = hits + int((pred == truth).sum()), total + len(truth)
                    counts += np.bincount(truth, minlength=len(ROOM_TYPES))
    assert total > 1000
    assert hits / total > 0.8 and hits / total > counts.max() / total + 0.3


def test_the_room_lure_maps_the_wanted_rooms_floor_and_draws_exploration_to_it(monkeypatch):
    from eqa.rollout import modular
    from eqa.rollout.rooms import floor_room_scores
    from eqa.sim.agent import TURN_LEFT, TURN_RIGHT

    # Floor pixels score by their colour's room types and the question's wish; walls score 0.
    table = np.zeros((16**3, 9), np.float32)
    table[:, 0] = 1.0  # every colour: a living room ...
    table[0, :2] = 0.0, 1.0  # ... but black, a kitchen
    rgb = np.full((4, 4, 3), 200, np.uint8)
    rgb[:2] = 0
    floor = np.ones((4, 4), bool)
    floor[:, 0] = False
    score = floor_room_scores(rgb, floor, table, np.eye(9)[1])  # wants a kitchen
    assert score[:2, 1:].min() == 1.0 and score[2:].max() == 0.0 and score[:, 0].max() == 0.0

    # A frame of floor 1-2 m ahead maps the mean score of the pixels landing in each cell.
    right, _ = modular._rays(8, 8)
    depth = np.full((8, 8), np.inf)
    depth[6:] = 1.5
    m = _Map(origin=(0.0, 0.0), heading=0)
    ModularAgent._room(m, np.full((8, 8), 0.5), depth, np.ones((8, 8), bool), right, 0, 0, 0)
    assert m.room is not None and m.room_n is not None
    mean = m.room / np.maximum(m.room_n, 1.0)
    i, j = np.nonzero(m.room_n)
    x, _ = m.centre(i, j)
    assert np.allclose(mean[i, j], 0.5) and np.all(np.abs(x - 1.5) < 0.5)

    # The corridor, the heading prior off: the nearer west end, unless the east end opens on
    # floor of the wanted room.
    monkeypatch.setattr(modular, "HEADING_PRIOR", 0.0)
    monkeypatch.setattr(modular, "ROOM_LURE", 10.0)
    m, i0, j0 = _corridor()
    agent = ModularAgent(TruePerception(), colours=table)
    agent.start(np.zeros((1, 4), dtype=np.int64), categories=[-1], wanted=np.eye(9)[1:2])
    assert _first_action(agent, m) == TURN_LEFT
    m.room, m.room_n = np.zeros_like(m.free), np.zeros_like(m.free)
    m.room[i0, j0 + 14], m.room_n[i0, j0 + 14] = 0.9, 1.0
    assert _first_action(agent, m) == TURN_RIGHT
    monkeypatch.setattr(modular, "ROOM_LURE", 0.0)
    assert _first_action(agent, m) == TURN_LEFT


def test_room_here_scores_the_floor_around_the_agent_against_the_best_its_question_allows():
    agent = ModularAgent(TruePerception(), colours=np.zeros((16**3, 9), np.float32))
    wanted = np.zeros((2, 9))
    wanted[0, :2] = 0.8, 0.2  # mostly a living room, else a kitchen
    agent.start(np.zeros((2, 4), dtype=np.int64), categories=[-1, -1], wanted=wanted)
    for k in range(2):
        agent.maps[k] = _Map(origin=(0.0, 0.0), heading=0)
        agent.pose[k] = (0.0, 0.0, 0)
    m = agent.maps[0]
    assert np.isnan(agent.room_here(0))  # no floor mapped yet
    m.room, m.room_n = np.zeros_like(m.free), np.zeros_like(m.free)
    i, j = (int(v) for v in m.cell(0.0, 0.95))  # floor within ROOM_RADIUS: a kitchen's, twice
    m.room[i, j], m.room_n[i, j] = 0.4, 2.0
    far, fj = (int(v) for v in m.cell(0.0, 1.25))  # beyond ROOM_RADIUS (1 m): not counted
    m.room[far, fj], m.room_n[far, fj] = 8.0, 10.0
    assert np.isclose(agent.room_here(0), 0.2 / 0.8)
    agent.pose[0] = (40.0, 0.0, 0)  # off the map (it spans 64 m around the spawn): no floor
    assert np.isnan(agent.room_here(0))
    m1 = agent.maps[1]  # the same floor, for a question about no object: it wants no room
    m1.room, m1.room_n = m.room.copy(), m.room_n.copy()
    assert np.isnan(agent.room_here(1))


def test_the_room_gate_and_boost_judge_a_target_by_the_floor_around_it(monkeypatch):
    from eqa.rollout import modular

    # Three target cells: by floor of a wanted room, by floor of another, and by no floor seen.
    room, n = np.zeros((40, 40), np.float32), np.zeros((40, 40), np.float32)
    room[5, 5], n[5, 5] = 0.9, 1.0
    room[20, 20], n[20, 20] = 0.0, 3.0
    monkeypatch.setattr(modular, "ROOM_GATE", 0.1)
    ok = modular._room_allows(room, n)
    assert ok[5, 8] and ok[35, 35] and not ok[20, 22]
    monkeypatch.setattr(modular, "ROOM_GATE", 0.95)
    assert not modular._room_allows(room, n)[5, 8]
    # The boost's cells are those by floor of a wanted room, never those by no floor at all.
    boost = modular._room_at_least(room, n, 0.5)
    assert boost[5, 8] and not boost[20, 22] and not boost[35, 35]
    # Each knob alone turns the floor's room map on; with none of them it stays off.
    for knob in ("ROOM_LURE", "ROOM_GATE", "ROOM_BOOST"):
        for k in ("ROOM_LURE", "ROOM_GATE", "ROOM_BOOST"):
            monkeypatch.setattr(modular, k, 0.5 if k == knob else 0.0)
        assert modular.rooms_on()
    monkeypatch.setattr(modular, "ROOM_BOOST", 0.0)
    assert not modular.rooms_on()


def test_the_colour_table_is_cached_with_the_dataset_and_refitted_when_its_recipe_changes(
    tiny, tmp_path, monkeypatch
):
    import shutil

    from eqa.rollout import rooms

    data = tmp_path / "data"
    shutil.copytree(tiny, data, ignore=shutil.ignore_patterns("cache"))
    ds = load_dataset(data, check_houses=False)
    monkeypatch.setattr(rooms, "FIT_FRAMES", 40)
    table = rooms.room_colours(data, ds)
    cached = data / "cache" / rooms.COLOURS_FILE
    assert cached.exists() and not list(cached.parent.glob("*.tmp*"))
    assert np.array_equal(rooms.room_colours(data, ds), table)  # read back, not refitted

    calls = []
    fit = rooms.fit_room_colours
    monkeypatch.setattr(rooms, "fit_room_colours", lambda *a: calls.append(a) or fit(*a))
    rooms.room_colours(data, ds)
    assert not calls
    monkeypatch.setattr(rooms, "FIT_FRAMES", 41)  # another recipe: fitted again
    assert rooms.room_colours(data, ds).shape == table.shape and len(calls) == 1


def test_with_best_view_the_agent_goes_back_to_its_best_frame_before_time_runs_out(monkeypatch):
    from eqa.params import AGENT
    from eqa.rollout import modular
    from eqa.sim.agent import STOP, TURN_LEFT, TURN_RIGHT

    # The corridor, the prior off: exploring turns to the nearer west end. The agent's best
    # frame was 1 m east, facing east; its frame now shows nothing.
    monkeypatch.setattr(modular, "HEADING_PRIOR", 0.0)
    m, i0, j0 = _corridor()
    agent = ModularAgent(TruePerception())
    agent.start(np.zeros((1, 4), dtype=np.int64), categories=[SEMANTIC_ID["vase"]])
    bx, by = (float(v) for v in m.centre(i0, j0 + 10))

    def action(left: int, pose=(0.05, 0.05, N_HEADINGS // 4), now: int = 0, heading=0) -> int:
        agent.maps[0], agent.pose[0] = m, pose
        m.goal, m.now, m.returning = None, now, False
        m.seen = AGENT.max_actions + 1 - left  # one frame observed before every action
        m.best = (40, bx, by, heading)
        return agent._decide(0)

    # Going back from the spawn facing north: a quarter turn (10 actions), 1 m (4), no turn at
    # the end, and a margin of 2: it must set off with 16 actions left.
    assert action(16) == TURN_LEFT  # off: it explores to the end
    monkeypatch.setattr(modular, "BEST_VIEW", 0.5)
    assert action(17) == TURN_LEFT  # time enough: exploring
    assert action(16) == TURN_RIGHT  # time to go back: turn east
    assert action(16, now=30) == TURN_LEFT  # this frame is nearly as good: no need
    assert action(3) == TURN_LEFT  # too late to get there: the planner's move
    assert action(16, (bx, by, 0)) == STOP  # back, facing as it did
    assert action(16, (bx - 0.2, by, 0)) == STOP  # within a step counts as back
    assert action(16, (bx, by, N_HEADINGS // 4)) == TURN_RIGHT  # back: turn to that heading
    # A best view that faced north costs a quarter turn more at the end: it sets off at 26.
    north = N_HEADINGS // 4
    assert action(27, heading=north) == TURN_LEFT
    assert action(26, heading=north) == TURN_RIGHT


def test_flip_average_answers_a_frame_and_its_mirror_alike():
    import pytest
    import torch

    from eqa.models.perception import FlipAverage, PerceptionNet

    torch.manual_seed(0)
    net = PerceptionNet(5).eval()
    both = FlipAverage(net)
    frame = torch.rand(2, 3, 80, 80)
    with torch.no_grad():
        a, b = both(frame), both(frame.flip(-1))
        plain, mirrored = net(frame), net(frame.flip(-1))
    for k in ("seg", "depth", "rgb"):
        assert a[k].shape == plain[k].shape
        assert torch.allclose(a[k], b[k].flip(-1), atol=1e-6)  # the mirror's outputs, mirrored
        assert torch.allclose(a[k], (plain[k] + mirrored[k].flip(-1)) / 2, atol=1e-6)
    assert not torch.allclose(a["seg"], plain["seg"], atol=1e-3)  # an average, not the frame's
    with pytest.raises(ValueError, match="multiple of"):
        both(torch.rand(1, 3, 80, 79))
