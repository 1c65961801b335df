"""``eqa reproduce``: every stage from houses to the paper's table, in one resumable command.

Stages, each skipped when its output exists (and each resumable inside, from its own
checkpoints): dataset -> CNN pretraining -> the modular navigator's perception network -> VQA
and blind answerers -> the five imitation navigators -> PACMAN RL fine-tuning -> DAgger on
LSTM+Q -> PPO on LSTM+Q -> the answerer for navigators' frames (``vqa-nav.pt``, which
``eqa eval nav --ckpt OUT/run --nav-answerer`` answers with) -> the table on the test split (the
paper's protocol: one VQA answers every row). The
results folder holds ``data/`` (unless ``--data`` points elsewhere), ``run/`` (checkpoints,
TensorBoard logs), ``configs.json`` (every stage's config), ``stage_seconds.json`` (each
stage's seconds, summed over every invocation that worked on it, so a run resumed after an
interruption still totals its cost from nothing; ``table.json`` repeats them with
``total_seconds``) and ``table.md`` / ``table.json``. The table is made on every call; one cut
off part-way resumes from the houses it finished (``.table_episodes/``).

With ``headline``, a second table follows in ``OUT/headline/``: the README's headline protocol
(``eqa eval nav --colour-answerer --nav-answerer``, colour questions read off the object's
pixels and vqa-nav for the rest; ShortestPath+VQA keeps the paper's VQA) for the rows of
:data:`HEADLINE_ROWS`, the opt-in Modular-CNN+AnswerStop among them. It is its own stage
("headline table"), made on every call and resumable from ``OUT/headline/.table_episodes``.
"""

from __future__ import annotations

import json
import time
from dataclasses import asdict
from pathlib import Path
from typing import Any

from eqa.fileio import atomic_write_text, locked
from eqa.models.nav import MODELS
from eqa.progress import silent

DATASET_PRESET = {"tiny": "tiny", "cpu": "eqa-v1", "paper": "eqa-v1"}
STAGE_SECONDS = "stage_seconds.json"  # in the results folder: {stage: seconds, summed over runs}
HEADLINE = "headline"  # OUT/headline/: the headline protocol's table (``headline=True``)
HEADLINE_ROWS = (
    "Modular-CNN",
    "Modular-CNN+AnswerStop",
    "Forward-only",
    "Question-only",
    "ShortestPath+VQA",
)


@locked("out", "eqa reproduce")
def reproduce(
    preset: str,
    out,
    data=None,
    seed: int = 0,
    houses: int | None = None,
    progress=None,
    log=print,
    headline: bool = False,
) -> dict[str, Any]:
    """Run (or resume) the whole pipeline for a training preset; returns the table's result.

    ``headline``: also the headline protocol's table, in ``OUT/headline/`` (module docstring).
    """
    from eqa.data.build import build_dataset
    from eqa.data.config import load_config
    from eqa.evaluate.nav import TABLE_EPISODES, eval_nav, write_results
    from eqa.train.cnn import CNNConfig, train_cnn
    from eqa.train.common import make_config
    from eqa.train.dagger import DaggerConfig, train_dagger
    from eqa.train.nav import NavConfig, train_nav
    from eqa.train.ppo import PPOConfig, train_ppo
    from eqa.train.rl import RLConfig, train_rl
    from eqa.train.vqa import VQAConfig, train_vqa
    from eqa.train.vqa_nav import VQANavConfig, train_vqa_nav

    if preset not in DATASET_PRESET:
        raise ValueError(f"unknown preset {preset!r}; choose one of {', '.join(DATASET_PRESET)}")
    out = Path(out)
    data = Path(data) if data is not None else out / "data"
    run = out / "run"
    run.mkdir(parents=True, exist_ok=True)
    bar = progress or silent
    # Seconds per stage over every invocation of this folder, an interrupted one's too (not a
    # kill -9's), so that a run resumed across days still says what it cost from nothing.
    times_file = out / STAGE_SECONDS
    timings: dict[str, float] = json.loads(times_file.read_text()) if times_file.exists() else {}
    configs: dict[str, Any] = {"preset": preset, "seed": seed}

    def stage(name: str, done: bool, fn, resumes: bool = True) -> None:
        if done:
            log(f"stage {name}: done already, skipped")
            return
        log(f"stage {name}: running")
        t0 = time.perf_counter()
        before = timings.get(name, 0.0) if resumes else 0.0  # a table made again
        try:
            fn()
        finally:
            timings[name] = round(before + time.perf_counter() - t0, 1)
            atomic_write_text(times_file, json.dumps(timings, indent=1))
        log(f"stage {name}: finished in {timings[name] - before:.0f} s")

    dcfg = load_config(DATASET_PRESET[preset], seed, houses)
    configs["dataset"] = asdict(dcfg)
    stage("dataset", (data / "dataset.json").exists(),
          lambda: build_dataset(dcfg, data, workers=2, progress=bar))  # fmt: skip
    cnn = make_config(CNNConfig, preset, "cnn", seed=seed)
    configs["cnn"] = asdict(cnn)
    stage("cnn", (run / "cnn.pt").exists(), lambda: train_cnn(cnn, data, run, progress=bar))
    pecfg = make_config(CNNConfig, preset, "perception", seed=seed)
    configs["perception"] = asdict(pecfg)
    stage("perception", (run / "perception.pt").exists(),
          lambda: train_cnn(pecfg, data, run, progress=bar, kind="perception"))  # fmt: skip
    for model in ("vqa", "blind"):
        vcfg = make_config(VQAConfig, preset, "vqa", seed=seed, model=model)
        configs[model] = asdict(vcfg)
        stage(model, (run / f"{model}.pt").exists(),
              lambda c=vcfg: train_vqa(c, data, run / "cnn.pt", run, progress=bar))  # fmt: skip
    for model in MODELS:
        ncfg = make_config(NavConfig, preset, "nav", seed=seed, model=model)
        configs[f"nav_{model}"] = asdict(ncfg)
        stage(f"nav {model}", (run / f"nav_{model}.pt").exists(),
              lambda c=ncfg: train_nav(c, data, run, progress=bar))  # fmt: skip
    rcfg = make_config(RLConfig, preset, "rl", seed=seed)
    configs["rl"] = asdict(rcfg)
    stage("rl", (run / "nav_pacman-rl.pt").exists(),
          lambda: train_rl(rcfg, data, run, progress=bar))  # fmt: skip
    dgcfg = make_config(DaggerConfig, preset, "dagger", seed=seed)
    configs["dagger"] = asdict(dgcfg)
    stage("dagger", (run / "nav_lstm-q-dagger.pt").exists(),
          lambda: train_dagger(dgcfg, data, run, progress=bar))  # fmt: skip
    pcfg = make_config(PPOConfig, preset, "ppo", seed=seed)
    configs["ppo"] = asdict(pcfg)
    stage("ppo", (run / "nav_lstm-q-ppo.pt").exists(),
          lambda: train_ppo(pcfg, data, run, progress=bar))  # fmt: skip
    vncfg = make_config(VQANavConfig, preset, "vqa-nav", seed=seed)
    configs["vqa-nav"] = asdict(vncfg)
    stage("vqa-nav", (run / "vqa-nav.pt").exists(),
          lambda: train_vqa_nav(vncfg, data, run, progress=bar))  # fmt: skip
    atomic_write_text(out / "configs.json", json.dumps(configs, indent=1))
    result: dict[str, Any] = {}

    def table() -> None:
        result.update(eval_nav(data, run, "test", seed=seed, progress=bar, resume_dir=out))
        write_results(result, out)

    # The table is made again on every call; it adds to its time only where the last call was
    # cut off in it (its finished houses wait in OUT/.table_episodes).
    stage("table", False, table, resumes=(out / TABLE_EPISODES).exists())
    if headline:
        folder = out / HEADLINE

        def headline_table() -> None:
            res = eval_nav(data, run, "test", rows=list(HEADLINE_ROWS), seed=seed, progress=bar,
                           resume_dir=folder, nav_answerer=True, colour_answerer=True)  # fmt: skip
            write_results(res, folder)

        stage("headline table", False, headline_table, resumes=(folder / TABLE_EPISODES).exists())
    result["stage_seconds"] = timings
    result["total_seconds"] = round(sum(timings.values()), 1)
    log(f"all stages: {result['total_seconds'] / 3600:.2f} hours of work ({STAGE_SECONDS})")
    write_results(result, out)
    return result
