"""``eqa eval nav``: the paper's main table (navigation and answering at T-10, T-30, T-50).

Every test question's agent is spawned 10, 30 and 50 actions before the end of its expert path
and run by each navigator for at most 100 actions (:mod:`eqa.rollout.episodes`); the frozen VQA
model answers from its last 5 frames. Metrics per row and spawn (REFERENCE.md, "Metrics"):

- ``d_0``, ``d_T``, ``d_delta`` (= d_0 - d_T), ``d_min``: geodesic metres to the target region
  (the dataset's target margin around the object, in its room);
- ``d_goal_center``: at the end, geodesic metres to the object's centre (habitat's
  DistanceToGoal; never 0);
- ``r_T`` / ``r_e``: share of episodes ending in / ever entering the target's room;
- ``stop``: share where the agent chose stop before the action limit;
- ``visible`` (a diagnostic): share of object questions whose target object covers at least 1%
  of the pixels of one of the 5 frames the answerer sees (the semantic render), so that a row
  that gets there but does not look is told apart from one that does not get there;
- ``mean_rank`` and ``accuracy`` of the true answer (ties do not count against it);
- ``paired`` (where the table has the baseline): per baseline (Forward-only, Question-only), the
  row's accuracy and d_T less the baseline's on the same questions from the same spawn, with a
  95% bootstrap interval of that per-question difference. Two rows whose own intervals overlap
  may still differ: the paired interval is the test of "this row beats walking forward".

The Question-only row does not move (it stops where it is spawned) and answers with the
question-only model (``blind.pt``, ``eqa train vqa --model blind``), which sees no frame: a
navigator's answers beat it only where looking around pays at all. It keeps that model with
``--nav-answerer``, as ShortestPath+VQA keeps the paper's VQA, and is left out when the run has
no ``blind.pt``.

The HumanNav row replays the finished episodes people drove in ``eqa web`` (``DATA/demos.sqlite``,
:mod:`eqa.data.demos`) through the same runner; its cells add ``n`` (episodes), ``operators``
and ``human_accuracy`` (the people's own answers, beside the VQA's ``accuracy`` from their frames).

A question whose expert path is shorter than k has no T-k episode: it is left out of that
column and counted in ``spawns_skipped``.

Given a folder to resume in (``eqa eval nav --out``, ``eqa reproduce``), every house's episodes
are kept in its ``.table_episodes/`` as they end (:class:`~eqa.fileio.JobStore`, keyed by the
dataset, the split and the checkpoints' bytes; each house's file is read back only for the same
questions, rows and seed), so an interrupted table starts again from the houses it had not
finished; the folder is removed once the table is made. HumanNav's replays always run.
"""

from __future__ import annotations

import json
import time
from contextlib import closing
from pathlib import Path
from typing import Any

import numpy as np

from eqa.data.demos import Demonstration, read_demonstrations
from eqa.data.format import load_dataset, target_margin
from eqa.fileio import JobStore, atomic_write_text, file_digest
from eqa.metrics import bootstrap_ci
from eqa.models.checkpoint import (
    SHIPPED,
    load_answerer,
    load_encoder,
    load_navigator,
    load_perception,
)
from eqa.models.cnn import Encoder
from eqa.parallel import default_workers, imap
from eqa.progress import silent
from eqa.rollout import answer_stop
from eqa.rollout.agents import QUESTION_ONLY
from eqa.rollout.answer_stop import ANSWER_STOP_ROWS
from eqa.rollout.colour import cache_key as colour_cache_key
from eqa.rollout.colour import object_colours
from eqa.rollout.episodes import VISIBLE_SHARE, Episode, HouseJob, RolloutWorker
from eqa.rollout.look import LOOK_SUFFIX
from eqa.rollout.modular import MODULAR_ROWS, PERCEPTION_CKPT
from eqa.rollout.relation import cache_key as relation_cache_key

SPAWNS = ("T10", "T30", "T50")
LEARNED = {
    "Reactive": "nav_reactive.pt",
    "LSTM": "nav_lstm.pt",
    "Reactive+Q": "nav_reactive-q.pt",
    "LSTM+Q": "nav_lstm-q.pt",
    "PACMAN+Q": "nav_pacman.pt",
    "PACMAN-RL+Q": "nav_pacman-rl.pt",
    "LSTM+Q-DAgger": "nav_lstm-q-dagger.pt",
    "LSTM+Q-PPO": "nav_lstm-q-ppo.pt",
    # LSTM+Q-PPO that, once it stops, turns to face what its perception network takes for the
    # question's object (and walks up to it): eqa.rollout.look, docs/NAVIGATION.md item 6.
    "LSTM+Q-PPO+Look": "nav_lstm-q-ppo.pt",
}
BASELINES = ("Forward-only", "Random", QUESTION_ONLY, "ShortestPath+VQA")
# The answer-stop rows run only when asked for (--row): docs/NAVIGATION.md item 27.
ROWS = (*LEARNED, *MODULAR_ROWS, *ANSWER_STOP_ROWS, *BASELINES, "HumanNav")
METRICS = ("d_0", "d_T", "d_delta", "d_min", "d_goal_center", "r_T", "r_e", "stop",
           "visible", "mean_rank", "accuracy")  # fmt: skip
CI_METRICS = ("d_T", "d_delta", "visible", "mean_rank", "accuracy")
PAIRED_BASELINES = ("Forward-only", QUESTION_ONLY)  # rows compared question by question
PAIRED_METRICS = ("accuracy", "d_T")
HUMAN_DB = "demos.sqlite"
NAV_ANSWERER = "vqa-nav.pt"  # answers for the navigating rows with --nav-answerer
TABLE_EPISODES = ".table_episodes"  # in a resume folder: finished houses' episodes
BLIND = "blind.pt"  # the Question-only row's answerer

# The paper's Table 1 (Das et al. 2018), T-10 / T-30 / T-50; None where it has no entry.
PAPER: dict[str, dict[str, tuple]] = {
    "Reactive": {"d_T": (2.09, 2.72, 3.14), "d_delta": (-1.44, -1.09, -0.31),
                 "d_min": (0.29, 1.01, 1.82), "r_T": (.50, .49, .47), "r_e": (.52, .53, .48),
                 "stop": (None,) * 3, "mean_rank": (3.18, 3.56, 3.31)},
    "LSTM": {"d_T": (1.75, 2.37, 2.90), "d_delta": (-1.10, -0.74, -0.07),
             "d_min": (0.34, 1.06, 2.05), "r_T": (.55, .53, .44), "r_e": (.59, .57, .50),
             "stop": (.80, .75, .80), "mean_rank": (3.35, 3.07, 3.55)},
    "Reactive+Q": {"d_T": (1.58, 2.27, 2.89), "d_delta": (-0.94, -0.63, -0.06),
                   "d_min": (0.31, 1.09, 1.96), "r_T": (.52, .51, .45), "r_e": (.55, .57, .54),
                   "stop": (None,) * 3, "mean_rank": (3.17, 3.54, 3.37)},
    "LSTM+Q": {"d_T": (1.13, 2.23, 2.89), "d_delta": (-0.48, -0.59, -0.06),
               "d_min": (0.28, 0.97, 1.91), "r_T": (.63, .53, .45), "r_e": (.64, .59, .54),
               "stop": (.80, .71, .68), "mean_rank": (3.11, 3.39, 3.31)},
    "PACMAN+Q": {"d_T": (0.46, 1.50, 2.74), "d_delta": (0.16, 0.15, 0.12),
                 "d_min": (0.42, 1.42, 2.63), "r_T": (.58, .54, .45), "r_e": (.60, .56, .46),
                 "stop": (1.0, 1.0, 1.0), "mean_rank": (3.09, 3.13, 3.25)},
    "PACMAN-RL+Q": {"d_T": (1.67, 2.19, 2.86), "d_delta": (-1.05, -0.52, 0.01),
                    "d_min": (0.24, 0.93, 1.94), "r_T": (.57, .56, .45), "r_e": (.65, .62, .52),
                    "stop": (.32, .32, .24), "mean_rank": (3.13, 2.99, 3.22)},
    "HumanNav": {"d_T": (0.81, 0.81, 0.81), "d_delta": (0.44, 1.62, 2.85),
                 "d_min": (0.33, 0.33, 0.33), "r_T": (.86, .86, .86), "r_e": (.87, .89, .89),
                 "stop": (None,) * 3, "mean_rank": (None,) * 3},
    "ShortestPath+VQA": {"d_T": (None,) * 3, "d_delta": (0.85, 2.78, 4.86),
                         "d_min": (None,) * 3, "r_T": (None,) * 3, "r_e": (None,) * 3,
                         "stop": (None,) * 3, "mean_rank": (3.21, 3.21, 3.21)},
}  # fmt: skip


def episode_metrics(e: Episode) -> dict[str, float]:
    """The paper's metrics of one episode."""
    d = np.asarray(e.distances, dtype=float)
    d[~np.isfinite(d)] = np.nan
    rank = 1 + int((e.scores > e.scores[e.answer]).sum()) if e.scores is not None else np.nan
    return {
        "d_0": float(d[0]),
        "d_T": float(d[-1]),
        "d_delta": float(d[0] - d[-1]),
        "d_min": float(np.nanmin(d)) if np.isfinite(d).any() else np.nan,
        "d_goal_center": float(e.goal_distance) if np.isfinite(e.goal_distance) else np.nan,
        "r_T": float(e.rooms[-1] == e.target_room),
        "r_e": float(any(r == e.target_room for r in e.rooms)),
        "stop": float(e.stopped),
        # Object questions only: the target covers >= 1% of one of the answer frames.
        "visible": float(e.visible >= VISIBLE_SHARE) if np.isfinite(e.visible) else np.nan,
        "mean_rank": float(rank),
        "accuracy": float(rank == 1),
        "actions": float(len(e.actions)),
    }


def aggregate(episodes: list[Episode], types: dict[str, str]) -> dict[str, Any]:
    """Mean metrics (and 95% bootstrap intervals) per row and spawn, and per question type."""
    groups: dict[tuple, list[dict]] = {}
    by_question: dict[tuple[str, str], dict[str, dict]] = {}  # (row, spawn) -> question -> m
    for e in episodes:
        m = episode_metrics(e)
        groups.setdefault((e.row, e.spawn), []).append(m)
        groups.setdefault((e.row, e.spawn, types[e.question]), []).append(m)
        if e.row != "HumanNav":  # people drove a few questions, some twice: not paired
            by_question.setdefault((e.row, e.spawn), {})[e.question] = m
    rows: dict[str, Any] = {}
    by_type: dict[str, Any] = {}
    for key, ms in sorted(groups.items()):
        table = {k: np.array([m[k] for m in ms]) for k in ms[0]}
        cell = {k: float(np.nanmean(v)) for k, v in table.items()}
        cell["episodes"] = len(ms)
        if len(key) == 2:
            cell["ci95"] = {k: bootstrap_ci(table[k][np.isfinite(table[k])]) for k in CI_METRICS}
            rows.setdefault(key[0], {})[key[1]] = cell
        else:
            by_type.setdefault(key[0], {}).setdefault(key[2], {})[key[1]] = cell
    order = {r: k for k, r in enumerate(ROWS)}
    rows = dict(sorted(rows.items(), key=lambda kv: order.get(kv[0], len(order))))
    _paired(by_question, rows)
    return {"rows": rows, "by_type": by_type}


def _paired(per: dict[tuple[str, str], dict[str, dict]], rows: dict[str, Any]) -> None:
    """Add each cell's ``paired`` differences from the baselines (see the module docstring).

    ``per``: (row, spawn) -> question -> that episode's :func:`episode_metrics`.
    """
    for (row, sp), mine in per.items():
        paired = {
            base: paired_difference(mine, per[(base, sp)])
            for base in PAIRED_BASELINES
            if base != row and (base, sp) in per
        }
        if paired:
            rows[row][sp]["paired"] = paired


def paired_difference(mine: dict[str, dict], theirs: dict[str, dict]) -> dict[str, Any]:
    """``mine`` less ``theirs`` on their common questions, per metric of PAIRED_METRICS.

    Both map question -> that episode's :func:`episode_metrics`. Returns the mean difference
    of each metric, its 95% bootstrap interval under ``ci95`` and the ``questions`` compared.
    """
    common = [q for q in mine if q in theirs]
    out: dict[str, Any] = {"questions": len(common), "ci95": {}}
    for k in PAIRED_METRICS:
        d = np.array([mine[q][k] - theirs[q][k] for q in common], dtype=float)
        d = d[np.isfinite(d)]
        out[k] = float(d.mean()) if len(d) else float("nan")
        out["ci95"][k] = bootstrap_ci(d)
    return out


def human_replays(data_dir, questions: set[str]) -> list[Demonstration]:
    """The finished human episodes of ``DATA/demos.sqlite`` about ``questions``.

    The web app (``eqa web``) records them (:mod:`eqa.data.demos`); episodes that the test suite
    recorded are never counted. Missing file: no demonstrations.

    Raises:
        DemosFormatError: for a file that is not such a database, or a bad row.
    """
    return [d for d in read_demonstrations(Path(data_dir) / HUMAN_DB) if d.question in questions]


def human_jobs(hid: str, demos: list[Demonstration]) -> list[tuple[HouseJob, dict]]:
    """HumanNav jobs of one house: a job replays at most one episode per (question, spawn).

    Several people (or one person twice) may have driven the same question from the same
    spawn; the k-th of those goes in the k-th job. Each job comes with {(question, spawn): demo}.
    """
    rounds: list[dict[tuple[str, str], Demonstration]] = []
    for d in demos:
        key = (d.question, d.spawn)
        free = next((r for r in rounds if key not in r), None)
        if free is None:
            free = {}
            rounds.append(free)
        free[key] = d
    out = []
    for r in rounds:
        replays = {(q, sp, "HumanNav"): d.actions for (q, sp), d in r.items()}
        questions = sorted({q for q, _ in r})
        spawns = sorted({sp for _, sp in r})
        out.append((HouseJob(hid, questions, spawns, ["HumanNav"], replays=replays), r))
    return out


def nav_kind(row: str) -> str:
    """The navigator a learned row's checkpoint must hold: "pacman-rl" for PACMAN-RL+Q."""
    return LEARNED[row][len("nav_") : -len(".pt")]


def render_size(ckpt_dir) -> int:
    """The frame size (px) the run's encoder was trained at."""
    return load_encoder(Path(ckpt_dir) / "cnn.pt")[1]["config"]["size"]


def answerer_dim(ckpt_dir) -> int:
    """Feature length of the run's encoder (what its answerer reads)."""
    return Encoder.feature_dim(render_size(ckpt_dir))


def resolve_checkpoints(ckpt_dir) -> dict[str, Path]:
    """The run folder's navigator checkpoints that exist, by row name.

    A look row (:data:`~eqa.rollout.look.LOOK_SUFFIX`) also needs the folder's perception
    network.
    """
    ckpt_dir = Path(ckpt_dir)
    perception = (ckpt_dir / PERCEPTION_CKPT).exists()
    return {
        row: ckpt_dir / f
        for row, f in LEARNED.items()
        if (ckpt_dir / f).exists() and (perception or not row.endswith(LOOK_SUFFIX))
    }


def eval_nav(
    data_dir,
    ckpt_dir=None,
    split: str = "test",
    max_questions: int | None = None,
    rows: list[str] | None = None,
    workers: int | None = None,
    seed: int = 0,
    progress=None,
    keep_episodes: bool = False,
    nav_answerer: bool = False,
    resume_dir=None,
    colour_answerer: bool = False,
    relation_answerer: bool = False,
) -> dict[str, Any]:
    """The navigation table for ``split``; see the module docstring.

    ``resume_dir``: keep each finished house's episodes in ``resume_dir/.table_episodes`` and
    take those already there (an interrupted run's) instead of running them again.

    ``keep_episodes`` adds the :class:`Episode` objects under ``"episodes"`` (not JSON).
    ``nav_answerer``: every row but ShortestPath+VQA answers with ``ckpt_dir/vqa-nav.pt`` (the
    VQA fine-tuned on navigators' frames) instead of the paper's ``vqa.pt``.
    ``colour_answerer``: colour questions are answered from the object's pixels that
    ``ckpt_dir/perception.pt`` masks in the answer frames, where it masks enough, else on the
    agent's way (:mod:`eqa.rollout.colour`), for the same rows.
    ``relation_answerer``: preposition questions' scores are weighed by the categories that
    network marks beside the object in the answer frames (:mod:`eqa.rollout.relation`), for
    the same rows.
    """
    ckpt_dir = Path(ckpt_dir) if ckpt_dir is not None else SHIPPED
    dataset = load_dataset(data_dir)
    if split not in dataset["splits"]:
        raise ValueError(f"no split {split!r}; the dataset has {', '.join(dataset['splits'])}")
    navs = resolve_checkpoints(ckpt_dir)
    perception = ckpt_dir / PERCEPTION_CKPT
    modular = [r for r in MODULAR_ROWS if r != "Modular-CNN" or perception.exists()]
    blind = ckpt_dir / BLIND
    baselines = [r for r in BASELINES if r != QUESTION_ONLY or blind.exists()]
    wanted = list(rows) if rows else [*navs, *modular, *baselines, "HumanNav"]
    unknown = [r for r in wanted if r not in ROWS]
    if unknown:
        raise ValueError(f"unknown rows {unknown}; choose from {', '.join(ROWS)}")
    missing = [r for r in wanted if r in LEARNED and r not in navs]
    # A look row's checkpoint is there, its perception network is not.
    if any(r.endswith(LOOK_SUFFIX) and (ckpt_dir / LEARNED[r]).exists() for r in missing):
        raise FileNotFoundError(
            f"{perception}: missing (the look rows' perception network); train it with "
            f"`eqa train perception --run {ckpt_dir}`, or leave those rows out"
        )
    if missing:
        raise FileNotFoundError(
            f"{ckpt_dir}: no checkpoint for {', '.join(missing)} "
            f"({', '.join(LEARNED[r] for r in missing)}); train them with `eqa train nav` / "
            "`eqa train rl`, or leave those rows out"
        )
    own_camera = [r for r in wanted if answer_stop.answer_stop_base(r) == "Modular-CNN"]
    if own_camera or colour_answerer or relation_answerer:
        if not perception.exists():
            what, leave = (
                (f"the {own_camera[0]} row's perception network", "leave that row out")
                if own_camera
                else ("the colour answerer masks the object with it", "leave out --colour-answerer")
                if colour_answerer
                else (
                    "the relation answerer reads the object's neighbours with it",
                    "leave out --relation-answerer",
                )
            )
            raise FileNotFoundError(
                f"{perception}: missing ({what}); train it with `eqa train perception --run "
                f"{ckpt_dir}`, or {leave}"
            )
        load_perception(perception)
    colour_key = None
    if colour_answerer:
        # Fit (or read) the colour reader here, once, before the workers read its cache.
        size = render_size(ckpt_dir)
        object_colours(data_dir, dataset, size)
        colour_key = colour_cache_key(dataset, size)
    if QUESTION_ONLY in wanted:
        if not blind.exists():
            raise FileNotFoundError(
                f"{blind}: missing (the {QUESTION_ONLY} row's answerer); train it with "
                f"`eqa train vqa --model blind --run {ckpt_dir}`, or leave that row out"
            )
        load_answerer(blind, dataset, answerer_dim(ckpt_dir), kind="blind")
    # Every checkpoint says what it is: a file renamed to another row's name is refused here,
    # before any worker starts (nav_lstm.pt copied to nav_pacman.pt is not PACMAN+Q).
    kinds = {r: nav_kind(r) for r in navs if r in wanted}
    for r in kinds:
        load_navigator(navs[r], dataset, kinds[r])
    load_answerer(ckpt_dir / "vqa.pt", dataset, answerer_dim(ckpt_dir), kind="vqa")
    nav_vqa = ckpt_dir / NAV_ANSWERER
    if nav_answerer:
        if not nav_vqa.exists():
            raise FileNotFoundError(
                f"{nav_vqa}: missing; train it with `eqa train vqa-nav --run {ckpt_dir}`, or "
                "leave out --nav-answerer"
            )
        load_answerer(nav_vqa, dataset, answerer_dim(ckpt_dir), kind="vqa-nav")
    qids = [
        q["id"] for h in sorted(dataset["splits"][split]) for q in dataset["questions"].get(h, [])
    ]
    if max_questions is not None:
        qids = qids[:max_questions]
    if not qids:
        raise ValueError(f"split {split!r} has no questions")
    chosen = set(qids)
    types = {q["id"]: q["type"] for qs in dataset["questions"].values() for q in qs}
    demos = human_replays(data_dir, chosen) if "HumanNav" in wanted else []
    notes = []
    run_rows = [r for r in wanted if r != "HumanNav"]
    if "HumanNav" in wanted and not demos:
        notes.append(
            f"HumanNav: no human demonstrations are recorded ({Path(data_dir) / HUMAN_DB})"
        )
    jobs: list[HouseJob] = []
    human: dict[int, dict] = {}  # job index -> {(question, spawn): demonstration}
    for hid in sorted(dataset["splits"][split]):
        qs = [q["id"] for q in dataset["questions"].get(hid, []) if q["id"] in chosen]
        if qs and run_rows:
            jobs.append(HouseJob(hid, qs, list(SPAWNS), run_rows, seed=seed))
        here = set(qs)
        for job, by_key in human_jobs(hid, [d for d in demos if d.question in here]):
            human[len(jobs)] = by_key
            jobs.append(job)
    episodes: list[Episode] = []
    counters = {"rendered": 0, "steps": 0}
    skipped = dict.fromkeys(SPAWNS, 0)
    worker = {
        "data_dir": str(data_dir),
        "cnn_ckpt": str(ckpt_dir / "cnn.pt"),
        "vqa_ckpt": str(ckpt_dir / "vqa.pt"),
        "navigators": {r: str(p) for r, p in navs.items() if r in run_rows},
        "kinds": kinds,
        "nav_vqa_ckpt": str(nav_vqa) if nav_answerer else None,
        "blind_ckpt": str(blind) if QUESTION_ONLY in run_rows else None,
        "colour_answer": colour_answerer,
        "relation_answer": relation_answerer,
    }
    if nav_answerer:
        notes.append(
            f"answers: {NAV_ANSWERER} (the VQA fine-tuned on navigators' frames) for every row "
            "but ShortestPath+VQA, which answers with the paper's vqa.pt"
        )
    for row in (r for r in ANSWER_STOP_ROWS if r in run_rows):
        notes.append(
            f"{row}: {answer_stop.answer_stop_base(row)} that also stops, from its "
            f"{answer_stop.AFTER}th pose on, where the answer it would give there has a "
            f"probability of at least {answer_stop.CONFIDENCE} and is that of the "
            f"{answer_stop.STABLE} poses before (eqa.rollout.answer_stop)"
        )
    if colour_answerer:
        notes.append(
            f"colour questions: answered from the object's pixels that {PERCEPTION_CKPT} masks "
            "in the answer frames, or where they show too few, on the way (eqa.rollout.colour), "
            "for every row but ShortestPath+VQA and Question-only"
        )
    if relation_answerer:
        notes.append(
            f"preposition questions: the answerer's scores weighed by the categories that "
            f"{PERCEPTION_CKPT} marks beside the object in the answer frames "
            "(eqa.rollout.relation), for every row but ShortestPath+VQA and Question-only"
        )
    n_workers = workers or default_workers()
    # HumanNav's replays are not kept: the demonstrations may change between runs.
    store = (
        None
        if resume_dir is None
        else _table_store(
            resume_dir,
            dataset,
            split,
            worker,
            perception,
            colour_key,
            relation_cache_key() if relation_answerer else None,
        )
    )
    stored = [
        store.get(job.house, job) if store is not None and k not in human else None
        for k, job in enumerate(jobs)
    ]
    todo = [job for job, got in zip(jobs, stored, strict=True) if got is None]
    resumed = {"episodes": 0, "steps": 0}  # read back, not run by this call (throughput)
    t0 = time.perf_counter()
    with (
        (progress or silent)("navigation episodes", len(qids)) as adv,
        closing(imap(RolloutWorker.run_house, todo, n_workers, RolloutWorker, **worker)) as run,
    ):
        for k, got in enumerate(stored):
            if got is None:
                eps, c = next(run)
                if store is not None and k not in human:
                    store.put(jobs[k].house, jobs[k], (eps, c))
            else:
                eps, c = got
                resumed["episodes"] += len(eps)
                resumed["steps"] += c["steps"]
            if k in human:
                for e in eps:
                    d = human[k].get((e.question, e.spawn))
                    if d is not None:
                        e.record = {"operator": d.operator, "human_answer": d.answer}
                        episodes.append(e)
                continue
            episodes += eps
            for name in counters:
                counters[name] += c[name]
            for sp, n in c["skipped"].items():
                skipped[sp] += n
            adv(len({e.question for e in eps}))
    seconds = time.perf_counter() - t0
    out = aggregate(episodes, types)
    truth = {q["id"]: q["answer"] for qs in dataset["questions"].values() for q in qs}
    human_cells = out["rows"].get("HumanNav", {})
    for sp, cell in human_cells.items():
        eps = [e for e in episodes if e.row == "HumanNav" and e.spawn == sp]
        cell["n"] = len(eps)
        cell["operators"] = len({e.record["operator"] for e in eps})
        answered = [e for e in eps if e.record["human_answer"] is not None]
        # The people's own answers (the VQA's, from their last frames, are "accuracy").
        cell["human_accuracy"] = (
            float(np.mean([e.record["human_answer"] == truth[e.question] for e in answered]))
            if answered
            else float("nan")
        )
        cell["human_answered"] = len(answered)
    if human_cells:
        notes.append(
            "HumanNav: "
            + "; ".join(
                f"{sp}: {c['n']} episodes by {c['operators']} operators, their own answers "
                f"{format_cell(c['human_accuracy'], True)} right"
                for sp, c in human_cells.items()
            )
        )
    for cells in out["rows"].values():
        for sp, cell in cells.items():
            cell["spawns_skipped"] = skipped.get(sp, 0)
    for sp, n in skipped.items():
        if n:
            notes.append(f"T-{sp[1:]}: {n} of {len(qids)} questions left out (path shorter)")
    out.update(
        spawns_skipped=skipped,
        target_margin_m=target_margin(dataset),
        questions=len(qids),
        split=split,
        checkpoints=str(ckpt_dir),
        answerers=table_answerers(
            QUESTION_ONLY in run_rows, nav_answerer, colour_answerer, relation_answerer
        ),
        notes=notes,
        seconds=round(seconds, 1),
        throughput={
            "episodes_per_s": round((len(episodes) - resumed["episodes"]) / seconds, 2),
            "steps_per_s": round((counters["steps"] - resumed["steps"]) / seconds, 1),
            "frames_rendered": counters["rendered"],
        },
        houses_resumed=len(jobs) - len(todo),
        paper={r: {k: list(v) for k, v in p.items()} for r, p in PAPER.items()},
    )
    if keep_episodes:
        out["episodes"] = episodes
    if store is not None:
        store.remove()  # the table is made: its episodes are not needed again
    return out


def _table_store(
    resume_dir,
    dataset,
    split: str,
    worker: dict,
    perception: Path,
    colour_key: str | None = None,
    relation_key: str | None = None,
) -> JobStore:
    """The :class:`~eqa.fileio.JobStore` of a table's finished houses in ``resume_dir``.

    Its key: the dataset (whose fingerprint pins every house file), the split, the bytes of
    every checkpoint by its role (so that a run folder reached by another path still resumes)
    and, with the colour or relation answerer, its recipe (``colour_key``, ``relation_key``);
    the store adds the package's source (a table interrupted, edited and resumed runs every
    house again).
    """
    roles = {"cnn": worker["cnn_ckpt"], "vqa": worker["vqa_ckpt"]}
    roles |= {f"row {r}": f for r, f in worker["navigators"].items()}
    roles |= {"vqa-nav": worker["nav_vqa_ckpt"], "blind": worker["blind_ckpt"]}
    if perception.exists():
        roles["perception"] = str(perception)
    spec = {
        "dataset": dataset["fingerprint"],
        "split": split,
        "checkpoints": {role: file_digest(f) for role, f in roles.items() if f is not None},
    }
    if colour_key is not None:  # colours read off the object, by this reader
        spec["colour_answer"] = colour_key
    if relation_key is not None:  # preposition scores weighed by the object's neighbours
        spec["relation_answer"] = relation_key
    return JobStore(Path(resume_dir) / TABLE_EPISODES, spec)


def format_cell(v, pct: bool) -> str:
    """A table value: percent for shares, two decimals otherwise, "-" when missing."""
    if v is None or (isinstance(v, float) and not np.isfinite(v)):
        return "-"
    return f"{100 * v:.0f}%" if pct else f"{v:.2f}"


def markdown_table(result: dict[str, Any], with_paper: bool = True) -> str:
    """The paper's layout: one line per row, each metric at T-10 / T-30 / T-50."""
    cols = ("d_0", "d_T", "d_delta", "d_min", "r_T", "r_e", "stop", "visible", "mean_rank",
            "accuracy")  # fmt: skip
    names = {"d_0": "d_0", "d_T": "d_T", "d_delta": "d_Δ", "d_min": "d_min", "r_T": "%r_T",
             "r_e": "%r_e", "stop": "%stop", "visible": "%vis", "mean_rank": "MR",
             "accuracy": "acc"}  # fmt: skip
    pct = {"r_T", "r_e", "stop", "visible", "accuracy"}
    head = "| row | " + " | ".join(f"{names[c]} T-10 / 30 / 50" for c in cols) + " |"
    lines = [head, "|---" * (len(cols) + 1) + "|"]
    for row in ROWS:
        for source in ("ours", "paper") if with_paper else ("ours",):
            if source == "ours":
                cells = result["rows"].get(row)
                if cells is None:
                    continue
                vals = {c: [cells[s][c] if s in cells else None for s in SPAWNS] for c in cols}
                label = row
            else:
                if row not in PAPER:
                    continue
                vals = {c: list(PAPER[row].get(c, (None,) * 3)) for c in cols}
                label = f"*{row} (paper)*"
            parts = [" / ".join(format_cell(v, c in pct) for v in vals[c]) for c in cols]
            lines.append(f"| {label} | " + " | ".join(parts) + " |")
    return "\n".join(lines)


def table_answerers(
    question_only: bool,
    nav_answerer: bool = False,
    colour_answerer: bool = False,
    relation_answerer: bool = False,
) -> dict[str, str]:
    """The ``answerers`` entry of a table with these :func:`eval_nav` options.

    ``question_only``: the table has the Question-only row (answered by the blind model).
    """
    return {
        "ShortestPath+VQA": "vqa.pt",
        **({QUESTION_ONLY: BLIND} if question_only else {}),
        "others": NAV_ANSWERER if nav_answerer else "vqa.pt",
        **({"colour": f"object colours ({PERCEPTION_CKPT})"} if colour_answerer else {}),
        **(
            {"preposition": f"neighbours beside vqa ({PERCEPTION_CKPT})"}
            if relation_answerer
            else {}
        ),
    }


def check_same_run(table: dict[str, Any], run: dict[str, Any]) -> None:
    """Refuse a ``run`` whose split, questions or answerers differ from ``table``'s.

    ``run`` holds any of :data:`SAME_RUN`'s keys: a finished run's table, or (before running,
    so that a forgotten flag does not cost the run) its split and :func:`table_answerers`.

    Raises:
        ValueError: naming the first key that differs and the fix.
    """
    for key in SAME_RUN:
        if key in run and _plain(table.get(key)) != _plain(run[key]):
            raise ValueError(
                f"the new rows come from another run than the table: {key} is "
                f"{run[key]!r} there, {table.get(key)!r} in the table; run `eqa eval nav` "
                "with the table's --data, --ckpt, --split and answerer flags"
            )


def read_table(path) -> dict[str, Any]:
    """A ``table.json`` that :func:`write_results` wrote.

    Raises:
        ValueError: for a file that is not JSON or not such a table.
    """
    try:
        table = json.loads(Path(path).read_text())
    except (OSError, json.JSONDecodeError) as e:
        raise ValueError(f"{path}: not a table.json of `eqa eval nav --out` ({e})") from None
    if not isinstance(table, dict) or not all(
        isinstance(table.get(k), dict) for k in ("rows", "by_type")
    ):
        raise ValueError(f"{path}: not a table.json of `eqa eval nav --out` (no rows)")
    return table


def partner_rows(rows: list[str], table: dict[str, Any]) -> list[str]:
    """The rows to run beside ``rows`` when they replace their cells in ``table``.

    :data:`PAIRED_BASELINES` that ``table`` holds: every row's paired differences are taken
    against them, so they run again and must come out as they were (:func:`update_rows`).
    """
    return [b for b in PAIRED_BASELINES if b in table["rows"] and b not in rows]


# What two tables must share for one to take rows from the other.
# (Not the checkpoint folder's path: a clone elsewhere has another; the partners' exact cells
# check the answerers' checkpoints, and a replaced row may come from a retrained one.)
SAME_RUN = ("split", "questions", "answerers", "target_margin_m", "spawns_skipped")


def update_rows(table: dict[str, Any], new: dict[str, Any], rows: list[str]) -> dict[str, Any]:
    """``table`` with the cells of ``rows`` (and their per-type cells) taken from ``new``.

    ``new`` is a run of ``rows`` and their :func:`partner_rows` on the same split, questions,
    checkpoints and answerers. The partners must reproduce ``table``'s cells exactly (the
    runner is deterministic): then the other rows' paired differences, taken against them,
    still hold, and the new rows' are theirs. A replaced row that is itself a paired
    baseline must come out unchanged too. The result records the update under ``updated`` and
    in its notes; its ``seconds`` and ``throughput`` stay the first run's.

    Raises:
        ValueError: for tables of different runs, a row ``new`` lacks, or a partner whose
            cells differ (then the whole table has to be made again).
    """
    added = [r for r in rows if r in PAIRED_BASELINES and r not in table["rows"]]
    if added:
        raise ValueError(
            f"the table has no {', '.join(added)} row, and every row would be paired against it:"
            " make the whole table again (`eqa eval nav --out DIR` without --update)"
        )
    check_same_run(table, {key: new.get(key) for key in SAME_RUN})
    missing = [r for r in rows if r not in new["rows"]]
    if missing:
        raise ValueError(f"the new run has no row {', '.join(missing)}")
    checked = [*partner_rows(rows, table), *(r for r in rows if r in PAIRED_BASELINES)]
    for base in checked:
        if base not in new["rows"] or _plain(new["rows"][base]) != _plain(table["rows"].get(base)):
            raise ValueError(
                f"{base} did not come out as it is in the table, and every row is paired "
                f"against it: make the whole table again (`eqa eval nav --out DIR` without "
                "--update)"
            )
    out, fresh = _plain(table), _plain(new)
    order = {r: k for k, r in enumerate(ROWS)}
    for part in ("rows", "by_type"):
        merged = {**out[part], **{r: fresh[part][r] for r in rows if r in fresh[part]}}
        # In aggregate()'s order: the rows as ROWS lists them, the per-type cells by name.
        key = (lambda kv: order.get(kv[0], len(order))) if part == "rows" else None
        out[part] = dict(sorted(merged.items(), key=key))
    out.setdefault("updated", []).append(
        {
            "rows": list(rows),
            "checkpoints": new["checkpoints"],
            "seconds": new["seconds"],
            "throughput": new["throughput"],
        }
    )
    notes = out.get("notes", [])
    # Notes that say what a row is or counts: the new run's.
    own = tuple(f"{r}: " for r in rows if r == "HumanNav" or r in ANSWER_STOP_ROWS)
    if own:
        notes = [n for n in notes if not n.startswith(own)]
        notes += [n for n in fresh.get("notes", []) if n.startswith(own)]
    same = (
        f"{', '.join(checked)} came out as before"
        if checked
        else "the table has no paired baseline to check the run against"
    )
    out["notes"] = [
        *notes,
        f"{', '.join(rows)}: run again by `eqa eval nav --update` ({new['seconds']:.0f} s; "
        f"{same}); seconds and throughput are the first run's",
    ]
    return out


def _plain(value):
    """``value`` as JSON gives it back (tuples as lists, numpy floats as floats)."""
    return json.loads(json.dumps(value, default=float))


def write_results(result: dict[str, Any], folder) -> None:
    """``table.md`` (ours beside the paper's) and ``table.json`` in ``folder``, atomically."""
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    atomic_write_text(folder / "table.json", json.dumps(result, indent=1, default=float))
    md = [
        f"# Navigation and answering, {result['split']} split ({result['questions']} questions)",
        "",
        "Each cell: T-10 / T-30 / T-50. Paper rows: Das et al. 2018, Table 1.",
        "",
        markdown_table(result),
        "",
        *[f"- {n}" for n in result.get("notes", [])],
    ]
    atomic_write_text(folder / "table.md", "\n".join(md) + "\n")
