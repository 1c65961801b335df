"""Hostile inputs: nothing lost, nothing foreign run, nothing silently wrong, one clear line.

The first tests reproduce the numbered defects of the hardening issue (each failed on the code
before it); then the refused inputs, parametrised over the loaders, and a fuzz test per loader.
"""

import copy
import io
import json
import math
import os
import shutil
import signal
import sqlite3

import numpy as np
import pytest
import torch
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from typer.testing import CliRunner

from eqa.cli.main import app
from eqa.data.demos import DemosFormatError, parse_demo_rows
from eqa.data.format import DatasetFormatError, load_dataset, validate_dataset
from eqa.env import EmbodiedQAEnv
from eqa.evaluate.nav import human_replays
from eqa.fileio import FolderInUse, atomic_path, atomic_write_text, folder_lock
from eqa.house.generate import generate_house
from eqa.house.grid import OccupancyGrid
from eqa.house.mesh import house_mesh
from eqa.house.model import HouseFormatError, house_from_dict, load_house, save_house
from eqa.models.checkpoint import SHIPPED, CheckpointError, load_checkpoint
from eqa.sim.render import Renderer

runner = CliRunner()


def flat(output: str) -> str:
    """CLI output as one line: rich wraps error boxes to the terminal's width."""
    return " ".join(output.replace("│", " ").replace("╭", " ").replace("╰", " ").split())


def _no_temp_files(folder) -> bool:
    return not [p for p in folder.rglob("*") if ".tmp" in p.name]


# -- 1. lost work -------------------------------------------------------------------------------


def test_a_bad_cnn_never_replaces_the_run_s_trained_one(tiny, tiny_run, tmp_path):
    run = tmp_path / "run"
    shutil.copytree(tiny_run, run)
    before = (run / "cnn.pt").read_bytes()
    bad = tmp_path / "bad.pt"
    bad.write_bytes(b"not a checkpoint at all")
    args = ["train", "vqa", "--data", str(tiny), "--run", str(run), "--preset", "tiny"]
    r = runner.invoke(app, [*args, "--cnn", str(bad)])
    assert r.exit_code == 2 and "bad.pt" in r.output and "Traceback" not in r.output
    assert (run / "cnn.pt").read_bytes() == before
    # A valid CNN of another run is refused too: this run's models were trained on its own.
    other = tmp_path / "other.pt"
    ck = load_checkpoint(run / "cnn.pt")
    ck["model"] = {k: v + 1 for k, v in ck["model"].items()}
    torch.save(ck, other)
    r = runner.invoke(app, [*args, "--cnn", str(other)])
    assert r.exit_code == 2 and "already holds another CNN" in r.output
    assert (run / "cnn.pt").read_bytes() == before
    assert _no_temp_files(run)


def test_a_failed_write_leaves_the_old_file_and_no_temporary(tmp_path):
    target = tmp_path / "table.json"
    target.write_text("old")
    with pytest.raises(RuntimeError), atomic_path(target) as tmp:
        tmp.write_text("half")
        raise RuntimeError("disk full")
    assert target.read_text() == "old" and sorted(tmp_path.iterdir()) == [target]


def test_files_are_written_with_the_user_s_umask(tmp_path):
    old = os.umask(0o022)
    try:
        atomic_write_text(tmp_path / "a.json", "{}")
    finally:
        os.umask(old)
    assert (tmp_path / "a.json").stat().st_mode & 0o777 == 0o644


# -- 2. a dataset that validates but is wrong ----------------------------------------------------


def test_an_edited_house_is_regenerated_and_a_dropped_digest_is_refused(tiny, tmp_path):
    data = tmp_path / "data"
    shutil.copytree(tiny, data)
    d = load_dataset(data)
    hid = sorted(d["house_sha256"])[0]
    path = data / "houses" / f"{hid}.json"
    original = path.read_bytes()
    path.write_text(path.read_text().replace('"wall_height": 2.7', '"wall_height": 2.9'))
    r = runner.invoke(app, ["dataset", "build", "--preset", "tiny", "--out", str(data)])
    assert r.exit_code == 0, r.output
    assert "regenerated from the seed" in r.output
    assert path.read_bytes() == original  # the seed's house, not the edit
    assert load_dataset(data)["house_sha256"] == d["house_sha256"]
    # A house whose digest was dropped from the table would never be checked: refused.
    raw = json.loads((data / "dataset.json").read_text())
    del raw["house_sha256"][hid]
    with pytest.raises(DatasetFormatError, match=f"{hid}', which has no entry in house_sha256"):
        validate_dataset(raw, "dataset.json")


# -- 3. foreign code ----------------------------------------------------------------------------


class _Payload:
    def __init__(self, marker):
        self.marker = marker

    def __reduce__(self):
        return (open, (str(self.marker), "w"))


def test_a_crafted_checkpoint_is_refused_not_run(tiny, tiny_run, tmp_path):
    run = tmp_path / "run"
    shutil.copytree(tiny_run, run)
    marker = tmp_path / "pwned"
    buf = io.BytesIO()
    torch.save({"model": {}, "config": {"model": "vqa"}, "x": _Payload(marker)}, buf)
    (run / "vqa.pt").write_bytes(buf.getvalue())
    r = runner.invoke(app, ["eval", "vqa", "--data", str(tiny), "--ckpt", str(run)])
    assert r.exit_code == 2 and "refused" in r.output and "vqa.pt" in r.output
    assert not marker.exists()


# -- 4. wrong rows under the right names --------------------------------------------------------


def test_a_renamed_checkpoint_is_refused_naming_both_kinds(tiny, tiny_run, tmp_path):
    run = tmp_path / "run"
    shutil.copytree(tiny_run, run)
    shutil.copy(run / "blind.pt", run / "vqa.pt")
    r = runner.invoke(app, ["eval", "vqa", "--data", str(tiny), "--ckpt", str(run)])
    assert r.exit_code == 2 and "is a blind checkpoint" in r.output and "vqa" in r.output
    shutil.copy(run / "cnn.pt", run / "vqa.pt")  # another type altogether: no TypeError
    r = runner.invoke(app, ["eval", "vqa", "--data", str(tiny), "--ckpt", str(run)])
    assert r.exit_code == 2 and "is a cnn checkpoint" in r.output


@pytest.mark.skipif(not (SHIPPED / "nav_lstm.pt").exists(), reason="no shipped navigators")
def test_a_navigator_renamed_to_another_row_is_refused(tiny, tmp_path):
    run = tmp_path / "run"
    run.mkdir()
    for f in ("cnn.pt", "vqa.pt"):
        shutil.copy(SHIPPED / f, run / f)
    shutil.copy(SHIPPED / "nav_lstm.pt", run / "nav_pacman.pt")
    r = runner.invoke(app, ["eval", "nav", "--data", str(tiny), "--ckpt", str(run),
                            "--row", "PACMAN+Q", "--workers", "1"])  # fmt: skip
    assert r.exit_code == 2
    assert "is a nav:lstm checkpoint" in r.output and "nav:pacman" in r.output


# -- 5. two renderers in one process ------------------------------------------------------------


def _free_pose(house):
    g = OccupancyGrid(house)
    cells = np.argwhere(g.free)
    i, j = cells[len(cells) // 2]
    return g.cell_to_world(int(i), int(j))


def test_two_renderers_each_draw_their_own_house():
    h1, h2 = generate_house(0, 0), generate_house(0, 1)
    p1, p2 = _free_pose(h1), _free_pose(h2)
    a = Renderer(48)
    a.load(house_mesh(h1))
    alone = a.render(*p1, 0.3)
    b = Renderer(48)
    b.load(house_mesh(h2))
    b_alone = b.render(*p2, 0.3)
    again = a.render(*p1, 0.3)
    assert np.array_equal(again.rgb, alone.rgb) and np.array_equal(again.depth, alone.depth)
    assert np.array_equal(b.render(*p2, 0.3).rgb, b_alone.rgb)
    b.release()
    after = a.render(*p1, 0.3)
    assert np.array_equal(after.rgb, alone.rgb) and np.array_equal(after.depth, alone.depth)
    a.release()


def test_two_envs_stepped_alternately_see_what_each_sees_alone():
    def run(env, seed, actions):
        obs, _ = env.reset(seed=seed)
        frames = [obs["rgb"]]
        for a in actions:
            frames.append(env.step(a)[0]["rgb"])
        return frames

    actions = [0, 1, 0, 2, 0]
    kw = {"n_houses": 2, "size": 32}
    alone = [run(EmbodiedQAEnv(house_seed=s, **kw), s, actions) for s in (0, 1)]
    e0, e1 = EmbodiedQAEnv(house_seed=0, **kw), EmbodiedQAEnv(house_seed=1, **kw)
    f0, f1 = [e0.reset(seed=0)[0]["rgb"]], [e1.reset(seed=1)[0]["rgb"]]
    for a in actions:
        f0.append(e0.step(a)[0]["rgb"])
        f1.append(e1.step(a)[0]["rgb"])
    for mine, ref in ((f0, alone[0]), (f1, alone[1])):
        assert all(np.array_equal(x, y) for x, y in zip(mine, ref, strict=True))
    e1.close()
    assert np.array_equal(e0.step(1)[0]["rgb"].shape, (32, 32, 3)) and e0.last_frame.rgb.any()
    e0.close()


# -- 6. concurrent writers ----------------------------------------------------------------------


def test_a_second_writer_into_a_folder_in_use_fails_at_once(tmp_path):
    import subprocess
    import sys
    import time

    out = tmp_path / "data"
    hold = (
        "import sys, time; from eqa.fileio import folder_lock\n"
        "with folder_lock(sys.argv[1], 'eqa dataset build --preset tiny'):\n"
        "    print('held', flush=True); time.sleep(60)\n"
    )
    other = subprocess.Popen([sys.executable, "-c", hold, str(out)], stdout=subprocess.PIPE)
    try:
        assert other.stdout.readline().strip() == b"held"
        r = runner.invoke(app, ["dataset", "build", "--preset", "tiny", "--out", str(out)])
        assert r.exit_code == 2
        assert f"is in use by pid {other.pid}" in r.output and "eqa dataset build" in r.output
        with pytest.raises(FolderInUse), folder_lock(out, "another"):
            pass
    finally:
        other.kill()  # like kill -9: the lock goes with the process
        other.wait()
    time.sleep(0.1)
    with folder_lock(out, "after the holder died"):
        with folder_lock(out, "a stage inside it"):  # re-entrant in one process
            pass


# -- refused with one clear line ------------------------------------------------------------------


def _house_dict():
    return generate_house(2, 1).to_dict()


def _first_object_in(d, room):
    return next(o for o in d["objects"] if o["room"] == room and o["support"] is None)


HOUSE_CASES = {
    "nan size": (lambda d: d["objects"][0].update(size=[math.nan, 1, 1]), "size"),
    "inf position": (lambda d: d["objects"][0].update(position=[math.inf, 1, 0]), "position"),
    "negative size": (lambda d: d["objects"][0].update(size=[-1, 1, 1]), "size"),
    "zero size": (lambda d: d["objects"][0].update(size=[0, 1, 1]), "size"),
    "object outside its room": (
        lambda d: d["objects"][0].update(position=[50.0, 50.0, 0.0]),
        "outside its room",
    ),
    "overlapping rooms": (lambda d: d["rooms"][1].update(bbox=d["rooms"][0]["bbox"]), "overlaps"),
    "unknown category": (lambda d: d["objects"][0].update(category="unicorn"), "category"),
    "unknown colour": (lambda d: d["objects"][0].update(color="ultraviolet"), "colour"),
    "unknown room type": (lambda d: d["rooms"][0].update(type="dungeon"), "room type"),
    "colour out of range": (lambda d: d["rooms"][0].update(floor_rgb=[300, 0, 0]), "0..255"),
    "too many objects": (
        lambda d: d.update(objects=[copy.deepcopy(d["objects"][0]) for _ in range(5000)]),
        "at most",
    ),
    "negative wall height": (lambda d: d.update(wall_height=-2.7), "wall_height"),
}


@pytest.mark.parametrize("case", sorted(HOUSE_CASES))
def test_house_values_are_checked(case, tmp_path):
    mutate, needle = HOUSE_CASES[case]
    d = _house_dict()
    mutate(d)
    p = tmp_path / "h.json"
    p.write_text(json.dumps(d))  # json writes NaN / Infinity, as a careless editor would
    with pytest.raises(HouseFormatError, match="h.json") as e:
        load_house(p)
    assert needle in str(e.value) and "\n" not in str(e.value)


def test_house_files_that_are_not_text_or_not_files(tmp_path):
    (tmp_path / "bin.json").write_bytes(b"\xff\xfe\x00garbage")
    with pytest.raises(HouseFormatError, match="not UTF-8"):
        load_house(tmp_path / "bin.json")
    (tmp_path / "dir.json").mkdir()
    with pytest.raises(HouseFormatError, match="is a folder"):
        load_house(tmp_path / "dir.json")


def _dataset_dict(tiny):
    return json.loads((tiny / "dataset.json").read_text())


def _q(d):
    return next(q for h in sorted(d["questions"]) for q in d["questions"][h])


DATASET_CASES = {
    "question without poses": (lambda d: _q(d)["expert"].pop("poses"), "lacks 'poses'"),
    "question that is not an object": (
        lambda d: d["questions"][sorted(d["questions"])[0]].insert(0, "what?"),
        "must be an object",
    ),
    "action outside 0-3": (lambda d: _q(d)["expert"]["actions"].__setitem__(0, 7), "0..3"),
    "fractional action": (lambda d: _q(d)["expert"]["actions"].__setitem__(0, 1.5), "0..3"),
    "spawn outside the path": (
        lambda d: _q(d)["expert"]["spawns"].__setitem__("T10", 10_000),
        "spawns.T10",
    ),
    "non-finite pose": (
        lambda d: _q(d)["expert"]["poses"][0].__setitem__(0, math.inf),
        "poses[0][0]",
    ),
    "house missing from the hash table": (
        lambda d: d["house_sha256"].pop(sorted(d["house_sha256"])[0]),
        "house_sha256",
    ),
}


@pytest.mark.parametrize("case", sorted(DATASET_CASES))
def test_dataset_values_are_checked(case, tiny, tmp_path):
    mutate, needle = DATASET_CASES[case]
    d = _dataset_dict(tiny)
    mutate(d)
    (tmp_path / "dataset.json").write_text(json.dumps(d))
    with pytest.raises(DatasetFormatError, match="dataset.json") as e:
        load_dataset(tmp_path, check_houses=False)
    assert needle in str(e.value) and "\n" not in str(e.value)


def _demos(tmp_path, rows, schema="question TEXT, spawn TEXT, actions TEXT"):
    path = tmp_path / "demos.sqlite"
    path.unlink(missing_ok=True)
    with sqlite3.connect(path) as db:
        db.execute(f"CREATE TABLE demos ({schema})")
        if rows:
            marks = ", ".join("?" * len(rows[0]))
            db.executemany(f"INSERT INTO demos VALUES ({marks})", rows)
    db.close()
    return path


DEMO_CASES = {
    "NULL actions": ([("q/1", "T10", None)], "actions must be a JSON list"),
    "non-JSON actions": ([("q/1", "T10", "[0, 1,")], "not JSON"),
    "unknown spawn": ([("q/1", "T99", "[0, 3]")], "T99"),
    "fractional action": ([("q/1", "T10", "[0, 1.5, 3]")], "integers 0..3"),
    "action out of range": ([("q/1", "T10", "[0, 9]")], "integers 0..3"),
    "duplicate": ([("q/1", "T10", "[3]"), ("q/1", "T10", "[0, 3]")], "second demonstration"),
}


@pytest.mark.parametrize("case", sorted(DEMO_CASES))
def test_demonstration_rows_are_checked(case, tmp_path):
    rows, needle = DEMO_CASES[case]
    _demos(tmp_path, rows)
    with pytest.raises(DemosFormatError, match="demos.sqlite") as e:
        human_replays(tmp_path, {"q/1"})
    assert needle in str(e.value)


@pytest.mark.parametrize(
    "content", [b"SQLite? no, just text", "missing table", "missing column"], ids=str
)
def test_a_demos_file_that_is_not_a_demos_database(content, tmp_path):
    path = tmp_path / "demos.sqlite"
    if content == "missing table":
        with sqlite3.connect(path) as db:
            db.execute("CREATE TABLE other (x)")
        db.close()
    elif content == "missing column":
        _demos(tmp_path, [], schema="question TEXT, spawn TEXT")
    else:
        path.write_bytes(content)
    with pytest.raises(DemosFormatError, match="not a database of demonstrations"):
        human_replays(tmp_path, {"q/1"})


CLI_CASES = {
    "negative seed": (["houses", "generate", "--out", "{tmp}/h", "--seed", "-1"], "--seed"),
    "infinite yaw": (
        ["sim", "snapshot", "{house}", "--x", "1", "--y", "1", "--yaw", "inf"],
        "--yaw",
    ),  # fmt: skip
    "zero epochs": (
        ["train", "cnn", "--data", "{tmp}", "--run", "{tmp}/r", "--epochs", "0"],
        "--epochs",
    ),  # fmt: skip
    "negative max-questions": (
        ["eval", "nav", "--data", "{tmp}", "--max-questions", "-1"],
        "--max-questions",
    ),
    "out is a file": (["houses", "generate", "--out", "{house}"], "is a file"),
    "out under a file": (["houses", "generate", "--out", "{house}/sub"], "which is a file"),
    "out in a missing folder": (
        ["houses", "show", "{house}", "--out", "{tmp}/nowhere/map.png"],
        "does not exist",
    ),
}


@pytest.mark.parametrize("case", sorted(CLI_CASES))
def test_bad_options_are_one_clear_line(case, tmp_path):
    house = tmp_path / "h.json"
    save_house(generate_house(0, 0), house)
    args, needle = CLI_CASES[case]
    args = [a.format(tmp=tmp_path, house=house) for a in args]
    r = runner.invoke(app, args)
    assert r.exit_code == 2, r.output
    assert needle in flat(r.output) and "Traceback" not in r.output
    assert not (tmp_path / "h").exists() and not (tmp_path / "r").exists()


def test_dataset_show_of_an_unknown_question(tiny, tmp_path):
    r = runner.invoke(app, ["dataset", "show", str(tiny), "--id", "s0_99999/000",
                            "--out", str(tmp_path / "q.png")])  # fmt: skip
    assert r.exit_code == 2 and "no question 's0_99999/000'" in r.output
    assert not (tmp_path / "q.png").exists()


def test_env_refuses_what_gymnasium_would_not_accept():
    env = EmbodiedQAEnv(n_houses=1, size=16)
    env.reset(seed=0)
    for bad in (1.7, "2", True, 4, -1, None):
        with pytest.raises(ValueError, match="not in Discrete"):
            env.step(bad)
    env.step(np.int64(1))  # numpy integers are fine
    with pytest.raises(ValueError, match="target_object"):
        env.reset(seed=0, options={"target_object": -1})
    with pytest.raises(RuntimeError, match="reset"):
        env.step(0)  # the failed reset left no episode
    with pytest.raises(ValueError, match="token ids"):
        env.reset(seed=0, options={"question": [1, 99_999, 2]})
    with pytest.raises(ValueError, match="token ids"):
        env.reset(seed=0, options={"question": [1] * 25})
    env.reset(seed=0, options={"question": [1, 5, 2]})
    env.close()


# -- fuzz: every loader accepts a valid file or raises its own error, naming the file ----------

_ODD = st.one_of(
    st.none(), st.booleans(), st.integers(-(10**12), 10**12), st.floats(allow_nan=True),
    st.text(max_size=8), st.lists(st.integers(-3, 300), max_size=4), st.just({}),
)  # fmt: skip


def _paths(obj, prefix=()):
    """Every (path, value) in a JSON tree."""
    yield prefix, obj
    if isinstance(obj, dict):
        for k, v in obj.items():
            yield from _paths(v, (*prefix, k))
    elif isinstance(obj, list):
        for i, v in enumerate(obj[:6]):
            yield from _paths(v, (*prefix, i))


def _mutate(obj, data):
    """Drop a field, change a type, or put an odd value (out of range, non-finite) somewhere."""
    paths = [p for p, _ in _paths(obj) if p]
    path = data.draw(st.sampled_from(paths))
    parent = obj
    for k in path[:-1]:
        parent = parent[k]
    how = data.draw(st.sampled_from(["drop", "odd", "odd"]))
    if how == "drop" and isinstance(parent, dict):
        del parent[path[-1]]
    elif how == "drop":
        parent.pop(path[-1])
    else:
        parent[path[-1]] = data.draw(_ODD)
    return path


FUZZ = settings(
    max_examples=2000, deadline=None, derandomize=True, suppress_health_check=list(HealthCheck)
)


@FUZZ
@given(data=st.data())
def test_fuzz_house_loader(data):
    d = copy.deepcopy(_HOUSE)
    for _ in range(data.draw(st.integers(1, 3))):
        _mutate(d, data)
    try:
        house_from_dict(d, "fuzz.json")
    except HouseFormatError as e:
        assert str(e).startswith("fuzz.json: ") and "field '" in str(e) or "version" in str(e)


@FUZZ
@given(data=st.data())
def test_fuzz_dataset_loader(tiny, data):
    d = _small_dataset(tiny)
    paths = [_mutate(d, data) for _ in range(data.draw(st.integers(1, 3)))]
    try:
        validate_dataset(d, "fuzz/dataset.json")
    except DatasetFormatError as e:
        msg = str(e)
        assert msg.startswith("fuzz/dataset.json: ") and "\n" not in msg
        # The field is named: a key on the way to something that was changed.
        named = {str(k) for p in paths for k in p if isinstance(k, str)} | {"format", "version"}
        assert any(k in msg for k in named), msg


@FUZZ
@given(rows=st.lists(st.tuples(st.one_of(st.text(max_size=6), _ODD),
                               st.one_of(st.sampled_from(["T10", "T30", "T50", "T99"]), _ODD),
                               st.one_of(st.sampled_from(["[0, 3]", "[1.5]", "[", "[9]"]),
                                         st.text(max_size=6), _ODD)), max_size=4))  # fmt: skip
def test_fuzz_demos_loader(rows):
    try:
        out = parse_demo_rows(rows, "fuzz/demos.sqlite")
    except DemosFormatError as e:
        assert str(e).startswith("fuzz/demos.sqlite: demos row ")
    else:
        assert all(all(0 <= a <= 3 for a in v) for v in out.values())


@settings(max_examples=300, deadline=None, derandomize=True)
@given(cut=st.integers(0, 2000))
def test_fuzz_truncated_house_files(cut, tmp_path_factory):
    path = tmp_path_factory.mktemp("cut") / "h.json"
    path.write_bytes(_HOUSE_TEXT[:cut])
    with pytest.raises(HouseFormatError, match="h.json"):
        load_house(path)


def test_checkpoint_loader_refuses_a_folder_and_a_truncated_file(tiny_run, tmp_path):
    with pytest.raises(CheckpointError, match="is a folder"):
        load_checkpoint(tiny_run)
    cut = tmp_path / "cut.pt"
    cut.write_bytes((tiny_run / "vqa.pt").read_bytes()[:500])
    with pytest.raises(CheckpointError, match="cut.pt: not a readable checkpoint"):
        load_checkpoint(cut)


_HOUSE = generate_house(5, 2).to_dict()
_HOUSE_TEXT = json.dumps(_HOUSE).encode()


_SMALL: dict = {}


def _small_dataset(tiny) -> dict:
    """A trimmed copy of the tiny dataset (two houses, two questions each) that validates."""
    if not _SMALL:
        d = _dataset_dict(tiny)
        keep = sorted(h for h in d["questions"] if d["questions"][h])[:2]
        d["questions"] = {h: d["questions"][h][:2] for h in keep}
        for q in (q for qs in d["questions"].values() for q in qs):
            q["expert"]["actions"] = q["expert"]["actions"][-12:]
            q["expert"]["poses"] = q["expert"]["poses"][-13:]
            q["expert"]["spawns"] = {"T10": 2}
        validate_dataset(d, "small")
        _SMALL.update(d)
    return copy.deepcopy(_SMALL)


@pytest.fixture
def no_hang():
    """Fail a test that waits longer than 120 s (a hung pool) instead of stalling the suite."""

    def alarm(*_):
        raise TimeoutError("the pool hung: no answer in 120 s")

    before = signal.signal(signal.SIGALRM, alarm)
    signal.alarm(120)
    yield
    signal.alarm(0)
    signal.signal(signal.SIGALRM, before)


def test_a_worker_that_cannot_start_fails_the_parent_instead_of_hanging(tiny, tmp_path, no_hang):
    from eqa.parallel import WorkerPool
    from eqa.rollout.episodes import HouseJob, RolloutWorker

    kw = {"data_dir": str(tiny), "cnn_ckpt": str(tmp_path / "missing.pt"),
          "vqa_ckpt": str(tmp_path / "missing.pt"), "navigators": {}}  # fmt: skip
    jobs = [HouseJob("s0_00000", [], ["T10"], ["Forward-only"])] * 2
    with WorkerPool(2, RolloutWorker, **kw) as pool, pytest.raises(FileNotFoundError):
        list(pool.imap(RolloutWorker.run_house, jobs))


def test_a_failed_start_never_hangs_the_pool_while_the_other_worker_answers(no_hang):
    # multiprocessing.Pool hung here in about half the runs (Python 3.11): the first failure
    # ended the pool while the other worker was sending its own, holding the result queue's lock.
    from eqa.parallel import WorkerPool
    from pool_workers import Unbuildable

    for _ in range(40):
        with WorkerPool(2, Unbuildable) as pool, pytest.raises(FileNotFoundError, match="missing"):
            list(pool.imap(Unbuildable.run, range(4)))


def test_the_pool_returns_results_in_job_order_and_survives_a_failed_job(no_hang):
    from eqa.parallel import RemoteTraceback, WorkerPool
    from pool_workers import Squarer

    with WorkerPool(2, Squarer, offset=1) as pool:
        out = list(pool.imap(Squarer.run, range(7)))  # job 0 is slow: 1-6 finish first
        assert [r for r, _ in out] == [k * k + 1 for k in range(7)]
        assert len({pid for _, pid in out}) == 2 and os.getpid() not in {pid for _, pid in out}
        results = []
        with pytest.raises(KeyError, match="refused") as e:
            results.extend(r for r, _ in pool.imap(Squarer.run, [0, -2, 4]))
        assert results == [1]  # the jobs before the failed one are handed out first
        assert isinstance(e.value.__cause__, RemoteTraceback)
        assert "pool_workers.py" in str(e.value.__cause__)  # the worker's own traceback
        # the same pool goes on; answers (and errors) an abandoned call left are not handed out
        with pytest.raises(KeyError):
            list(pool.imap(Squarer.run, [-2, -2]))
        for _ in range(2):
            assert [r for r, _ in pool.imap(Squarer.run, [5, 6, 7])] == [26, 37, 50]
        # an error the parent could not rebuild still arrives, with the worker's traceback
        with pytest.raises(RuntimeError, match="could not be sent back") as e:
            list(pool.imap(Squarer.run, [-3]))
        assert "Picky: job -3" in str(e.value.__cause__)
        # one imap at a time: a later one ends the earlier, which then says so (job 1 is slow,
        # so the first answer comes while the other worker still runs its job)
        first = pool.imap(Squarer.run, [1, 0, 0, 0])
        assert next(first)[0] == 2
        assert [r for r, _ in pool.imap(Squarer.run, [2])] == [5]
        with pytest.raises(RuntimeError, match="ended by a later imap"):
            list(first)
        # a worker that died while idle is named, with its exit code
        os.kill(out[-1][1], signal.SIGKILL)
        with pytest.raises(RuntimeError, match="exit code -9"):
            list(pool.imap(Squarer.run, range(4)))


def test_a_worker_killed_in_a_job_fails_the_parent_with_its_exit_code(no_hang):
    # multiprocessing.Pool waits forever for a job whose process was killed (out of memory, say).
    from eqa.parallel import WorkerPool
    from pool_workers import Squarer

    with WorkerPool(2, Squarer) as pool, pytest.raises(RuntimeError, match=r"exit code -9"):
        list(pool.imap(Squarer.run, [1, 2, -1, 3, 4]))
