"""Looking before answering (``+Look`` rows): turn to the object, walk up to it, hold the view."""

import json
import math
import shutil

import numpy as np
import pytest
import torch

from eqa.params import AGENT
from eqa.rollout import look
from eqa.rollout.agents import Agent
from eqa.rollout.look import DWELL, LOOK_PIXELS, LookAgent
from eqa.rollout.modular import _rays, sighting
from eqa.sim.agent import FORWARD, N_HEADINGS, STOP, TURN_LEFT, TURN_RIGHT

SIZE = 40  # the fake perception's frame (pixels)


class Stops(Agent):
    """A navigator that stops at once (or after ``walk`` forward steps)."""

    def __init__(self, walk: int = 0, needs_features: bool = False):
        super().__init__()
        self.walk = walk
        self.needs_features = needs_features

    def start(self, tokens, first_prev=None):
        super().start(tokens, first_prev)
        self.t = np.zeros(self.n, dtype=int)

    def _act(self, idx, feats, forced):
        out = [FORWARD if self.t[i] < self.walk else STOP for i in idx]
        self.t[idx] += 1
        return out


class World:
    """One episode's heading and distance to an object at heading ``obj`` (None: no object)."""

    def __init__(self, obj: int | None, dist: float):
        self.h, self.obj, self.dist, self.bumps_at = 0, obj, dist, 0.0

    def apply(self, a: int) -> bool:
        """Take action ``a``; True where a forward move bumped (closer than bumps_at)."""
        if a == TURN_LEFT:
            self.h += 1
        elif a == TURN_RIGHT:
            self.h -= 1
        elif a == FORWARD:
            if self.dist - AGENT.forward_step < self.bumps_at:
                return True
            self.dist -= AGENT.forward_step
        return False


def perceive(worlds):
    """A perception of the worlds' frames: the object as a column band at its bearing."""

    def call(frames, categories):
        right, _ = _rays(SIZE, SIZE)
        depth = np.full((len(frames), SIZE, SIZE), 5.0, dtype=np.float32)
        mask = np.zeros((len(frames), SIZE, SIZE), dtype=bool)
        for k, w in enumerate(frames):
            if w.obj is None:
                continue
            bearing = (w.obj - w.h) * 2 * math.pi / N_HEADINGS
            cols = np.abs(-np.arctan(right[0]) - bearing) < math.radians(3)
            mask[k, 10:30, cols] = True
            depth[k, 10:30, cols] = w.dist
        return depth, mask, mask.copy(), None, None

    return call


def run(worlds, categories, max_actions=100, walk=0, then=None, reads=None, wanted=None):
    """Drive one LookAgent over ``worlds`` until every episode stops or runs out.

    ``reads``: a list that collects, per step, which live episodes read features (the
    navigator then needs them); ``wanted``: the rooms per question, for ``then``.
    """
    ag = LookAgent(Stops(walk, reads is not None), perceive(worlds), then)
    tokens = torch.zeros(len(worlds), 3, dtype=torch.long)
    ag.start(tokens, categories=categories, wanted=wanted)
    ag.viewer = lambda slots: ([worlds[s] for s in slots], [None] * len(slots))
    actions = [[] for _ in worlds]
    live = list(range(len(worlds)))
    while live:
        if reads is not None:
            reads.append(dict(zip(live, ag.reads_features(np.array(live)), strict=True)))
        acts = ag.step(np.array(live), torch.zeros(len(live), 8) if reads is not None else None)
        for i, a in zip(list(live), acts, strict=True):
            actions[i].append(int(a))
            if worlds[i].apply(int(a)):
                ag.bumped(i)
            if a == STOP or len(actions[i]) >= max_actions:
                live.remove(i)
    return actions


def test_the_sighting_is_the_mean_bearing_and_the_median_distance():
    right, _ = _rays(SIZE, SIZE)
    mask = np.zeros((SIZE, SIZE), dtype=bool)
    mask[:, :3] = True  # the left edge of the view
    depth = np.full((SIZE, SIZE), 2.0)
    bearing, dist = sighting(mask, depth, LOOK_PIXELS)
    assert bearing == pytest.approx(math.radians(AGENT.vfov_deg) / 2, abs=0.06)
    assert dist == pytest.approx(2.0 * math.sqrt(1 + right[0, 1] ** 2), rel=0.05)
    assert sighting(mask & (np.arange(SIZE) == 0)[None, :] & (np.arange(SIZE) < 5)[:, None],
                    depth, LOOK_PIXELS) is None  # fmt: skip


def test_it_turns_to_the_object_walks_up_to_it_and_holds_the_view():
    # The object 3 turns to the right, 3.1 m away: turn right 3 times, walk until it is within
    # APPROACH_DEPTH, hold the view, stop.
    w = World(obj=-3, dist=3.1)
    (acts,) = run([w], [7])
    walked = int(math.ceil((3.1 - look.APPROACH_DEPTH) / AGENT.forward_step))
    assert acts == [TURN_RIGHT] * 3 + [FORWARD] * walked + list(DWELL) + [STOP]
    assert w.h == -3 and w.dist <= look.APPROACH_DEPTH


def test_it_stops_walking_when_it_bumps_and_faces_an_object_on_its_left():
    w = World(obj=2, dist=4.0)
    w.bumps_at = 3.4  # two steps, then every move bumps
    (acts,) = run([w], [7])
    assert acts[:2] == [TURN_LEFT] * 2
    assert acts[2:] == [FORWARD] * (2 + look.APPROACH_BUMPS) + list(DWELL) + [STOP]


def test_nothing_in_sight_sweeps_one_full_turn_and_a_room_question_does_not_look():
    worlds = [World(obj=None, dist=3.0), World(obj=5, dist=0.5)]
    sweep, room = run(worlds, [7, -1])
    assert sweep == [TURN_LEFT] * N_HEADINGS + [STOP] and worlds[0].h == N_HEADINGS
    assert room == [STOP]  # no object category: the navigator's stop stands


def test_a_look_cut_off_by_the_action_limit_runs_out_and_the_navigator_acts_unchanged():
    worlds = [World(obj=None, dist=3.0)]
    (acts,) = run(worlds, [7], max_actions=12, walk=5)
    assert acts[:5] == [FORWARD] * 5  # the navigator's own actions, until it stops
    # No stop of the wrapper's at the limit: the sweep is still going, so it did not stop.
    assert len(acts) == 12 and set(acts[5:]) == {TURN_LEFT}


class Flicker(World):
    """An object whose mask's mean bearing jumps across the centre with every turn."""

    @property
    def obj(self):
        return self.h + (0.8 if self.h % 2 == 0 else -0.8)

    @obj.setter
    def obj(self, value):
        pass


def test_centring_that_would_undo_its_last_turn_holds_the_view(monkeypatch):
    # Left (the object 7 degrees left), then the object 7 degrees right: turning back would
    # only swing again, so it holds the view there and stops.
    (acts,) = run([Flicker(obj=0, dist=1.0)], [7])
    assert acts == [TURN_LEFT] + list(DWELL) + [STOP]
    monkeypatch.setattr(look, "REVERSAL_HOLDS", False)  # without it: left-right to the limit
    (acts,) = run([Flicker(obj=0, dist=1.0)], [7], max_actions=30)
    assert len(acts) == 30 and acts[1:11] == [TURN_RIGHT, TURN_LEFT] * 5 and STOP not in acts


def test_only_the_navigators_steps_read_features():
    # The runner renders and encodes a frame only for an episode whose navigator still acts.
    worlds = [World(obj=None, dist=3.0), World(obj=-2, dist=3.0), World(obj=5, dist=1.0)]
    reads: list[dict] = []
    acts = run(worlds, [7, 7, -1], walk=2, reads=reads)
    for i, a in enumerate(acts):
        mine = [r[i] for r in reads if i in r]
        assert len(mine) == len(a)
        assert mine == [True] * 3 + [False] * (len(a) - 3)  # 2 steps and the navigator's stop
    assert len(acts[2]) == 3  # a room question ends with the navigator


def test_features_are_computed_only_where_read():
    from eqa.rollout.episodes import _features

    class Cache:
        def __init__(self):
            self.asked: list = []

        def __call__(self, poses):
            self.asked += poses
            return torch.tensor([[float(p[0]), 1.0] for p in poses])

    runs = [type("R", (), {"poses": [[x, 0, 0]]})() for x in (1, 2, 3)]
    cache = Cache()
    f = _features(cache, runs, np.array([True, False, True]))
    assert cache.asked == [[1, 0, 0], [3, 0, 0]]
    assert f.tolist() == [[1.0, 1.0], [0.0, 0.0], [3.0, 1.0]]


class Searcher:
    """Stands in for the modular navigator: records what it is shown, walks twice, stops."""

    def start(self, tokens, first_prev=None, categories=None, relations=None, wanted=None):
        self.observed, self.bumps, self.acted = [], [], 0
        self.wanted = wanted

    def observe(self, idx, frames, poses):
        self.observed += [int(i) for i in idx]

    def bumped(self, i):
        self.bumps.append(i)

    def step(self, idx, feats):
        self.acted += 1
        return np.array([FORWARD if self.acted <= 2 else STOP for _ in idx])


def test_a_search_row_hands_a_fruitless_sweep_to_the_modular_navigator_and_holds_its_view():
    worlds = [World(obj=None, dist=3.0)]
    worlds[0].bumps_at = 10.0  # every forward move bumps
    then = Searcher()
    wanted = np.array([[0.0, 1.0]])  # the rooms the question wants: its room lure's
    (acts,) = run(worlds, [7], then=then, wanted=wanted)
    assert then.wanted is wanted
    # The sweep, then the searcher's two steps and its stop, held as a look's is.
    assert acts == [TURN_LEFT] * N_HEADINGS + [FORWARD] * 2 + list(DWELL) + [STOP]
    # It mapped every frame from the sweep on, and felt only its own bumps.
    assert len(then.observed) == N_HEADINGS + 3 and then.bumps == [0, 0]


def test_a_search_row_stays_after_a_fruitless_sweep_in_a_room_the_question_wants(monkeypatch):
    from eqa.rollout import look

    monkeypatch.setattr(look, "STAY_IN_ROOM", 0.5)
    # Per episode (slot), the floor around its stop as a share of the best: 0.5 and 0.9 stay
    # (in a wanted room), 0.2 and NaN (no floor seen) search.
    here = [0.2, 0.9, float("nan"), 0.5]
    worlds = [World(obj=None, dist=3.0) for _ in here]
    for w in worlds:
        w.bumps_at = 10.0
    then = Searcher()
    then.room_here = lambda i: here[i]
    acts = run(worlds, [7] * len(here), then=then)
    searched = [TURN_LEFT] * N_HEADINGS + [FORWARD] * 2 + list(DWELL) + [STOP]
    stayed = [TURN_LEFT] * N_HEADINGS + [STOP]  # where the sweep began, as a look row stops
    assert acts == [searched, stayed, searched, stayed]


def test_a_look_row_runs_in_the_table_and_starts_as_its_navigator(tiny, tiny_run, tmp_path):
    from typer.testing import CliRunner

    from eqa.cli.main import app
    from eqa.data.format import load_dataset
    from eqa.evaluate.nav import eval_nav
    from eqa.rollout.episodes import HouseJob, RolloutWorker

    # A missing checkpoint or perception network is refused by name, with the fix.
    with pytest.raises(FileNotFoundError, match="nav_lstm-q-ppo.pt"):
        eval_nav(tiny, tiny_run, "test", rows=["LSTM+Q-PPO+Look"], workers=1)
    runner = CliRunner()
    run = tmp_path / "run"
    shutil.copytree(tiny_run, run)
    for cmd in (["train", "nav", "--model", "lstm-q"], ["train", "perception"]):
        if cmd[1] == "perception":
            shutil.copy(run / "nav_lstm-q.pt", run / "nav_lstm-q-ppo.pt")
            with pytest.raises(FileNotFoundError, match="eqa train perception"):
                eval_nav(tiny, run, "test", rows=["LSTM+Q-PPO+Look"], workers=1)
            (run / "nav_lstm-q-ppo.pt").unlink()
        r = runner.invoke(app, [*cmd, "--data", str(tiny), "--run", str(run), "--preset", "tiny"])
        assert r.exit_code == 0, r.output
    ds = load_dataset(tiny)
    nav = str(run / "nav_lstm-q.pt")
    w = RolloutWorker(tiny, str(run / "cnn.pt"), str(run / "vqa.pt"),
                      {"LSTM+Q": nav, "LSTM+Q+Look": nav})  # fmt: skip
    rows = ["LSTM+Q", "LSTM+Q+Look", "Question-only+Look"]
    try:
        eps = []
        for hid in sorted(ds["splits"]["test"]):
            qs = [q["id"] for q in ds["questions"].get(hid, [])]
            eps += w.run_house(HouseJob(hid, qs, ["T10", "T30"], rows, record=True))[0]
        # Only baselines that start like any agent can be wrapped without a checkpoint.
        with pytest.raises(ValueError, match="Random\\+Look"):
            w.run_house(HouseJob(hid, qs, ["T10"], ["Random+Look"]))
        # A search row's modular navigator explores toward the question's rooms, as
        # Modular-CNN does: it gets the floor-colour table and each question's wanted rooms.
        job = HouseJob(hid, qs, ["T10"], ["Question-only+Search"])
        runs, _ = w._plan(job)
        assert runs
        then = w._start_agents(job, runs)["Question-only+Search"].then
        assert then is not None and then.colours is not None
        assert then.wanted is not None and len(then.wanted) == len(runs)
    finally:
        w.close()
    object_q = {q["id"] for qs in ds["questions"].values() for q in qs
                if q["target"].get("object") is not None}  # fmt: skip
    base = {(e.question, e.spawn): e for e in eps if e.row == "LSTM+Q"}
    for e in (e for e in eps if e.row == "LSTM+Q+Look"):
        b = base[(e.question, e.spawn)]
        # Features are encoded only while the navigator acts: the look reads its own frames.
        assert len(e.record["frames"]) == e.record["warmup"] + len(b.actions)
        if not b.stopped:  # it never stopped: nothing to look at, the same episode
            assert e.actions == b.actions
            continue
        # The navigator's actions up to its stop, then turns and steps, and a stop of its own.
        n = len(b.actions) - 1
        assert e.actions[:n] == b.actions[:n] and e.stopped
        assert set(e.actions[n:-1]) <= {FORWARD, TURN_LEFT, TURN_RIGHT}
    # Standing where it was spawned (the Question-only agent stops at once), it looks around
    # for the object of every object question, and stops by itself; a room question stops.
    stay = [e for e in eps if e.row == "Question-only+Look"]
    assert stay and all(e.stopped for e in stay)
    for e in stay:
        assert set(e.actions[:-1]) <= {FORWARD, TURN_LEFT, TURN_RIGHT}
        assert (len(e.actions) > 1) == (e.question in object_q)
    # The answerer for navigators' frames can learn from a look row's last frames.
    r = runner.invoke(app, ["train", "vqa-nav", "--data", str(tiny), "--run", str(run),
                            "--preset", "tiny", "--workers", "1", "--json",
                            "--navigators", "lstm-q+Look,Forward-only+Look"])  # fmt: skip
    assert r.exit_code == 0, r.output
    assert json.loads(r.stdout)["train_episodes"] > 0
