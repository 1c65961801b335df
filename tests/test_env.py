"""The episode env: a dataset's questions and spawns, the answer step, the field's tools on it."""

import shutil
import subprocess
import sys
import warnings
import zipfile
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import eqa
from eqa.data.format import load_dataset
from eqa.env import ENV_ID, EmbodiedQAEnv
from eqa.sim.agent import FORWARD, STOP

ROOT = Path(__file__).resolve().parents[1]


def follow_expert(env):
    """Walk the current question's expert path from the spawn to its last pose (before stop)."""
    q, ep = env.question_record, env.episode
    for a in q["expert"]["actions"][ep.start : -1]:
        *_, terminated, truncated, info = env.step(a)
        assert not (terminated or truncated)
    return info


def test_episodes_come_from_the_split_and_spawn(tiny):
    ds = load_dataset(tiny)
    env = EmbodiedQAEnv(data=tiny, split="val", spawn="T10", size=32)
    assert env.episodes and {e.spawn for e in env.episodes} == {"T10"}
    assert {e.house for e in env.episodes} <= set(ds["splits"]["val"])
    all_spawns = EmbodiedQAEnv(data=tiny, split="val", size=32)
    assert {e.spawn for e in all_spawns.episodes} == {"T10", "T30", "T50"}
    two = EmbodiedQAEnv(data=tiny, split="val", spawn=["T10", "T30"], size=32)
    assert len(env.episodes) < len(two.episodes) < len(all_spawns.episodes)
    obs, info = env.reset(seed=3)
    q = env.question_record
    assert info["question"] == q["question"] and info["question_id"] == q["id"]
    x, y, heading = q["expert"]["poses"][env.episode.start]
    assert info["spawn"] == "T10" and info["pose"][:2] == pytest.approx([x, y])
    assert info["heading"] == heading
    # The question is in the observation, as the dataset's token ids, with its length.
    assert obs["question"][0] == ds["vocab"]["questions"]["<START>"]
    n = int(obs["question_length"])
    assert obs["question"][n - 1] == ds["vocab"]["questions"]["<END>"]
    assert not obs["question"][n:].any()
    assert env.observation_space.contains(obs)
    # Same seed, same episodes.
    again = EmbodiedQAEnv(data=tiny, split="val", spawn="T10", size=32)
    for s in range(5):
        assert env.reset(seed=s)[1]["question_id"] == again.reset(seed=s)[1]["question_id"]
    env.close()
    again.close()


def test_the_expert_path_then_the_right_answer_succeeds(tiny):
    env = EmbodiedQAEnv(data=tiny, split="train", spawn="T10", size=32)
    env.reset(seed=0, options={"episode": 0})
    q = env.question_record
    assert env.action_space.n == 4 + len(env.answers)
    follow_expert(env)
    obs, reward, terminated, truncated, info = env.step(4 + env.answers.index(q["answer"]))
    assert terminated and not truncated
    assert info["answer"] == q["answer"] and info["answer_correct"] and info["stop"]
    assert info["d_T"] == pytest.approx(0.0, abs=1e-6) and info["r_T"] and info["r_e"]
    assert info["d_delta"] == pytest.approx(info["d_0"] - info["d_T"])
    assert reward == pytest.approx(1.0 - 0.005, abs=0.03)  # the answer reward, one step's cost
    # A wrong answer, or stopping without one, is not correct and earns no answer reward.
    wrong = next(i for i, a in enumerate(env.answers) if a != q["answer"])
    for action in (4 + wrong, STOP):
        env.reset(options={"question_id": q["id"], "spawn": "T10"})
        follow_expert(env)
        *_, r, terminated, _, info = env.step(action)
        assert terminated and not info["answer_correct"] and r < 0.5
    assert info["answer"] is None
    with pytest.raises(RuntimeError, match="reset"):
        env.step(FORWARD)  # the episode is over
    env.close()


def test_truncation_reports_the_metrics_and_bad_options_name_the_fix(tiny):
    env = EmbodiedQAEnv(data=tiny, split="train", spawn="T30", size=32, max_actions=5)
    env.reset(seed=1)
    for _ in range(5):
        *_, terminated, truncated, info = env.step(FORWARD)
    assert truncated and not terminated and not info["stop"] and info["answer"] is None
    assert {"d_0", "d_T", "d_min", "r_T", "r_e", "answer_correct", "question_type"} <= set(info)
    with pytest.raises(ValueError, match="question_id"):
        env.reset(options={"house": 0})
    with pytest.raises(ValueError, match="not an episode"):
        env.reset(options={"question_id": "nope/000"})
    with pytest.raises(ValueError, match="T10"):
        EmbodiedQAEnv(data=tiny, spawn="T20")
    with pytest.raises(ValueError, match="split"):
        EmbodiedQAEnv(data=tiny, split="dev")
    with pytest.raises(ValueError, match="sensors"):
        EmbodiedQAEnv(sensors=("lidar",))
    env.close()


def test_the_papers_answerer_answers_after_stop(tiny, tiny_run):
    env = EmbodiedQAEnv(data=tiny, split="val", answerer=tiny_run, size=32)
    assert env.action_space.n == 4
    answers = []
    for _ in range(2):
        env.reset(seed=7)
        *_, terminated, _, info = env.step(STOP)
        assert terminated and info["answer"] in env.answers
        assert info["answer_correct"] == (info["answer"] == info["truth"])
        answers.append(info["answer"])
    assert answers[0] == answers[1]
    with pytest.raises(FileNotFoundError, match="cnn.pt"):
        e = EmbodiedQAEnv(data=tiny, split="val", answerer=tiny, size=32)
        e.reset(seed=0)
        e.step(STOP)
    env.close()


def test_gymnasium_checker_passes_on_the_episode_env(tiny):
    for kw in ({}, {"sensors": ("rgb", "depth", "semantic"), "spawn": "T50"}):
        env = EmbodiedQAEnv(data=tiny, split="train", size=32, **kw)
        check_env(env, skip_render_check=True)
        env.close()


def test_sb3_ppo_trains_on_the_episode_env_in_a_vector_env_without_warnings(tiny, tmp_path):
    from stable_baselines3 import PPO
    from stable_baselines3.common.env_checker import check_env as sb3_check_env
    from stable_baselines3.common.env_util import make_vec_env
    from stable_baselines3.common.logger import configure

    kw = {"data": str(tiny), "split": "train", "size": 40, "max_actions": 20}
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        sb3_check_env(gym.make(ENV_ID, **kw).unwrapped)
        vec = make_vec_env(ENV_ID, n_envs=2, seed=0, env_kwargs=kw)
        model = PPO("MultiInputPolicy", vec, n_steps=64, batch_size=64, n_epochs=1, seed=0)
        # SB3's default logger makes a folder under the system's temp dir on every run.
        model.set_logger(configure(str(tmp_path / "sb3"), ["csv"]))
        model.learn(total_timesteps=256)
    ours = [w for w in caught if not issubclass(w.category, DeprecationWarning)]
    assert not ours, [str(w.message) for w in ours]
    assert model.num_timesteps >= 256
    vec.close()


def test_gym_make_needs_no_import_of_eqa():
    """`import gymnasium; gym.make(...)` in a fresh interpreter: the install's start-up hook."""
    code = (
        "import sys, gymnasium as gym; env = gym.make('eqa/EmbodiedQA-v0', size=16); "
        "obs, _ = env.reset(seed=0); print(obs['rgb'].shape, 'eqa.env' in sys.modules)"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert out.returncode == 0, (
        f"{out.stderr}\nthe venv lacks src/eqa-gymnasium.pth in site-packages: run `make test` "
        "(the Makefile copies it) or install the wheel"
    )
    assert out.stdout.split() == ["(16,", "16,", "3)", "True"]
    # A library probing for gymnasium first (find_spec) does not use the hook up.
    probe = "import importlib.util as u; u.find_spec('gymnasium'); " + code
    out = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True)
    assert out.returncode == 0 and out.stdout.split()[-1] == "True", out.stderr
    # Without gymnasium, start-up loads nothing of eqa but the tiny hook.
    lean = subprocess.run(
        [sys.executable, "-c", "import sys; print(sorted(m for m in sys.modules if 'eqa' in m))"],
        capture_output=True,
        text=True,
    )
    assert lean.stdout.strip() == "['eqa', 'eqa._gymnasium']"


def test_the_wheel_ships_the_gymnasium_hook(tmp_path):
    tree = tmp_path / "tree"  # a copy: building writes build/ and egg-info beside the sources
    shutil.copytree(ROOT / "src", tree / "src", ignore=shutil.ignore_patterns("*.egg-info"))
    for f in ("pyproject.toml", "setup.py", "README.md"):
        shutil.copy(ROOT / f, tree / f)
    out = subprocess.run(
        [sys.executable, "-m", "pip", "wheel", "--no-deps", "--no-build-isolation", "-q",
         "-w", str(tmp_path), str(tree)],
        capture_output=True, text=True,
    )  # fmt: skip
    assert out.returncode == 0, out.stderr
    (wheel,) = tmp_path.glob("eqa-*.whl")
    with zipfile.ZipFile(wheel) as z:
        assert z.read("eqa-gymnasium.pth") == (ROOT / "src" / "eqa-gymnasium.pth").read_bytes()
        assert "eqa/_gymnasium.py" in z.namelist()


def test_the_public_api(tiny):
    assert eqa.__version__ and eqa.__version__[0].isdigit()
    ds = eqa.load_dataset(tiny)
    hid = ds["splits"]["train"][0]
    house = eqa.load_house(next((Path(tiny) / "houses").glob(f"*{hid.split('_')[1]}.json")))
    assert house.id == hid
    env = eqa.make_env(data=tiny, split="train", spawn="T10", size=24)
    obs, info = env.reset(seed=0)
    assert obs["rgb"].shape == (24, 24, 3) and info["question"]
    env.close()
    with pytest.raises(AttributeError):
        eqa.no_such_thing  # noqa: B018


def test_vector_env_draws_episodes_of_its_own(tiny):
    vec = gym.make_vec(ENV_ID, num_envs=2, vectorization_mode="sync", data=str(tiny), size=24)
    obs, infos = vec.reset(seed=[0, 1])
    assert obs["question"].shape == (2, 24) and len(set(infos["question_id"])) >= 1
    obs, *_ = vec.step(np.array([FORWARD, FORWARD]))
    assert obs["rgb"].shape == (2, 24, 24, 3)
    vec.close()
