"""Smoke runs of navigation training (imitation and RL), the table, and `eqa reproduce`."""

import json
import shutil

from typer.testing import CliRunner

from eqa.cli.main import app
from eqa.evaluate.nav import METRICS, SPAWNS
from eqa.models.checkpoint import load_checkpoint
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
    args = ["eval", "nav", "--data", str(tiny), "--ckpt", str(run), "--json"]
    r = runner.invoke(app, [*args, "--workers", "1"])
    assert r.exit_code == 0, r.output
    out = json.loads(r.stdout)
    rows = {"Reactive", "LSTM", "Reactive+Q", "LSTM+Q", "PACMAN+Q", "PACMAN-RL+Q",
            "Forward-only", "Random", "ShortestPath+VQA"}  # fmt: skip
    assert set(out["rows"]) == rows and out["questions"] > 0
    for row in rows:
        for s in SPAWNS:
            assert set(METRICS) <= set(out["rows"][row][s])
    # The expert ends inside the target region and stops; forward-only never stops.
    for s in SPAWNS:
        assert out["rows"]["ShortestPath+VQA"][s]["d_T"] == 0.0
        assert out["rows"]["ShortestPath+VQA"][s]["stop"] == 1.0
        assert out["rows"]["Forward-only"][s]["stop"] == 0.0
    assert any("no human demonstrations" in n for n in out["notes"])
    # Two worker processes give the same table as one.
    r2 = runner.invoke(app, [*args, "--workers", "2"])
    assert r2.exit_code == 0, r2.output
    assert json.loads(r2.stdout)["rows"] == out["rows"]


def test_eval_nav_names_missing_checkpoints(tiny, tiny_run, tmp_path):
    r = runner.invoke(app, ["eval", "nav", "--data", str(tiny), "--ckpt", str(tiny_run),
                            "--row", "PACMAN+Q"])  # fmt: skip
    assert r.exit_code != 0
    assert "nav_pacman.pt" in r.output and "eqa train nav" in r.output


def test_reproduce_runs_every_stage_and_resumes(tiny, tmp_path):
    out = tmp_path / "results"
    args = ["reproduce", "--preset", "tiny", "--data", str(tiny), "--out", str(out), "--json"]
    r = runner.invoke(app, args)
    assert r.exit_code == 0, r.output
    table = json.loads(r.stdout)
    assert "PACMAN-RL+Q" in table["rows"] and "ShortestPath+VQA" in table["rows"]
    assert (out / "table.md").read_text().startswith("# Navigation and answering")
    assert json.loads((out / "configs.json").read_text())["rl"]["iterations"] == 2
    r = runner.invoke(app, args)
    assert r.exit_code == 0, r.output
    assert "stage cnn: done already" in r.output and "stage rl: done already" in r.output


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
