"""Smoke runs of the real training and evaluation entry points with tiny budgets."""

import json

import torch
from typer.testing import CliRunner

from eqa.cli.main import app
from eqa.models.checkpoint import load_checkpoint

runner = CliRunner()


def test_train_cnn_vqa_blind_and_evaluate(tiny, tmp_path):
    run = tmp_path / "run"
    r = runner.invoke(
        app, ["train", "cnn", "--data", str(tiny), "--run", str(run), "--preset", "tiny", "--json"]
    )
    assert r.exit_code == 0, r.output
    m = json.loads(r.stdout)
    assert 0.0 <= m["seg_miou"] <= 1.0 and m["depth_abs_error_m"] >= 0
    ck = load_checkpoint(run / "cnn.pt")
    assert ck["config"]["preset"] == "tiny" and len(ck["dataset"]) == 16
    assert (run / "cnn_predictions.png").exists() and (run / "tb_cnn" / "log.txt").exists()
    for model in ("vqa", "blind"):
        r = runner.invoke(
            app,
            [
                "train",
                "vqa",
                "--data",
                str(tiny),
                "--run",
                str(run),
                "--preset",
                "tiny",
                "--model",
                model,
            ],
        )
        assert r.exit_code == 0, r.output
    r = runner.invoke(
        app, ["eval", "vqa", "--data", str(tiny), "--ckpt", str(run), "--split", "test", "--json"]
    )
    assert r.exit_code == 0, r.output
    out = json.loads(r.stdout)
    assert {"accuracy", "mean_rank", "mrr", "by_type", "blind", "questions"} <= set(out)
    assert {"accuracy", "mean_rank"} <= set(out["blind"])
    assert out["questions"] > 0 and 1.0 <= out["mean_rank"]
    lo, hi = out["accuracy_ci95"]
    assert lo <= out["accuracy"] <= hi


def test_training_resumes_from_the_last_epoch(tiny, tmp_path):
    run = tmp_path / "run"
    args = ["train", "cnn", "--data", str(tiny), "--run", str(run), "--preset", "tiny"]
    assert runner.invoke(app, [*args, "--epochs", "1"]).exit_code == 0
    assert load_checkpoint(run / "cnn_last.pt")["epoch"] == 1
    # A longer run with the same config up to epochs resumes: the epoch counter continues.
    r = runner.invoke(app, [*args, "--epochs", "2"])
    assert r.exit_code == 0, r.output
    assert load_checkpoint(run / "cnn_last.pt")["epoch"] == 2


def test_a_cosine_run_of_another_length_is_another_run():
    """Resuming a cosine schedule with more epochs would bend it mid-run: start afresh."""
    from dataclasses import asdict, replace

    from eqa.train.cnn import CNNConfig
    from eqa.train.common import make_config, same_run

    cfg = make_config(CNNConfig, "tiny", "perception")
    assert cfg.cosine
    assert same_run(asdict(cfg), cfg) and not same_run(asdict(cfg), replace(cfg, epochs=9))
    flat = replace(cfg, cosine=False)
    assert same_run(asdict(flat), replace(flat, epochs=9))


def test_a_run_saved_before_a_config_field_existed_resumes():
    """A run interrupted before an upgrade added a field (``init``) is the same run."""
    from dataclasses import asdict, replace

    from eqa.train.cnn import CNNConfig
    from eqa.train.common import make_config, same_run

    cfg = make_config(CNNConfig, "tiny", "perception")
    old = {k: v for k, v in asdict(cfg).items() if k not in ("init", "object_views")}
    assert same_run(old, cfg)
    assert not same_run(old, replace(cfg, init="a/perception.pt"))  # not when it is set now
    assert not same_run(old, replace(cfg, object_views=0.5))


def test_bad_inputs_are_clear_errors(tiny, tmp_path):
    r = runner.invoke(
        app, ["train", "cnn", "--data", str(tiny), "--run", str(tmp_path), "--preset", "huge"]
    )
    said = " ".join(r.output.split())
    assert r.exit_code == 2 and "'huge' is not one of cpu, tiny, paper" in said
    r = runner.invoke(app, ["train", "vqa", "--data", str(tiny), "--run", str(tmp_path / "none")])
    assert r.exit_code == 2 and "eqa train" in r.output


def test_tensorboard_has_the_config_and_train_beside_val(tiny_run):
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator
    from tensorboard.plugins.hparams.plugin_data_pb2 import HParamsPluginData

    for tb in ("tb_vqa", "tb_cnn"):
        acc = EventAccumulator(str(tiny_run / tb))
        acc.Reload()
        tags = acc.Tags()
        start = acc.PluginTagToContent("hparams")["_hparams_/session_start_info"]
        hparams = HParamsPluginData.FromString(start).session_start_info.hparams
        assert {"preset", "lr", "epochs", "seed"} <= set(hparams)
        assert hparams["preset"].string_value == "tiny"
        assert "config/text_summary" in tags["tensors"]
        train = [t for t in tags["scalars"] if t.startswith("train/")]
        val = [t for t in tags["scalars"] if t.startswith("val/")]
        assert train and val
        steps = {tuple(e.step for e in acc.Scalars(t)) for t in train + val}
        assert len(steps) == 1  # every train and val curve has the same steps
    acc = EventAccumulator(str(tiny_run / "tb_vqa"))
    acc.Reload()
    assert {"train/loss", "val/loss", "train/accuracy", "val/accuracy"} <= set(
        acc.Tags()["scalars"]
    )


def test_the_same_seed_trains_the_same_cnn_and_vqa(tiny, tiny_run, tmp_path):
    """`eqa reproduce` promises the same checkpoints for the same seed and config."""
    from eqa.train.cnn import CNNConfig, train_cnn
    from eqa.train.common import make_config
    from eqa.train.vqa import VQAConfig, train_vqa

    run = tmp_path / "again"
    train_cnn(make_config(CNNConfig, "tiny", "cnn"), tiny, run)
    train_vqa(make_config(VQAConfig, "tiny", "vqa", model="vqa"), tiny, run / "cnn.pt", run)
    for name in ("cnn.pt", "vqa.pt"):
        want, got = load_checkpoint(tiny_run / name)["model"], load_checkpoint(run / name)["model"]
        assert want.keys() == got.keys()
        assert all(torch.equal(want[k], got[k]) for k in want), name
    other = tmp_path / "seed1"
    train_cnn(make_config(CNNConfig, "tiny", "cnn", seed=1), tiny, other)
    first = load_checkpoint(tiny_run / "cnn.pt")["model"]
    assert not all(torch.equal(v, load_checkpoint(other / "cnn.pt")["model"][k])
                   for k, v in first.items())  # fmt: skip
