"""Load on the web app: concurrent operators over loopback, and a crash in the middle.

:func:`drive_many` runs ``operators`` threads, each starting an episode and sending
``actions`` actions (forward / left / right, never stop, so the action limit ends it), and
records every reply's latency and status, and per episode how many actions were acknowledged.
:func:`bench_web` (``eqa bench web``) starts ``eqa web`` in a subprocess, kills it with SIGKILL
half-way, checks that every acknowledged action is in ``demos.sqlite``, restarts it and lets the
operators finish their episodes where they were.
"""

from __future__ import annotations

import os
import re
import shutil
import signal
import sqlite3
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path
from typing import Any

import httpx
import numpy as np

MOVES = ("forward", "left", "right")


class Server:
    """``eqa web`` in a subprocess on a free loopback port."""

    def __init__(self, data: Path, test_mode: bool = True, timeout: float = 180.0):
        """Start it and wait until it answers (building nothing: ``data`` must exist)."""
        cmd = [sys.executable, "-m", "eqa.cli.main", "web", "--data", str(data), "--port", "0"]
        if test_mode:
            cmd.append("--test-mode")
        self.proc = subprocess.Popen(
            cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
            env={**os.environ, "PYTHONUNBUFFERED": "1"},
        )  # fmt: skip
        deadline = time.monotonic() + timeout
        line = ""
        assert self.proc.stdout is not None
        while time.monotonic() < deadline:
            line = self.proc.stdout.readline()
            if not line and self.proc.poll() is not None:
                err = self.proc.stderr.read() if self.proc.stderr else ""
                raise RuntimeError(f"eqa web exited ({self.proc.returncode}): {err[-2000:]}")
            m = re.search(r"http://127\.0\.0\.1:(\d+)/", line)
            if m:
                self.url = f"http://127.0.0.1:{m.group(1)}"
                break
        else:
            self.kill()
            raise RuntimeError("eqa web did not print its URL in time")
        while time.monotonic() < deadline:  # the socket is bound; wait for the app
            try:
                if httpx.get(self.url + "/api/rows", timeout=5).status_code == 200:
                    return
            except httpx.HTTPError:
                time.sleep(0.2)
        self.kill()
        raise RuntimeError("eqa web did not answer in time")

    def kill(self) -> None:
        """SIGKILL: no shutdown handler runs."""
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGKILL)
        self.proc.wait()

    def stop(self) -> None:
        """SIGTERM, then SIGKILL if it lingers."""
        if self.proc.poll() is None:
            self.proc.terminate()
            try:
                self.proc.wait(20)
            except subprocess.TimeoutExpired:
                self.kill()


def drive_many(
    url: str,
    operators: int,
    actions: int,
    episodes: dict[str, dict] | None = None,
    stop_event: threading.Event | None = None,
    seed: int = 0,
) -> dict[str, Any]:
    """``operators`` concurrent people each driving one episode for ``actions`` actions.

    ``episodes``: continue these ({operator: {"episode_id", "token"}}) instead of starting new
    ones. ``stop_event`` ends every operator's loop early (the server is about to die).
    """
    lock = threading.Lock()
    latencies: list[float] = []
    statuses: dict[int, int] = {}
    acked: dict[str, int] = {}
    errors: list[str] = []
    eps = dict(episodes or {})

    def operator(k: int) -> None:
        name = f"load-{k:02d}"
        rng = np.random.default_rng([seed, k])
        with httpx.Client(base_url=url, timeout=60) as c:
            try:
                if name not in eps:
                    r = c.post("/api/episodes", json={"operator": name, "split": "test"})
                    r.raise_for_status()
                    with lock:
                        eps[name] = {
                            "episode_id": r.json()["episode_id"],
                            "token": r.json()["token"],
                        }
                ep = eps[name]
                head = {"Authorization": f"Bearer {ep['token']}"}
                for _ in range(actions):
                    if stop_event is not None and stop_event.is_set():
                        return
                    t0 = time.perf_counter()
                    r = c.post(f"/api/episodes/{ep['episode_id']}/act", headers=head,
                               json={"action": MOVES[int(rng.integers(3))]})  # fmt: skip
                    dt = time.perf_counter() - t0
                    with lock:
                        statuses[r.status_code] = statuses.get(r.status_code, 0) + 1
                        if r.status_code == 200:
                            latencies.append(dt)
                            acked[ep["episode_id"]] = acked.get(ep["episode_id"], 0) + 1
                    if r.status_code != 200 or r.json()["done"]:
                        return
            except httpx.HTTPError as e:  # the server died under us: expected in the crash run
                with lock:
                    errors.append(f"{name}: {type(e).__name__}")

    threads = [threading.Thread(target=operator, args=(k,)) for k in range(operators)]
    t0 = time.perf_counter()
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    lat = np.array(latencies) * 1000
    return {
        "seconds": time.perf_counter() - t0,
        "episodes": eps,
        "acked": acked,
        "statuses": statuses,
        "errors": errors,
        "latency_ms": {
            "p50": float(np.percentile(lat, 50)) if len(lat) else None,
            "p95": float(np.percentile(lat, 95)) if len(lat) else None,
        },
        "actions": len(latencies),
    }


def recorded_actions(db: Path) -> dict[str, int]:
    """Actions per episode in a demonstrations file (read-only)."""
    con = sqlite3.connect(f"file:{db}?mode=ro", uri=True)
    try:
        return dict(con.execute("SELECT episode, COUNT(*) FROM actions GROUP BY episode"))
    finally:
        con.close()


def bench_web(data: Path, operators: int = 20, actions: int = 100) -> dict[str, Any]:
    """The load benchmark with a SIGKILL half-way (see the module docstring)."""
    with tempfile.TemporaryDirectory() as tmp:
        work = Path(tmp) / "data"
        shutil.copytree(data, work, ignore=shutil.ignore_patterns("demos.sqlite*", "cache"))
        server = Server(work)
        try:
            full = drive_many(server.url, operators, actions)
        finally:
            server.stop()
        (work / "demos.sqlite").unlink()
        for extra in ("demos.sqlite-wal", "demos.sqlite-shm"):
            (work / extra).unlink(missing_ok=True)
        server = Server(work)
        stop = threading.Event()
        killer = threading.Timer(full["seconds"] / 2, lambda: (stop.set(), server.kill()))
        killer.start()
        crashed = drive_many(server.url, operators, actions, stop_event=stop, seed=1)
        killer.join()
        server.kill()
        on_disk = recorded_actions(work / "demos.sqlite")
        lost = sum(max(0, n - on_disk.get(e, 0)) for e, n in crashed["acked"].items())
        server = Server(work)
        try:
            rest = drive_many(server.url, operators, actions, episodes=crashed["episodes"], seed=2)
        finally:
            server.stop()
        final = recorded_actions(work / "demos.sqlite")
    return {
        "operators": operators,
        "actions_per_operator": actions,
        "run": {"statuses": full["statuses"], "latency_ms": full["latency_ms"],
                "actions": full["actions"], "seconds": round(full["seconds"], 2),
                "actions_per_s": round(full["actions"] / full["seconds"], 1)},
        "crash": {"acknowledged_before_kill": sum(crashed["acked"].values()),
                  "acknowledged_lost": lost, "statuses": crashed["statuses"]},
        "resume": {"statuses": rest["statuses"], "actions": rest["actions"],
                   "episodes_complete": sum(n == actions for n in final.values())},
    }  # fmt: skip
