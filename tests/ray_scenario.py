"""The cluster half of tests/test_scaling.py: run inside a network namespace holding only loopback.

Starts a real two-node Ray cluster on this machine (``ray.cluster_utils.Cluster``: a head and a
worker node, one CPU each, separate raylets), then through it

1. ``eqa dataset build --preset tiny --ray ADDRESS`` into OUT/build (a subprocess, the CLI path),
2. ``eqa eval nav --ray ADDRESS --json`` of the rows that need no navigator into OUT/eval.json,
3. a pool of two actors whose second job fails at once while the first still runs: the first
   job's result comes first, then the failure (OUT/in_turn.json), as with local processes;
4. the same build into OUT/killed, in this process, with the worker node removed (its raylet and
   actors killed) once the expert stage has written its first house.

The test compares what it wrote with local runs. Usage: ``ray_scenario.py OUT DATA CKPT``.
"""

from __future__ import annotations

import json
import logging
import os
import subprocess
import sys
import threading
import time
from pathlib import Path

import ray
from ray.cluster_utils import Cluster

from eqa.data.build import build_dataset
from eqa.data.config import load_config
from eqa.parallel import WorkerPool, use_ray

ROWS = ["--row", "Forward-only", "--row", "Random", "--row", "ShortestPath+VQA"]


class Refuser:
    """Squares a job after ``job`` tenths of a second; refuses a negative one at once."""

    def run(self, job: int) -> int:
        if job < 0:
            raise KeyError(f"job {job} is refused")
        time.sleep(job / 10)
        return job * job


def in_turn() -> dict:
    """What a Ray pool hands out when its job 1 fails while job 0 is still running."""
    got: list = []
    with WorkerPool(2, Refuser) as pool:
        try:
            for r in pool.imap(Refuser.run, [10, -1, 3]):
                got.append(r)
        except KeyError as e:
            return {"got": got, "error": repr(e), "actors": pool.workers}
    return {"got": got, "error": None, "actors": pool.workers}


def eqa(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "eqa.cli.main", *args], capture_output=True, text=True
    )


def main(out: Path, data: Path, ckpt: Path) -> None:
    # Ray starts its workers at niceness 15, as background work; this test's driver waits on them.
    os.environ["RAY_worker_niceness"] = "0"
    cluster = Cluster(
        initialize_head=True,
        head_node_args={"num_cpus": 1, "include_dashboard": False},
    )
    worker = cluster.add_node(num_cpus=1)
    cluster.wait_for_nodes()
    try:
        r = eqa("dataset", "build", "--preset", "tiny", "--out", str(out / "build"),
                "--ray", cluster.address)  # fmt: skip
        (out / "build.log").write_text(r.stdout + r.stderr)
        assert r.returncode == 0, r.stderr
        r = eqa("eval", "nav", "--data", str(data), "--ckpt", str(ckpt), *ROWS, "--json",
                "--ray", cluster.address)  # fmt: skip
        assert r.returncode == 0, r.stderr
        (out / "eval.json").write_text(r.stdout)

        use_ray(cluster.address)
        (out / "in_turn.json").write_text(json.dumps(in_turn()))
        retries: list[str] = []
        handler = logging.Handler()
        handler.emit = lambda record: retries.append(record.getMessage())  # type: ignore
        logging.getLogger("eqa.parallel").addHandler(handler)
        killed = out / "killed"
        done: dict = {}
        build = threading.Thread(
            target=lambda: done.update(build_dataset(load_config("tiny", 0), killed)), daemon=True
        )
        build.start()
        expert = killed / "work" / "expert"
        while build.is_alive() and not (expert.exists() and any(expert.iterdir())):
            time.sleep(0.05)
        nodes = len([n for n in ray.nodes() if n["Alive"]])
        cluster.remove_node(worker)  # kills the node's raylet and the actors on it
        build.join(timeout=300)
        assert done, "the build did not finish after the worker node was removed"
        expert_files = len(list(expert.iterdir()))
        (out / "killed.json").write_text(
            json.dumps({"nodes_before": nodes, "expert_files": expert_files, "retries": retries})
        )
    finally:
        ray.shutdown()
        cluster.shutdown()


if __name__ == "__main__":
    main(*map(Path, sys.argv[1:4]))
