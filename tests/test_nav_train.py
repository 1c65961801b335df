"""Smoke runs of navigation training (imitation and RL), the table, and `eqa reproduce`."""

import json
import shutil
import time

import numpy as np
import pytest
import torch
from typer.testing import CliRunner

from eqa.cli.main import app
from eqa.evaluate.nav import METRICS, SPAWNS
from eqa.models.checkpoint import load_checkpoint, save_checkpoint
from eqa.models.nav import MODELS

runner = CliRunner()


def test_train_navigators_and_rl_then_the_table(tiny, tiny_run, tmp_path):
    run = tmp_path / "run"
    shutil.copytree(tiny_run, run)
    for model in MODELS:
        r = runner.invoke(app, ["train", "nav", "--data", str(tiny), "--run", str(run),
                                "--model", model, "--preset", "tiny", "--json"])  # fmt: skip
        assert r.exit_code == 0, r.output
        m = json.loads(r.stdout)
        assert m["val_loss"] > 0 and 0 <= m["val_accuracy"] <= 1
        assert load_checkpoint(run / f"nav_{model}.pt")["config"]["model"] == model
    assert (run / "tb_nav_pacman" / "log.txt").exists()
    r = runner.invoke(app, ["train", "rl", "--data", str(tiny), "--run", str(run),
                            "--preset", "tiny", "--workers", "2", "--json"])  # fmt: skip
    assert r.exit_code == 0, r.output
    assert json.loads(r.stdout)["iterations"] == 2
    assert "reward/episode" in (run / "tb_rl" / "log.txt").read_text()
    r = runner.invoke(app, ["train", "dagger", "--data", str(tiny), "--run", str(run),
                            "--preset", "tiny", "--workers", "2", "--json"])  # fmt: skip
    assert r.exit_code == 0, r.output
    m = json.loads(r.stdout)
    assert m["rounds"] == 1 and m["aggregated_episodes"] > 0
    assert 0 <= m["history"][0]["label_agreement"] <= 1
    dagger = load_checkpoint(run / "nav_lstm-q-dagger.pt")
    assert dagger["kind"] == "nav:lstm-q-dagger"
    # One worker aggregates the same episodes in the same order as two: the same weights.
    one = tmp_path / "dagger-1-worker"
    shutil.copytree(run, one, ignore=shutil.ignore_patterns("dagger_last.pt", "*-dagger.pt"))
    r = runner.invoke(app, ["train", "dagger", "--data", str(tiny), "--run", str(one),
                            "--preset", "tiny", "--workers", "1", "--json"])  # fmt: skip
    assert r.exit_code == 0, r.output
    solo = load_checkpoint(one / "nav_lstm-q-dagger.pt")["model"]
    assert all(torch.equal(solo[k], v) for k, v in dagger["model"].items())
    r = runner.invoke(app, ["train", "ppo", "--data", str(tiny), "--run", str(run),
                            "--preset", "tiny", "--workers", "2", "--json"])  # fmt: skip
    assert r.exit_code == 0, r.output
    m = json.loads(r.stdout)
    assert m["iterations"] == 2 and m["start"] == "lstm-q-dagger" and m["rollout_steps"] > 0
    ppo = load_checkpoint(run / "nav_lstm-q-ppo.pt")
    assert ppo["kind"] == "nav:lstm-q-ppo" and ppo["config"]["model"] == "lstm-q"
    assert "ppo/kl" in (run / "tb_ppo" / "log.txt").read_text()
    args = ["eval", "nav", "--data", str(tiny), "--ckpt", str(run), "--json"]
    # By default every row answers with the paper's VQA.
    r = runner.invoke(app, [*args, "--workers", "1", "--row", "ShortestPath+VQA"])
    assert r.exit_code == 0, r.output
    paper_vqa = json.loads(r.stdout)
    assert paper_vqa["answerers"]["others"] == "vqa.pt"
    r = runner.invoke(app, ["train", "vqa-nav", "--data", str(tiny), "--run", str(run),
                            "--preset", "tiny", "--workers", "2", "--json"])  # fmt: skip
    assert r.exit_code == 0, r.output
    m = json.loads(r.stdout)
    assert m["train_episodes"] > 0 and m["val_accuracy"] >= m["val_accuracy_before"]
    # Having vqa-nav.pt in the run does not change the default: the paper's VQA answers.
    r = runner.invoke(app, [*args, "--workers", "1", "--row", "ShortestPath+VQA"])
    assert r.exit_code == 0, r.output
    assert json.loads(r.stdout)["answerers"]["others"] == "vqa.pt"
    # PPO paid by the answerer for navigators' frames, with the view reward, in a copy.
    paid = tmp_path / "ppo-vqa-nav"
    shutil.copytree(run, paid, ignore=shutil.ignore_patterns("ppo_last.pt", "nav_lstm-q-ppo.pt"))
    r = runner.invoke(app, ["train", "ppo", "--data", str(tiny), "--run", str(paid),
                            "--preset", "tiny", "--workers", "1", "--answerer", "vqa-nav",
                            "--view-reward", "0.5", "--json"])  # fmt: skip
    assert r.exit_code == 0, r.output
    cfg = load_checkpoint(paid / "nav_lstm-q-ppo.pt")["config"]["ppo"]
    assert cfg["answerer"] == "vqa-nav" and cfg["view_reward"] == 0.5
    r = runner.invoke(app, [*args, "--workers", "1", "--nav-answerer"])
    assert r.exit_code == 0, r.output
    out = json.loads(r.stdout)
    assert out["answerers"] == {
        "ShortestPath+VQA": "vqa.pt", "Question-only": "blind.pt", "others": "vqa-nav.pt"
    }  # fmt: skip
    # The oracle row keeps the paper's VQA: its answers do not change (that run had no
    # baseline to pair it with).
    oracle = out["rows"]["ShortestPath+VQA"]
    assert {sp: {k: v for k, v in c.items() if k != "paired"} for sp, c in oracle.items()} == (
        paper_vqa["rows"]["ShortestPath+VQA"]
    )
    assert all(set(c["paired"]) == {"Forward-only", "Question-only"} for c in oracle.values())
    rows = {"Reactive", "LSTM", "Reactive+Q", "LSTM+Q", "PACMAN+Q", "PACMAN-RL+Q",
            "LSTM+Q-DAgger", "LSTM+Q-PPO", "Modular-True", "Forward-only", "Random",
            "Question-only", "ShortestPath+VQA"}  # fmt: skip
    # Modular-CNN needs perception.pt, which this run has not trained: left out by default.
    assert set(out["rows"]) == rows and out["questions"] > 0
    for row in rows:
        for s in SPAWNS:
            assert set(METRICS) <= set(out["rows"][row][s])
    # The expert ends inside the target region and stops; forward-only never stops.
    # The expert's answer frames end on its best view: "visible" counts at least the object
    # questions whose best view (rendered at the dataset's size) shows 2% of object pixels.
    from eqa.data.format import load_dataset

    d = load_dataset(tiny)
    tq = [q for h in d["splits"]["test"] for q in d["questions"].get(h, [])]
    shares = np.array([q["target"]["visible_share"] for q in tq if q["target"].get("object")
                       is not None])  # fmt: skip
    for s in SPAWNS:
        vis = out["rows"]["ShortestPath+VQA"][s]["visible"]
        if len(shares):
            assert vis >= np.mean(shares >= 0.02) - 1e-9
        assert out["rows"]["ShortestPath+VQA"][s]["d_T"] == 0.0
        assert out["rows"]["ShortestPath+VQA"][s]["stop"] == 1.0
        assert out["rows"]["Forward-only"][s]["stop"] == 0.0
    assert any("no human demonstrations" in n for n in out["notes"])
    # Two worker processes give the same table as one.
    r2 = runner.invoke(app, [*args, "--workers", "2"])
    assert r2.exit_code == 0, r2.output
    assert json.loads(r2.stdout)["rows"] == out["rows"]


def test_the_question_only_row_answers_with_the_blind_model_where_it_was_spawned(
    tiny, tiny_run, tmp_path
):
    import torch

    from eqa.data.format import load_dataset
    from eqa.evaluate.nav import eval_nav
    from eqa.models.checkpoint import load_answerer
    from eqa.models.cnn import Encoder
    from eqa.models.vqa import predict_answers
    from eqa.questions.vocab import question_tokens

    res = eval_nav(tiny, tiny_run, "test", rows=["Question-only", "Forward-only"], workers=1)
    assert res["answerers"]["Question-only"] == "blind.pt"
    # What the question-only model answers for the test questions, computed here directly.
    d = load_dataset(tiny)
    test = [q for h in sorted(d["splits"]["test"]) for q in d["questions"].get(h, [])]
    size = load_checkpoint(tiny_run / "cnn.pt")["config"]["size"]
    blind = load_answerer(tiny_run / "blind.pt", d, Encoder.feature_dim(size), kind="blind")[0]
    tokens = question_tokens([q["question"] for q in test], d["vocab"]["questions"])
    scores = predict_answers(blind, tokens, torch.zeros(len(test), 5, Encoder.feature_dim(size)))
    acc = np.mean(scores.argmax(1) == np.array([q["answer"] for q in test]))
    for s in SPAWNS:
        c = res["rows"]["Question-only"][s]
        assert c["episodes"] == len(test) and c["accuracy"] == pytest.approx(acc)
        # It stops at once: no step taken, so it ends where it was spawned.
        assert c["stop"] == 1.0 and c["actions"] == 1.0 and c["d_T"] == pytest.approx(c["d_0"])
        assert c["visible"] == 0.0 or np.isnan(c["visible"])  # it sees no frame
        fwd = res["rows"]["Forward-only"][s]
        assert fwd["d_T"] != pytest.approx(c["d_T"])
        # Paired over the same questions: the difference of the two rows' means, with an
        # interval around it; a row is not compared with itself.
        vs = fwd["paired"]["Question-only"]
        assert set(fwd["paired"]) == {"Question-only"} and set(c["paired"]) == {"Forward-only"}
        assert vs["questions"] == len(test)
        assert vs["accuracy"] == pytest.approx(fwd["accuracy"] - acc)
        assert vs["d_T"] == pytest.approx(fwd["d_T"] - c["d_T"])
        assert c["paired"]["Forward-only"]["accuracy"] == pytest.approx(-vs["accuracy"])
        lo, hi = vs["ci95"]["accuracy"]
        assert lo <= vs["accuracy"] <= hi
    # A run without the question-only model leaves the row out, or names the file and the fix.
    run = tmp_path / "run"
    shutil.copytree(tiny_run, run)
    (run / "blind.pt").unlink()
    assert "Question-only" not in eval_nav(tiny, run, "test", rows=None, workers=1,
                                           max_questions=2)["rows"]  # fmt: skip
    r = runner.invoke(app, ["eval", "nav", "--data", str(tiny), "--ckpt", str(run),
                            "--row", "Question-only"])  # fmt: skip
    assert r.exit_code != 0
    assert "blind.pt" in r.output and "eqa train vqa --model blind" in r.output


def test_eval_nav_names_missing_checkpoints(tiny, tiny_run, tmp_path):
    r = runner.invoke(app, ["eval", "nav", "--data", str(tiny), "--ckpt", str(tiny_run),
                            "--row", "PACMAN+Q"])  # fmt: skip
    assert r.exit_code != 0
    assert "nav_pacman.pt" in r.output and "eqa train nav" in r.output


def test_vqa_nav_learns_from_the_modular_navigators_frames(tiny, tiny_run, tmp_path):
    run = tmp_path / "run"
    shutil.copytree(tiny_run, run)
    base = ["train", "vqa-nav", "--data", str(tiny), "--run", str(run), "--preset", "tiny",
            "--workers", "1", "--json"]  # fmt: skip
    # Modular-CNN's frames need its perception network in the run: refused before any rollout.
    for whose in ("Modular-CNN,Forward-only", "Forward-only+Look"):  # a look row's too
        r = runner.invoke(app, [*base, "--navigators", whose])
        assert r.exit_code != 0
        assert "perception.pt" in r.output and "eqa train perception" in r.output
    assert not (run / "vqa-nav.pt").exists()
    # A name that is neither a checkpoint in the run nor a row says what may be named.
    r = runner.invoke(app, [*base, "--navigators", "Modular-true"])
    assert r.exit_code != 0 and "nav_Modular-true.pt" in r.output and "Modular-True" in r.output
    r = runner.invoke(app, [*base, "--navigators", "Modular-True, Forward-only"])
    assert r.exit_code == 0, r.output
    m = json.loads(r.stdout)
    assert m["train_episodes"] > 0 and m["val_accuracy"] >= m["val_accuracy_before"]
    ck = load_checkpoint(run / "vqa-nav.pt")
    assert list(ck["config"]["vqa_nav"]["navigators"]) == ["Modular-True", "Forward-only"]


def count_rollouts(monkeypatch) -> list[str]:
    """The houses RolloutWorker.run_house runs from now on (in this process: workers=1)."""
    import eqa.rollout.episodes

    rolled: list[str] = []
    real = eqa.rollout.episodes.RolloutWorker.run_house

    def counted(self, job):
        rolled.append(job.house)
        return real(self, job)

    monkeypatch.setattr(eqa.rollout.episodes.RolloutWorker, "run_house", counted)
    return rolled


def test_vqa_nav_rollouts_resume_house_by_house(tiny, tiny_run, tmp_path, monkeypatch):
    from contextlib import contextmanager
    from dataclasses import replace

    from eqa.data.format import load_dataset
    from eqa.fileio import JobStore
    from eqa.train.common import make_config
    from eqa.train.vqa_nav import EPISODES, VQANavConfig, rollout_key, train_vqa_nav

    cfg = make_config(VQANavConfig, "tiny", "vqa-nav", navigators=("Modular-True", "Forward-only"))
    whole, cut = tmp_path / "whole", tmp_path / "cut"
    for run in (whole, cut):
        shutil.copytree(tiny_run, run)
    rolled = count_rollouts(monkeypatch)
    m_whole = train_vqa_nav(cfg, tiny, whole, workers=1)
    jobs = len(rolled)
    assert jobs >= 3 and not (whole / EPISODES).exists()  # removed once vqa-nav.pt is written

    @contextmanager
    def stop_after_two(description, total):
        seen = []

        def adv(k=1):
            seen.append(k)
            if description.startswith("navigators") and len(seen) == 2:
                raise KeyboardInterrupt

        yield adv

    rolled.clear()
    with pytest.raises(KeyboardInterrupt):
        train_vqa_nav(cfg, tiny, cut, workers=1, progress=stop_after_two)
    assert len(rolled) == 2 and not (cut / "vqa-nav.pt").exists()
    assert len(list((cut / EPISODES).glob("*.pkl"))) == 2
    rolled.clear()
    m_cut = train_vqa_nav(cfg, tiny, cut, workers=1)
    assert len(rolled) == jobs - 2  # the two kept houses are read back, not rolled out again
    # ... and the answerer is the one an uninterrupted run makes, to the last bit.
    a, b = (
        load_checkpoint(whole / "vqa-nav.pt")["model"],
        load_checkpoint(cut / "vqa-nav.pt")["model"],
    )
    assert all(torch.equal(a[k], b[k]) for k in a)
    assert {k: v for k, v in m_cut.items() if "seconds" not in k} == {
        k: v for k, v in m_whole.items() if "seconds" not in k
    }
    # The rollouts' key follows the checkpoints' bytes and the rollout config, not training's.
    files = [cut / "cnn.pt"]
    key = rollout_key(load_dataset(tiny), "enc", cfg, files)
    assert rollout_key(load_dataset(tiny), "enc", replace(cfg, epochs=9), files) == key
    assert rollout_key(load_dataset(tiny), "enc", replace(cfg, seed=1), files) != key
    assert rollout_key(load_dataset(tiny), "enc", cfg, [cut / "vqa.pt"]) != key
    # Results of other inputs are not reused: a new key empties the store; another job's
    # description under the same name, or a file that does not unpickle, is not read back.
    store = JobStore(tmp_path / "store", {"run": "a"})
    store.put("train-h", ("h", ["q1"]), 1)
    assert store.get("train-h", ("h", ["q1"])) == 1 and store.get("train-h", ("h", ["q2"])) is None
    assert JobStore(tmp_path / "store", {"run": "b"}).get("train-h", ("h", ["q1"])) is None
    store = JobStore(tmp_path / "store", {"run": "b"})
    (store.folder / "train-h.pkl").write_bytes(b"not a pickle")
    assert store.get("train-h", ("h", ["q1"])) is None


def test_the_table_resumes_from_the_houses_it_finished(tiny, tiny_run, tmp_path, monkeypatch):
    from contextlib import contextmanager

    from eqa.evaluate.nav import TABLE_EPISODES, eval_nav

    rows = ["Modular-True", "Forward-only", "Random", "ShortestPath+VQA"]
    rolled = count_rollouts(monkeypatch)
    whole = eval_nav(tiny, tiny_run, "test", rows=rows, workers=1)
    houses = len(rolled)
    assert houses >= 2 and whole["houses_resumed"] == 0

    @contextmanager
    def stop_after_one(description, total):
        yield lambda k=1: (_ for _ in ()).throw(KeyboardInterrupt)

    out = tmp_path / "table"
    rolled.clear()
    with pytest.raises(KeyboardInterrupt):
        eval_nav(tiny, tiny_run, "test", rows=rows, workers=1, progress=stop_after_one,
                 resume_dir=out)  # fmt: skip
    assert len(rolled) == 1 and len(list((out / TABLE_EPISODES).glob("*.pkl"))) == 1
    rolled.clear()
    again = eval_nav(tiny, tiny_run, "test", rows=rows, workers=1, resume_dir=out)
    assert len(rolled) == houses - 1 and again["houses_resumed"] == 1
    assert again["rows"] == whole["rows"]  # every cell, to the last digit
    assert not (out / TABLE_EPISODES).exists()  # removed once the table is made
    # A store left by other checkpoints is not read back: the same run folder, its answerer's
    # weights nudged in place, and every house runs again. The same run reached by another
    # path (a link) resumes.
    run = tmp_path / "run"
    shutil.copytree(tiny_run, run)
    (tmp_path / "link").symlink_to(run)
    with pytest.raises(KeyboardInterrupt):
        eval_nav(tiny, run, "test", rows=rows, workers=1, progress=stop_after_one,
                 resume_dir=out)  # fmt: skip
    rolled.clear()
    assert eval_nav(tiny, tmp_path / "link", "test", rows=rows, workers=1,
                    resume_dir=out)["houses_resumed"] == 1  # fmt: skip
    with pytest.raises(KeyboardInterrupt):
        eval_nav(tiny, run, "test", rows=rows, workers=1, progress=stop_after_one,
                 resume_dir=out)  # fmt: skip
    ck = load_checkpoint(run / "vqa.pt")
    first = next(iter(ck["model"]))
    ck["model"][first] = ck["model"][first] + 0.01
    save_checkpoint(run / "vqa.pt", **ck)
    rolled.clear()
    assert eval_nav(tiny, run, "test", rows=rows, workers=1, resume_dir=out)["houses_resumed"] == 0
    assert len(rolled) == houses
    # Nor is one left by other code (a navigator's knob edited between the stop and the resume).
    with pytest.raises(KeyboardInterrupt):
        eval_nav(tiny, run, "test", rows=rows, workers=1, progress=stop_after_one,
                 resume_dir=out)  # fmt: skip
    monkeypatch.setattr("eqa.fileio.code_digest", lambda: "edited")
    assert eval_nav(tiny, run, "test", rows=rows, workers=1, resume_dir=out)["houses_resumed"] == 0


def test_the_code_digest_follows_the_python_sources(tmp_path):
    from eqa.fileio import code_digest, source_digest

    (tmp_path / "pkg" / "sub").mkdir(parents=True)
    (tmp_path / "pkg" / "a.py").write_text("STEP = 0.25\n")
    (tmp_path / "pkg" / "sub" / "b.py").write_text("x = 1\n")
    first = source_digest(tmp_path / "pkg")
    (tmp_path / "pkg" / "notes.md").write_text("not code")
    assert source_digest(tmp_path / "pkg") == first
    (tmp_path / "pkg" / "a.py").write_text("STEP = 0.5\n")
    assert source_digest(tmp_path / "pkg") != first
    (tmp_path / "pkg" / "a.py").write_text("STEP = 0.25\n")
    (tmp_path / "pkg" / "sub" / "b.py").rename(tmp_path / "pkg" / "c.py")  # a file moved
    assert source_digest(tmp_path / "pkg") != first
    assert len(code_digest()) == 64 and code_digest() == code_digest()


def test_training_rollouts_without_diagnostics_are_the_same_episodes(tiny, tiny_run):
    from eqa.data.format import load_dataset
    from eqa.rollout.episodes import HouseJob, RolloutWorker

    d = load_dataset(tiny)
    house = next(h for h in sorted(d["splits"]["train"]) if d["questions"].get(h))
    ids = [q["id"] for q in d["questions"][house]]
    w = RolloutWorker(str(tiny), str(tiny_run / "cnn.pt"), str(tiny_run / "vqa.pt"), {})
    try:
        runs = {
            flag: w.run_house(
                HouseJob(
                    house,
                    ids,
                    ["T10", "T20"],
                    ["Random", "Forward-only"],
                    record=True,
                    diagnostics=flag,
                )
            )[0]  # fmt: skip
            for flag in (True, False)
        }
    finally:
        w.close()
    assert len(runs[True]) == len(runs[False]) > 0
    objects = 0
    for a, b in zip(runs[True], runs[False], strict=True):
        assert (a.question, a.spawn, a.row, a.actions, a.poses) == (b.question, b.spawn, b.row,
                                                                    b.actions, b.poses)  # fmt: skip
        assert a.distances == b.distances and np.array_equal(a.scores, b.scores)
        assert np.array_equal(a.record["frames"], b.record["frames"])
        assert np.isnan(b.visible) and np.isnan(b.goal_distance)  # not computed for training
        assert np.isfinite(a.goal_distance)
        objects += np.isfinite(a.visible)
    assert objects > 0  # the evaluation's episodes do carry the diagnostic


def test_reproduce_runs_every_stage_and_resumes(tiny, tmp_path, monkeypatch):
    out = tmp_path / "results"
    args = ["reproduce", "--preset", "tiny", "--data", str(tiny), "--out", str(out), "--json"]
    r = runner.invoke(app, args)
    assert r.exit_code == 0, r.output
    table = json.loads(r.stdout)
    times = json.loads((out / "stage_seconds.json").read_text())
    assert {"cnn", "perception", "rl", "ppo", "vqa-nav", "table"} <= set(times)
    assert table["total_seconds"] == pytest.approx(sum(times.values()), abs=0.1)
    assert "PACMAN-RL+Q" in table["rows"] and "ShortestPath+VQA" in table["rows"]
    assert "LSTM+Q-PPO" in table["rows"]
    assert "Modular-CNN" in table["rows"] and "Modular-True" in table["rows"]
    assert (out / "table.md").read_text().startswith("# Navigation and answering")
    assert json.loads((out / "configs.json").read_text())["rl"]["iterations"] == 2
    r = runner.invoke(app, args)
    assert r.exit_code == 0, r.output
    assert "stage cnn: done already" in r.output and "stage rl: done already" in r.output
    assert "stage ppo: done already" in r.output
    assert "stage perception: done already" in r.output
    assert "stage vqa-nav: done already" in r.output
    assert load_checkpoint(out / "run" / "vqa-nav.pt")["kind"] == "vqa-nav"
    again = json.loads((out / "stage_seconds.json").read_text())
    assert again["cnn"] == times["cnn"]  # skipped stages keep what they cost the first time
    # --headline: the headline protocol's table beside it, from the same run folder.
    r = runner.invoke(app, [*args, "--headline"])
    assert r.exit_code == 0, r.output
    head = json.loads((out / "headline" / "table.json").read_text())
    assert set(head["rows"]) == {"Modular-CNN", "Modular-CNN+AnswerStop", "Forward-only",
                                 "Question-only", "ShortestPath+VQA"}  # fmt: skip
    assert head["answerers"] != table["answerers"]  # colours off the pixels, vqa-nav for the rest
    assert (out / "headline" / "table.md").exists() and "stage ppo: done already" in r.output
    again = json.loads((out / "stage_seconds.json").read_text())
    assert again["headline table"] > 0 and again["cnn"] == times["cnn"]
    # A stage interrupted part-way adds what it spent, so that its cost from nothing is kept.
    import eqa.train.vqa_nav

    def interrupted(*a, **k):
        time.sleep(0.3)
        raise KeyboardInterrupt

    (out / "run" / "vqa-nav.pt").unlink()
    monkeypatch.setattr(eqa.train.vqa_nav, "train_vqa_nav", interrupted)
    r = runner.invoke(app, args)
    assert r.exit_code != 0
    after = json.loads((out / "stage_seconds.json").read_text())
    assert after["vqa-nav"] >= times["vqa-nav"] + 0.25 and after["table"] == again["table"]


def test_humannav_row_reads_recorded_demonstrations(tiny, tiny_run, tmp_path):
    import sqlite3

    from eqa.data.format import load_dataset

    data = tmp_path / "data"
    shutil.copytree(tiny, data)
    d = load_dataset(data)
    q = next(q for h in sorted(d["splits"]["test"]) for q in d["questions"].get(h, []))
    n = len(q["expert"]["actions"])
    with sqlite3.connect(data / "demos.sqlite") as db:
        db.execute("CREATE TABLE demos (question TEXT, spawn TEXT, actions TEXT)")
        # A "human" who walks the expert's last 10 actions from T-10.
        db.execute("INSERT INTO demos VALUES (?, 'T10', ?)",
                   (q["id"], json.dumps(q["expert"]["actions"][n - 10 :])))  # fmt: skip
    r = runner.invoke(app, ["eval", "nav", "--data", str(data), "--ckpt", str(tiny_run),
                            "--row", "HumanNav", "--workers", "1", "--json"])  # fmt: skip
    assert r.exit_code == 0, r.output
    human = json.loads(r.stdout)["rows"]["HumanNav"]
    assert set(human) == {"T10"} and human["T10"]["episodes"] == 1
    assert human["T10"]["d_T"] == 0.0 and human["T10"]["stop"] == 1.0


def test_spawns_come_from_the_dataset_and_short_paths_are_skipped(tiny, tiny_run, tmp_path):
    from eqa.data.format import load_dataset, save_dataset
    from eqa.evaluate.nav import eval_nav

    # Expert paths are drawn from far sources, so no tiny path is shorter than 50 actions:
    # cut some test paths to their last 30 actions (the tail of a shortest path is one too).
    data = tmp_path / "data"
    shutil.copytree(tiny, data)
    d = load_dataset(data)
    test = [q for h in sorted(d["splits"]["test"]) for q in d["questions"].get(h, [])]
    for q in test[::2]:
        e = q["expert"]
        e["actions"], e["poses"] = e["actions"][-30:], e["poses"][-31:]
        e["spawns"] = {"T10": 20, "T30": 0}
    short = len(test[::2])
    d.pop("fingerprint")
    save_dataset(d, data / "dataset.json")
    res = eval_nav(data, tiny_run, "test", rows=["ShortestPath+VQA", "Forward-only"], workers=1)
    assert res["spawns_skipped"] == {"T10": 0, "T30": 0, "T50": short}
    cell = res["rows"]["ShortestPath+VQA"]["T50"]
    assert cell["episodes"] == len(test) - short and cell["spawns_skipped"] == short
    assert cell["actions"] == 50.0  # the expert walks exactly the 50 actions it has left
    assert res["rows"]["ShortestPath+VQA"]["T30"]["episodes"] == len(test)
    assert any("T-50" in n and "left out" in n for n in res["notes"])
    for row in res["rows"].values():
        for c in row.values():
            assert {"d_0", "d_goal_center", "spawns_skipped"} <= set(c)
            assert c["d_goal_center"] > 0  # the centre lies inside the object
    sp = res["rows"]["ShortestPath+VQA"]["T10"]
    assert sp["d_T"] == 0.0 and sp["d_0"] == pytest.approx(sp["d_delta"])


def test_gae_matches_the_recursion_and_ignores_padding():
    import torch

    from eqa.train.ppo import gae

    rewards = torch.tensor([[0.0, 1.0, 2.0, 0.0], [0.5, 0.0, 0.0, 0.0]])
    values = torch.tensor([[0.1, 0.2, 0.3, 9.0], [0.4, 9.0, 9.0, 9.0]])
    own = torch.tensor([[False, True, True, False], [True, False, False, False]])
    adv, ret = gae(rewards, values, own, gamma=0.9, lam=0.8)
    # Episode 0: own steps 1 and 2, terminal after 2 (value 0 beyond).
    d2 = 2.0 - 0.3
    d1 = 1.0 + 0.9 * 0.3 - 0.2
    assert adv[0, 2].item() == pytest.approx(d2)
    assert adv[0, 1].item() == pytest.approx(d1 + 0.9 * 0.8 * d2)
    assert adv[0, 0].item() == 0 and adv[0, 3].item() == 0  # warm-up and padding
    assert adv[1, 0].item() == pytest.approx(0.5 - 0.4)
    assert torch.allclose(ret[own], (adv + values)[own])


def test_rl_rollouts_come_back_in_job_order_whatever_the_workers(tiny, tiny_run):
    """run_jobs deals the largest job first to the next free worker; results keep job order."""
    from eqa.data.format import load_dataset
    from eqa.rollout.episodes import HouseJob, job_cost, run_jobs, run_pool

    d = load_dataset(tiny)
    jobs = [
        HouseJob(h, [q["id"] for q in d["questions"][h]][:n], [sp], ["Random", "Forward-only"],
                 seed=k, repeats=2)
        for k, (h, n, sp) in enumerate(
            (h, n, sp) for h in sorted(d["splits"]["train"])[:2]
            for n, sp in ((1, "T10"), (3, "T50")))
    ]  # fmt: skip
    assert job_cost(jobs[1]) > job_cost(jobs[0])  # the second job is dealt first
    runs = []
    for workers in (1, 2):
        with run_pool(tiny_run, tiny, {}, workers=workers) as pool:
            runs.append([(e.question, e.spawn, e.row, e.actions) for e in run_jobs(pool, jobs, {})])
    assert runs[0] == runs[1]
    expected = [(q, j.spawns[0], r) for j in jobs for q in j.questions for r in j.rows
                for _ in range(j.repeats)]  # fmt: skip
    assert [x[:3] for x in runs[0]] == expected


def test_ppo_names_the_answerer_it_needs(tiny, tiny_run):
    from eqa.train.common import make_config
    from eqa.train.ppo import PPOConfig, train_ppo

    with pytest.raises(ValueError, match="vqa or vqa-nav"):
        train_ppo(make_config(PPOConfig, "tiny", "ppo", answerer="oracle"), tiny, tiny_run)
    with pytest.raises(FileNotFoundError, match="vqa-nav.pt: missing; run `eqa train vqa-nav"):
        train_ppo(make_config(PPOConfig, "tiny", "ppo", answerer="vqa-nav"), tiny, tiny_run)


def test_update_reruns_some_rows_of_a_table_and_keeps_the_others(
    tiny, tiny_run, tmp_path, monkeypatch
):
    from eqa.evaluate.nav import eval_nav, read_table, update_rows, write_results

    rows = ["Random", "Forward-only", "Question-only"]
    old = eval_nav(tiny, tiny_run, "test", rows=rows, workers=1)
    # Another seed changes the Random row only: the table made whole with it is what an
    # update of that row must give, cell for cell, the paired differences included.
    whole = eval_nav(tiny, tiny_run, "test", rows=rows, workers=1, seed=1)
    assert whole["rows"]["Random"] != old["rows"]["Random"]
    merged = update_rows(old, whole, ["Random"])
    plain = json.loads(json.dumps(whole, default=float))
    assert merged["rows"] == plain["rows"] and merged["by_type"] == plain["by_type"]
    assert list(merged["rows"]) == list(old["rows"])  # the table's order
    assert list(merged["by_type"]) == list(old["by_type"])
    assert merged["updated"][0]["rows"] == ["Random"] and "--update" in merged["notes"][-1]
    assert merged["seconds"] == old["seconds"]  # the first run's cost stays
    # A partner that does not come out as it was, or another run's table, is refused.
    bad = json.loads(json.dumps(whole, default=float))
    bad["rows"]["Forward-only"]["T10"]["accuracy"] += 0.01
    with pytest.raises(ValueError, match="Forward-only did not come out"):
        update_rows(old, bad, ["Random"])
    with pytest.raises(ValueError, match="split"):
        update_rows(old, {**whole, "split": "val"}, ["Random"])
    # A paired baseline the table lacks would change every row's paired cells: refused.
    with pytest.raises(ValueError, match="no Question-only row"):
        update_rows(eval_nav(tiny, tiny_run, "test", rows=["Random"], workers=1), whole,
                    ["Question-only"])  # fmt: skip
    # From the command line: the rows to run again, the table's folder and --update; the
    # partners are added by themselves and the table keeps its other rows.
    out = tmp_path / "table"
    write_results(old, out)
    runner = CliRunner()
    base = ["eval", "nav", "--data", str(tiny), "--ckpt", str(tiny_run), "--workers", "1"]
    r = runner.invoke(app, [*base, "--row", "Random", "--out", str(out), "--update"])
    assert r.exit_code == 0, r.output
    table = read_table(out / "table.json")
    assert table["rows"] == json.loads(json.dumps(old["rows"], default=float))
    assert table["updated"][0]["rows"] == ["Random"] and "--update" in table["notes"][-1]
    assert "run again by `eqa eval nav --update`" in (out / "table.md").read_text()
    # Refused (a partner that no longer matches): the table is left as it was, byte for byte.
    bad = read_table(out / "table.json")
    bad["rows"]["Forward-only"]["T10"]["d_T"] += 1.0
    write_results(bad, out)
    before = (out / "table.json").read_bytes()
    r = runner.invoke(app, [*base, "--row", "Random", "--out", str(out), "--update"])
    assert r.exit_code == 2 and "Forward-only did not come out" in r.output
    assert (out / "table.json").read_bytes() == before
    # A flag the table was not made with is refused before anything runs.
    import eqa.evaluate.nav as nav_module

    monkeypatch.setattr(nav_module, "eval_nav", lambda *a, **k: pytest.fail("it ran"))
    r = runner.invoke(app, [*base, "--row", "Random", "--out", str(out), "--update",
                            "--colour-answerer"])  # fmt: skip
    assert r.exit_code == 2 and "answerers is" in r.output and "answerer flags" in r.output
    assert (out / "table.json").read_bytes() == before
    r = runner.invoke(app, [*base, "--row", "Random", "--update"])  # no table to update
    assert r.exit_code == 2 and "--out DIR holding its table.json" in r.output
    (out / "table.json").write_text("{not json")
    r = runner.invoke(app, [*base, "--row", "Random", "--out", str(out), "--update"])
    assert r.exit_code == 2 and "not a table.json" in r.output
