"""The command line as a Unix tool: results on stdout, logs on stderr, versions, completion."""

import json
import os
import subprocess
import sys
from pathlib import Path

import eqa
from eqa.cli import common
from eqa.evaluate.nav import ROWS
from eqa.models.checkpoint import ANSWERERS
from eqa.models.nav import MODELS
from eqa.train.ppo import ANSWERERS as PPO_ANSWERERS

EQA = str(Path(sys.executable).with_name("eqa"))


def run(*args, env=None):
    return subprocess.run([EQA, *args], capture_output=True, text=True, env=env)


def test_tables_go_to_stdout_and_json_alone(tiny):
    r = run("dataset", "stats", str(tiny))
    assert r.returncode == 0, r.stderr
    assert any("location" in line for line in r.stdout.splitlines())  # `... | grep location`
    assert "location" not in r.stderr
    j = run("dataset", "stats", str(tiny), "--json")
    assert json.loads(j.stdout)["questions"] > 0  # nothing but the JSON object on stdout


def test_version():
    r = run("--version")
    assert r.returncode == 0 and r.stdout.strip() == f"eqa {eqa.__version__}"


def test_an_unknown_choice_is_reported_before_anything_else(tmp_path):
    r = run("train", "nav", "--data", str(tmp_path / "missing"), "--model", "pacmann")
    assert r.returncode == 2
    assert "--model" in r.stderr and "lstm-q, pacman" in r.stderr and "missing" not in r.stderr
    r = run("eval", "nav", "--data", str(tmp_path), "--row", "LSTM+Q", "--row", "Oracle")
    assert r.returncode == 2 and "'Oracle' is not one of" in r.stderr


def test_shell_completion_offers_the_choices():
    def complete(words):
        env = {**os.environ, "_EQA_COMPLETE": "complete_bash", "COMP_WORDS": words,
               "COMP_CWORD": str(len(words.split()) - 1)}  # fmt: skip
        return run(env=env).stdout.split()

    assert complete("eqa train nav --model lstm") == ["lstm", "lstm-q"]
    assert complete("eqa train vqa --preset t") == ["tiny"]
    assert complete("eqa eval nav --split v") == ["val"]
    assert "PACMAN-RL+Q" in complete("eqa eval nav --row PAC")


def test_the_clis_names_are_the_modules_names():
    assert common.NAV_MODELS == MODELS and common.NAV_ROWS == ROWS
    assert common.ANSWER_MODELS == ANSWERERS and common.PPO_ANSWERERS == PPO_ANSWERERS
    assert set(common.train_presets()) == {"tiny", "cpu", "paper"}
    assert set(common.dataset_presets()) == {"tiny", "eqa-v1", "eqa-v1-x3", "eqa-full", "eqa-10k"}
