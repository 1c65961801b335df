"""What the bench/modular_*.py scripts share: their options, the constants they patch, the worker.

Imported by the scripts beside it (``python bench/X.py`` puts this folder on ``sys.path``).
"""

from __future__ import annotations

import argparse
import json
import pickle
from pathlib import Path

import numpy as np
import torch

from eqa.evaluate.nav import SPAWNS, episode_metrics
from eqa.models.checkpoint import SHIPPED, load_perception
from eqa.parallel import WorkerPool
from eqa.rollout import modular
from eqa.rollout.episodes import HouseJob, RolloutWorker


def parser(doc: str, houses: str, rows: tuple = modular.MODULAR_ROWS) -> argparse.ArgumentParser:
    """Options --data, --ckpt, --row (one of ``rows``) and --houses (default ``houses``)."""
    ap = argparse.ArgumentParser(description=doc.splitlines()[0])
    ap.add_argument("--data", default="data/eqa-v1")
    ap.add_argument("--ckpt", default=str(SHIPPED), help="folder of cnn.pt, vqa.pt, perception.pt")
    ap.add_argument("--row", choices=rows, default="Modular-True")
    ap.add_argument("--houses", default=houses, help="A:B, a slice of the sorted val houses")
    return ap


def paired_options(ap: argparse.ArgumentParser) -> None:
    """The paired val scripts' options: --data, --houses (all by default), --nav-vqa, --workers."""
    ap.add_argument("--data", default="data/eqa-v1")
    ap.add_argument("--houses", default="0:1000", help="A:B, a slice of the sorted val houses")
    ap.add_argument("--nav-vqa", default=None, help="answer with this vqa-nav.pt instead")
    ap.add_argument("--workers", type=int, default=2)


def one_spawn(ap: argparse.ArgumentParser, spawn: str) -> None:
    """Options --spawn (one of T10 / T30 / T50, default ``spawn``) and --set (see :func:`patch`)."""
    ap.add_argument("--spawn", default=spawn, choices=["T10", "T30", "T50"])
    ap.add_argument("--set", default="{}", help="JSON of constants to patch")


def patch(settings: dict) -> dict:
    """Set constants of eqa.rollout.modular (a ``--set`` JSON object); their values before.

    An unknown name ends the script before anything is set.
    """
    unknown = [k for k in settings if not hasattr(modular, k)]
    if unknown:
        raise SystemExit(f"--set: eqa.rollout.modular has no constant {unknown[0]!r}")
    before = {k: getattr(modular, k) for k in settings}
    for k, v in settings.items():
        setattr(modular, k, v)
    return before


def worker(args: argparse.Namespace, navigators: dict[str, str] | None = None) -> RolloutWorker:
    """One rollout worker on ``args.data`` with ``args.ckpt``'s networks, on one core.

    ``navigators``: checkpoints by row, for learned rows (none by default). Where ``args``
    has ``colour_answerer`` set, the worker answers colours as ``eqa eval nav
    --colour-answerer`` does, with ``args.nav_vqa`` (if any) for the other questions.
    """
    torch.set_num_threads(1)  # one core each: two runs side by side do not fight over both
    ckpt = Path(args.ckpt)
    colours = getattr(args, "colour_answerer", False)  # the script's option, where it has one
    return RolloutWorker(
        args.data,
        str(ckpt / "cnn.pt"),
        str(ckpt / "vqa.pt"),
        navigators or {},
        nav_vqa_ckpt=getattr(args, "nav_vqa", None) if colours else None,
        colour_answer=colours,
    )


def patched_worker(args: argparse.Namespace) -> RolloutWorker:
    """:func:`patch` with ``args.set`` (a JSON object, :func:`one_spawn`), then :func:`worker`."""
    patch(json.loads(args.set))
    return worker(args)


def val_houses(dataset: dict, spec: str) -> list[str]:
    """The houses ``A:B`` of the sorted val split."""
    a, b = map(int, spec.split(":"))
    return sorted(dataset["splits"]["val"])[a:b]


def saved_way(w: RolloutWorker, args: argparse.Namespace, measure):
    """The saved val episodes of ``args.load`` and what ``measure`` makes of their ways.

    For the way-reading scripts (bench/colour_memory.py, bench/vqa_memory.py): returns the
    questions by id, the house of each, the pickle of ``args.load`` (bench/colour_answer.py
    --save's episodes, histograms and nav scores) and ``measure(worker, network, episodes,
    by_id, house_of)`` for them, read back from ``args.way`` or made here with
    ``perception.pt`` (and pickled to ``args.save`` if given).
    """
    ds = w.dataset
    by_id = {q["id"]: q for qs in ds["questions"].values() for q in qs}
    house_of = {q["id"]: h for h, qs in ds["questions"].items() for q in qs}
    with open(args.load, "rb") as f:
        saved = pickle.load(f)
    if args.way:
        with open(args.way, "rb") as f:
            return by_id, house_of, saved, pickle.load(f)
    net = modular.CnnPerception(load_perception(Path(args.ckpt) / modular.PERCEPTION_CKPT), 0.5)
    got = measure(w, net, saved[0], by_id, house_of)
    if args.save:
        with open(args.save, "wb") as f:
            pickle.dump(got, f)
    return by_id, house_of, saved, got


def row_metrics(
    dataset: dict, houses: list[str], worker: dict, rows: list[str], workers: int
) -> dict[tuple[str, str], dict[str, dict]]:
    """Per (row, spawn), each question's episode metrics: ``rows`` and Forward-only on ``houses``.

    Every question of those houses from T-10 / T-30 / T-50, in the lockstep jobs of ``eqa eval
    nav``, on a pool of ``workers`` :class:`RolloutWorker` s made with ``worker``'s arguments.
    """
    qs = dataset["questions"]
    jobs = [
        HouseJob(h, [q["id"] for q in qs[h]], list(SPAWNS), [*rows, "Forward-only"])
        for h in houses if qs.get(h)
    ]  # fmt: skip
    per: dict[tuple[str, str], dict[str, dict]] = {}
    with WorkerPool(workers, RolloutWorker, **worker) as pool:
        for eps, _ in pool.imap(RolloutWorker.run_house, jobs):
            for e in eps:
                per.setdefault((e.row, e.spawn), {})[e.question] = episode_metrics(e)
    return per


def row_summary(metrics) -> dict[str, float]:
    """Means over one row's episodes (:func:`row_metrics` values): accuracy, %stop, %vis and
    %r_T in percent, d_T in metres, actions; NaN cells (no d_T, no visibility) left out."""
    m = list(metrics)
    return {
        "accuracy": 100 * np.mean([x["accuracy"] for x in m]),
        "d_T": np.nanmean([x["d_T"] for x in m]),
        "stop": 100 * np.mean([x["stop"] for x in m]),
        "visible": 100 * np.nanmean([x["visible"] for x in m]),
        "r_T": 100 * np.mean([x["r_T"] for x in m]),
        "actions": np.mean([x["actions"] for x in m]),
    }


def summary_line(name: str, metrics, keys=("stop", "visible", "r_T", "actions")) -> str:
    """``name acc% d_T ...`` for one row, from :func:`row_summary`, with ``keys`` after d_T."""
    r = row_summary(metrics)
    fmt = {"stop": "stop {:.0f}%", "visible": "vis {:.0f}%", "r_T": "r_T {:.0f}%",
           "actions": "actions {:.0f}"}  # fmt: skip
    return " ".join([f"{name} {r['accuracy']:.1f}% d_T {r['d_T']:.2f}"] +
                    [fmt[k].format(r[k]) for k in keys])  # fmt: skip
