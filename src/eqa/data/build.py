"""Building a dataset: houses -> questions -> filters -> expert paths -> dataset.json.

The filters: uniqueness and the other per-question ones, the entropy filter, the per-house cap,
and the entropy filter once more on the final set (after the cap and the expert stage).

Every stage writes its result per house under ``DIR/work/`` (atomically, tagged with the config's
fingerprint), so an interrupted build resumes where it stopped and a finished stage is never
redone; ``DIR/dataset.json`` is written last. The per-house stages (questions, and expert
paths, the slow one) run in worker processes (one renderer per expert worker), or on a Ray
cluster after :func:`eqa.parallel.use_ray`; results are assembled in house order either way.
"""

from __future__ import annotations

import json
import os
from collections import Counter
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from eqa.data.config import DatasetConfig
from eqa.data.format import assemble, house_digest, save_dataset
from eqa.expert.paths import house_experts
from eqa.expert.viewpoint import VIEW_SIZE
from eqa.fileio import atomic_write_text, locked
from eqa.house.generate import house_filename, write_houses
from eqa.house.model import load_house
from eqa.parallel import imap
from eqa.progress import silent
from eqa.questions.engine import Question, entropy_filter, house_questions
from eqa.sim.render import Renderer


def _read_cache(path: Path, fingerprint: str) -> dict | None:
    try:
        d = json.loads(path.read_text())
    except (OSError, json.JSONDecodeError):
        return None
    return d if d.get("fingerprint") == fingerprint else None


@locked("out", "eqa dataset build")
def build_dataset(
    cfg: DatasetConfig,
    out: str | os.PathLike,
    workers: int = 2,
    progress: Callable[[str, int], Any] | None = None,
) -> dict[str, Any]:
    """Build (or resume) the dataset of ``cfg`` into folder ``out``; returns its summary.

    Args:
        cfg: the build configuration.
        out: output folder: ``houses/``, ``work/`` and ``dataset.json`` go there.
        workers: processes for the expert stage.
        progress: ``progress(description, total)`` returns a context manager yielding
            ``advance(k)``; None for silence.
    """
    out = Path(out)
    bar = progress or silent
    houses_dir = out / "houses"
    with bar("houses", cfg.houses) as advance:
        counts = write_houses(cfg.seed, cfg.houses, houses_dir, workers=workers, progress=advance)
    paths = [houses_dir / house_filename(cfg.seed, i) for i in range(cfg.houses)]
    # Per-house caches are keyed by the config and by the house file they were computed from.
    digests = {p.stem: house_digest(p) for p in paths}

    # 1. Candidate questions per house (~40 ms a house; in the workers, cached for a resume).
    candidates: dict[str, list[Question]] = {}
    removed: Counter = Counter()
    jobs = [(str(p), digests[p.stem]) for p in paths]
    with bar("questions", cfg.houses) as advance:
        for hid, d in imap(QuestionWorker.house, jobs, workers, QuestionWorker, cfg=cfg, out=out):
            candidates[hid] = [Question(**q) for q in d["questions"]]
            removed.update(d["removed"])
            advance(1)

    # 2. Entropy filter over all houses, then at most max_per_type per type and house.
    flat = [q for qs in candidates.values() for q in qs]
    kept, entropy_removed = entropy_filter(flat, cfg.min_entropy, cfg.min_count)
    removed.update(entropy_removed)
    selected = _sample_per_house(kept, cfg)
    removed["per-house cap"] += len(kept) - sum(len(v) for v in selected.values())

    # 3. Expert targets and paths per house, in worker processes.
    jobs = [
        (str(p), digests[p.stem], [q.to_dict() for q in selected.get(p.stem, [])]) for p in paths
    ]
    experts: dict[str, dict] = {}
    with bar("expert paths", len(jobs)) as advance:
        for hid, res in imap(ExpertWorker.house, jobs, workers, ExpertWorker, cfg=cfg, out=out):
            experts[hid] = res
            advance(1)
    for res in experts.values():
        removed.update(r["dropped"] for r in res.values() if "dropped" in r)

    # 4. The entropy filter once more, on the final set: the cap and the expert stage removed
    # questions, so a string that passed over all candidates may fail over what is kept.
    final = [
        q for qs in selected.values() for q in qs if "dropped" not in experts[q.house].get(q.id, {})
    ]
    kept_final, final_removed = entropy_filter(final, cfg.min_entropy, cfg.min_count)
    removed.update({f"{k} (final set)": v for k, v in final_removed.items()})
    keep = {q.id for q in kept_final}
    selected = {h: [q for q in qs if q.id in keep] for h, qs in selected.items()}

    dataset = assemble(cfg, [load_house(p) for p in paths], selected, experts, dict(removed))
    save_dataset(dataset, out / "dataset.json")
    return {**dataset["summary"], "houses_regenerated": counts["regenerated"]}


def _sample_per_house(questions: list[Question], cfg: DatasetConfig) -> dict[str, list[Question]]:
    """At most ``cfg.max_per_type`` questions per (house, type), drawn with the house's seed."""
    groups: dict[tuple[str, str], list[Question]] = {}
    for q in questions:
        groups.setdefault((q.house, q.type), []).append(q)
    out: dict[str, list[Question]] = {}
    for (house, qtype), qs in sorted(groups.items()):
        index = int(house.rsplit("_", 1)[1])
        rng = np.random.default_rng(np.random.SeedSequence([cfg.seed, index, sum(map(ord, qtype))]))
        qs = sorted(qs, key=lambda q: q.id)
        pick = sorted(rng.choice(len(qs), min(len(qs), cfg.max_per_type), replace=False))
        out.setdefault(house, []).extend(qs[i] for i in pick)
    for house in out:
        out[house].sort(key=lambda q: q.id)
    return out


# -- the per-house stages, run in worker processes -----------------------------------------------


class QuestionWorker:
    """Candidate questions of whole houses (the question engine; no renderer)."""

    def __init__(self, cfg: DatasetConfig, out: str | os.PathLike):
        """Work for the build of ``cfg`` into ``out`` (its per-house caches live there)."""
        self.cfg, self.fingerprint, self.out = cfg, cfg.fingerprint(), Path(out)

    def house(self, job: tuple[str, str]) -> tuple[str, dict]:
        """One house's candidate questions and per-filter removals (cached per house)."""
        path, digest = Path(job[0]), job[1]
        cache = self.out / "work" / "questions" / path.name
        key = f"{self.fingerprint}:{digest}"
        d = _read_cache(cache, key)
        if d is None:
            qs, rm = house_questions(load_house(path), self.cfg.question_types, self.cfg.seed)
            d = {"fingerprint": key, "questions": [q.to_dict() for q in qs], "removed": rm}
            atomic_write_text(cache, json.dumps(d))
        return path.stem, d


class ExpertWorker:
    """Targets and expert paths of whole houses, with one renderer for the best views."""

    def __init__(self, cfg: DatasetConfig, out: str | os.PathLike):
        """Work for the build of ``cfg`` into ``out`` (its per-house caches live there)."""
        self.cfg, self.fingerprint, self.out = cfg, cfg.fingerprint(), Path(out)
        self.renderer = Renderer(VIEW_SIZE)

    def close(self) -> None:
        """Release the renderer (its GL context)."""
        self.renderer.release()

    def house(self, job: tuple[str, str, list[dict]]) -> tuple[str, dict]:
        """Targets and paths for one house's selected questions (cached per house)."""
        path, digest, questions = Path(job[0]), job[1], job[2]
        key = f"{self.fingerprint}:{digest}:" + ",".join(q["id"] for q in questions)
        cache = self.out / "work" / "expert" / path.name
        d = _read_cache(cache, key)
        if d is None:
            house = load_house(path)
            qs = [Question(**q) for q in questions]
            results = house_experts(house, qs, self.cfg, self.renderer)
            d = {"fingerprint": key, "results": results}
            atomic_write_text(cache, json.dumps(d))
        return path.stem, d["results"]
