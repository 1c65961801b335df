"""Past one machine: a real two-node Ray cluster gives the local bytes; torchrun gives its loss.

The cluster runs in a private network namespace holding only loopback (``unshare -n``, as root:
Ray binds to the machine's interface address, and tests may talk to loopback only); the scenario
itself is tests/ray_scenario.py.
"""

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest
from typer.testing import CliRunner

from eqa.cli.main import app

HERE = Path(__file__).parent
runner = CliRunner()


def _netns() -> bool:
    if shutil.which("unshare") is None or shutil.which("ip") is None:
        return False
    r = subprocess.run(["unshare", "-n", "true"], capture_output=True)
    return r.returncode == 0


needs_netns = pytest.mark.skipif(
    not _netns(), reason="needs `unshare -n` (root) for a private network"
)


def test_without_ray_nothing_imports_it(tmp_path):
    code = (
        "import sys; from eqa.house.generate import write_houses; "
        f"write_houses(0, 3, {str(tmp_path)!r}, workers=2); "
        "assert 'ray' not in sys.modules, 'ray imported'"
    )
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    assert len(list(tmp_path.glob("*.json"))) == 3


@needs_netns
def test_two_node_ray_cluster_gives_the_local_bytes_and_survives_a_lost_node(
    tiny, tiny_run, tmp_path
):
    pytest.importorskip("ray")
    out = tmp_path / "cluster"
    out.mkdir()
    scenario = HERE / "ray_scenario.py"
    cmd = f"ip link set lo up && exec {sys.executable} {scenario} {out} {tiny} {tiny_run}"
    r = subprocess.run(
        ["unshare", "-n", "sh", "-c", cmd], capture_output=True, text=True, timeout=900
    )
    assert r.returncode == 0, r.stdout[-3000:] + r.stderr[-3000:]

    # 1. `dataset build --ray`: the same files, byte for byte, as the local build.
    local = [Path("dataset.json")] + sorted(
        p.relative_to(tiny)
        for d in ("houses", "work")
        for p in (tiny / d).rglob("*")
        if p.is_file() and p.name != ".eqa.lock"  # the lock file names its holder's pid
    )
    for rel in local:
        assert (out / "build" / rel).read_bytes() == (tiny / rel).read_bytes(), rel
    assert "Ray cluster" in (out / "build.log").read_text()

    # 2. `eval nav --ray`: the same table as local processes.
    rows = ["--row", "Forward-only", "--row", "Random", "--row", "ShortestPath+VQA"]
    loc = runner.invoke(app, ["eval", "nav", "--data", str(tiny), "--ckpt", str(tiny_run), *rows,
                              "--json"])  # fmt: skip
    assert loc.exit_code == 0, loc.output
    assert json.loads((out / "eval.json").read_text())["rows"] == json.loads(loc.stdout)["rows"]

    # 3. A failed job raises in its turn, after the results of the jobs before it.
    assert json.loads((out / "in_turn.json").read_text()) == {
        "got": [100],
        "error": "KeyError('job -1 is refused')",
        "actors": 2,
    }

    # 4. A worker node removed mid-build: its job ran again elsewhere, and the bytes are the same.
    killed = json.loads((out / "killed.json").read_text())
    assert killed["nodes_before"] == 2
    assert any("runs again" in m for m in killed["retries"]), killed
    assert (out / "killed" / "dataset.json").read_bytes() == (tiny / "dataset.json").read_bytes()


def test_ray_flag_names_a_missing_cluster(tmp_path):
    pytest.importorskip("ray")
    r = runner.invoke(app, ["houses", "generate", "--n", "3", "--out", str(tmp_path / "h"),
                            "--ray", "127.0.0.1:1"])  # fmt: skip
    assert r.exit_code == 2
    assert "no Ray head node answers at 127.0.0.1:1" in r.output and "ray start --head" in r.output
    assert not (tmp_path / "h").exists()


def _torchrun(*args: str) -> subprocess.CompletedProcess:
    # gloo on loopback only; `--` keeps torchrun's own options from matching eqa's (--run).
    env = {**os.environ, "GLOO_SOCKET_IFNAME": "lo", "OMP_NUM_THREADS": "1"}
    cmd = [str(Path(sys.executable).with_name("torchrun")), "--standalone", "--nproc-per-node",
           "2", "-m", "eqa", "--", *args]  # fmt: skip
    return subprocess.run(cmd, capture_output=True, text=True, env=env, timeout=600)


def test_torchrun_two_ranks_train_like_one_process_with_the_same_global_batch(
    tiny, tiny_run, tmp_path
):
    from eqa.models.checkpoint import load_checkpoint

    one, two = tmp_path / "one", tmp_path / "two"
    for run in (one, two):
        run.mkdir()
        shutil.copy(tiny_run / "cnn.pt", run / "cnn.pt")
    nav = ["train", "nav", "--data", str(tiny), "--preset", "tiny", "--model", "lstm-q"]
    r = runner.invoke(app, [*nav, "--run", str(one)])
    assert r.exit_code == 0, r.output
    r = _torchrun(*nav, "--run", str(two))
    assert r.returncode == 0, r.stderr[-3000:]
    assert r.stdout.count("val loss") == 1  # rank 0 alone reports
    a, b = (load_checkpoint(run / "nav_lstm-q.pt")["metrics"] for run in (one, two))
    assert b["ranks"] == 2
    # Same weights at the start, the same 8-path batches split 4 + 4, gradients averaged: after
    # 12 steps the val loss differs only by how each rank's loss weights its own valid steps.
    assert abs(a["val_loss"] - b["val_loss"]) < 0.02 * a["val_loss"], (a, b)
    # Rank 0 alone wrote the run folder: one log, one TensorBoard run.
    assert len(list((two / "tb_nav_lstm-q").glob("events.out.tfevents.*"))) == 1

    # A second launch resumes from rank 0's last checkpoint: nothing left to train, same result.
    r = _torchrun(*nav, "--run", str(two))
    assert r.returncode == 0, r.stderr[-3000:]
    assert load_checkpoint(two / "nav_lstm-q.pt")["metrics"]["val_loss"] == b["val_loss"]

    # The CNN under torchrun too, from the frames cache the tiny run filled.
    r = _torchrun("train", "cnn", "--data", str(tiny), "--preset", "tiny", "--run", str(two))
    assert r.returncode == 0, r.stderr[-3000:]
    assert load_checkpoint(two / "cnn.pt")["metrics"]["ranks"] == 2
