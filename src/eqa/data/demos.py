"""Recorded human demonstrations: ``DATA/demos.sqlite`` (SQLite in WAL mode, schema versioned).

The web app (``eqa web``) writes it, one committed row per acknowledged action, so that a
closed tab, a crashed server or ``kill -9`` loses nothing acknowledged; ``eqa eval nav`` reads the
finished episodes for its HumanNav row. Schema version 2 (docs/FORMATS.md):

- ``meta(key, value)``: ``schema_version`` = "2";
- ``episodes``: one per (operator, question, spawn) handed out: id, the SHA-256 of its bearer
  token, operator pseudonym, question id, spawn (T10 / T30 / T50), split, start / end / answer
  times (Unix seconds), the person's answer, client info, and ``test`` (1 for episodes the test
  suite records: never counted);
- ``actions``: (episode, step) -> action (0 forward, 1 left, 2 right, 3 stop), the pose after it
  (x, y metres, heading index), whether it collided, and its time.

Version 1 files (one table ``demos(question, spawn, actions)``, an action list per (question,
spawn)) are still read.
"""

from __future__ import annotations

import json
import sqlite3
import time
from dataclasses import dataclass
from pathlib import Path

SCHEMA_VERSION = 2
SPAWNS = ("T10", "T30", "T50")

SCHEMA = """
CREATE TABLE IF NOT EXISTS meta (key TEXT PRIMARY KEY, value TEXT NOT NULL);
CREATE TABLE IF NOT EXISTS episodes (
    id TEXT PRIMARY KEY,
    token_sha256 TEXT NOT NULL,
    operator TEXT NOT NULL,
    question TEXT NOT NULL,
    spawn TEXT NOT NULL CHECK (spawn IN ('T10', 'T30', 'T50')),
    split TEXT NOT NULL,
    started REAL NOT NULL,
    ended REAL,
    answer TEXT,
    answered REAL,
    client TEXT NOT NULL DEFAULT '',
    test INTEGER NOT NULL DEFAULT 0
);
CREATE INDEX IF NOT EXISTS episodes_by_task ON episodes (question, spawn);
CREATE INDEX IF NOT EXISTS episodes_by_operator ON episodes (operator);
CREATE TABLE IF NOT EXISTS actions (
    episode TEXT NOT NULL REFERENCES episodes (id),
    step INTEGER NOT NULL CHECK (step >= 0),
    action INTEGER NOT NULL CHECK (action BETWEEN 0 AND 3),
    x REAL NOT NULL,
    y REAL NOT NULL,
    heading INTEGER NOT NULL,
    collision INTEGER NOT NULL,
    t REAL NOT NULL,
    PRIMARY KEY (episode, step)
);
"""


class DemosFormatError(ValueError):
    """``demos.sqlite`` is not a database of demonstrations, or one of its rows is bad."""


@dataclass(frozen=True)
class Demonstration:
    """One finished human episode."""

    episode: str
    operator: str
    question: str
    spawn: str
    actions: list[int]
    answer: str | None  # the person's own answer (None: not given, or a version 1 file)
    test: bool = False  # recorded by the test suite


def connect(path, create: bool = True) -> sqlite3.Connection:
    """Open (or create) a demonstrations database for writing: WAL mode, full sync.

    Raises:
        DemosFormatError: for a file that is not such a database, or of a newer schema.
    """
    path = Path(path)
    if not create and not path.exists():
        raise FileNotFoundError(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    db = sqlite3.connect(path, timeout=30, isolation_level=None, check_same_thread=False)
    try:
        db.execute("PRAGMA journal_mode=WAL")
        db.execute("PRAGMA synchronous=FULL")
        db.execute("PRAGMA foreign_keys=ON")
        tables = {r[0] for r in db.execute("SELECT name FROM sqlite_master WHERE type='table'")}
        if "demos" in tables and "episodes" not in tables:
            raise DemosFormatError(
                f"{path}: a version 1 demonstrations file (table demos); eqa eval nav reads it, "
                "but the web app records into version 2: move it away to record anew"
            )
        db.executescript(SCHEMA)
        db.execute(
            "INSERT OR IGNORE INTO meta (key, value) VALUES ('schema_version', ?)",
            (str(SCHEMA_VERSION),),
        )
        version = db.execute("SELECT value FROM meta WHERE key='schema_version'").fetchone()[0]
    except sqlite3.DatabaseError as e:
        db.close()
        raise DemosFormatError(
            f"{path}: not a database of demonstrations ({e}); move it away to record anew"
        ) from None
    if version != str(SCHEMA_VERSION):
        db.close()
        raise DemosFormatError(
            f"{path}: schema version {version}, this eqa reads version {SCHEMA_VERSION}; "
            "upgrade eqa or record into another file"
        )
    return db


def parse_demo_rows(rows: list, source: str) -> dict[tuple[str, str], list[int]]:
    """Validated version 1 rows ``(question, spawn, actions JSON)`` as {(question, spawn): actions}.

    Raises:
        DemosFormatError: naming the file, the row and the problem.
    """
    out: dict[tuple[str, str], list[int]] = {}
    for k, row in enumerate(rows, 1):

        def bad(problem: str, k=k) -> DemosFormatError:
            return DemosFormatError(f"{source}: demos row {k}: {problem}")

        if not isinstance(row, tuple | list) or len(row) != 3:
            raise bad("must have question, spawn and actions")
        q, spawn, text = row
        if not isinstance(q, str) or not q:
            raise bad(f"question must be a question id, got {q!r}")
        if spawn not in SPAWNS:
            raise bad(f"spawn {spawn!r} is not one of {', '.join(SPAWNS)}")
        if not isinstance(text, str):
            raise bad(f"actions must be a JSON list, got {type(text).__name__}")
        try:
            actions = json.loads(text)
        except json.JSONDecodeError as e:
            raise bad(f"actions are not JSON ({e.msg})") from None
        if not isinstance(actions, list) or not all(
            type(a) is int and 0 <= a <= 3 for a in actions
        ):
            raise bad("actions must be a list of integers 0..3 (forward, left, right, stop)")
        if (q, spawn) in out:
            raise bad(f"a second demonstration of {q} from {spawn}")
        out[(q, spawn)] = actions
    return out


def read_demonstrations(path, include_tests: bool = False) -> list[Demonstration]:
    """The finished episodes of a demonstrations file (either schema version).

    An episode is finished when it ended (stop, or the action limit). Those the test suite
    recorded are left out unless ``include_tests``. A missing file holds none.

    Raises:
        DemosFormatError: for a file that is not such a database, or a bad row.
    """
    path = Path(path)
    if not path.exists():
        return []
    try:
        db = sqlite3.connect(f"file:{path}?mode=ro", uri=True)
        try:
            tables = {r[0] for r in db.execute("SELECT name FROM sqlite_master WHERE type='table'")}
            if "episodes" not in tables:
                rows = db.execute("SELECT question, spawn, actions FROM demos").fetchall()
                return [
                    Demonstration(f"v1:{k}", "", q, s, a, None)
                    for k, ((q, s), a) in enumerate(parse_demo_rows(rows, str(path)).items())
                ]
            eps = db.execute(
                "SELECT id, operator, question, spawn, answer, test FROM episodes "
                "WHERE ended IS NOT NULL AND (test = 0 OR ?) ORDER BY started, id",
                (int(include_tests),),
            ).fetchall()
            acts: dict[str, list[int]] = {}
            for ep, step, a in db.execute(
                "SELECT a.episode, a.step, a.action FROM actions a JOIN episodes e "
                "ON a.episode = e.id WHERE e.ended IS NOT NULL AND (e.test = 0 OR ?) "
                "ORDER BY a.episode, a.step",
                (int(include_tests),),
            ):
                lst = acts.setdefault(ep, [])
                if step != len(lst) or not 0 <= a <= 3:
                    raise DemosFormatError(f"{path}: episode {ep}: bad action row at step {step}")
                lst.append(int(a))
        finally:
            db.close()
    except sqlite3.DatabaseError as e:
        raise DemosFormatError(
            f"{path}: not a database of demonstrations ({e}); move it away to evaluate without it"
        ) from None
    out = []
    for ep, operator, q, spawn, answer, test in eps:
        if spawn not in SPAWNS:
            raise DemosFormatError(f"{path}: episode {ep}: spawn {spawn!r} is not a T-k spawn")
        out.append(Demonstration(ep, operator, q, spawn, acts.get(ep, []), answer, bool(test)))
    return out


def now() -> float:
    """Wall-clock time stored with episodes and actions (Unix seconds)."""
    return time.time()
