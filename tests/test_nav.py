"""Navigators, their imitation targets, the navigation metrics and the RL loss."""

from dataclasses import replace

import numpy as np
import pytest
import torch

from eqa.evaluate.nav import episode_metrics
from eqa.models.nav import FORCED, MAX_REPEATS, Pacman, hierarchical_targets, pacman_logprobs
from eqa.rollout.agents import PacmanAgent
from eqa.rollout.episodes import Episode, distance_at, question_region
from eqa.train.rl import RLConfig, discounted, episode_rewards, reinforce_loss

F, L, R, S = 0, 1, 2, 3


def test_hierarchical_targets_split_runs_into_planner_and_controller_steps():
    # F F F L S: the planner picks F, L and S; the controller repeats F twice, then hands back
    # control before L and before S.
    h = hierarchical_targets([F, F, F, L, S])
    assert h.planner_t.tolist() == [0, 3, 4]
    assert h.planner_action.tolist() == [F, L, S]
    assert h.controller_t.tolist() == [1, 2, 3, 4]
    assert h.controller_label.tolist() == [1, 1, 0, 0]
    assert h.controller_run.tolist() == [0, 0, 0, 1]


def test_a_long_run_returns_to_the_planner_after_max_repeats():
    acts = [F] * (MAX_REPEATS + 3) + [S]
    h = hierarchical_targets(acts)
    # The planner decides at 0, again after MAX_REPEATS repeats, then stops.
    assert h.planner_t.tolist() == [0, MAX_REPEATS + 1, MAX_REPEATS + 3]
    assert h.planner_action.tolist() == [F, F, S]
    # MAX_REPEATS repeats, then the planner takes over without a controller decision.
    assert h.controller_t.tolist() == [*range(1, MAX_REPEATS + 1), MAX_REPEATS + 2, MAX_REPEATS + 3]
    assert h.controller_label.tolist() == [1] * MAX_REPEATS + [1, 0]


def test_teacher_forced_pacman_agent_takes_the_imitation_decisions():
    torch.manual_seed(0)
    model = Pacman(16, vocab_size=10).eval()
    acts = [R, R, F, F, F, F, F, F, F, L, F, S]
    agent = PacmanAgent(model)
    agent.start(torch.ones(1, 4, dtype=torch.long))
    for a in acts:
        agent.step(np.array([0]), torch.randn(1, 16), forced=np.array([a]))
    got, want = agent.hierarchy(0), hierarchical_targets(acts)
    for field in ("planner_t", "planner_action", "controller_t", "controller_label"):
        assert getattr(got, field).tolist() == getattr(want, field).tolist(), field


def test_batched_pacman_log_probabilities_match_step_by_step_ones():
    torch.manual_seed(1)
    model = Pacman(8, vocab_size=10).eval()
    episodes = [[F, F, L, F, S], [R, F, F, F, F, F, F, F, S]]
    t = max(map(len, episodes))
    frames = torch.randn(2, t, 8)
    actions = torch.tensor([e + [0] * (t - len(e)) for e in episodes])
    tokens = torch.randint(1, 10, (2, 5))
    first = torch.tensor([4, 1])
    hier = [hierarchical_targets(e) for e in episodes]
    with torch.no_grad():
        q = model.encode_question(tokens, 2)
        planner, controller = pacman_logprobs(model, q, frames, actions, first, hier)
        for i, (e, h) in enumerate(zip(episodes, hier, strict=True)):
            state, outs = None, []
            for k, pt in enumerate(h.planner_t):
                prev = first[i] if pt == 0 else torch.tensor(e[pt - 1])
                if k > 0 and pt - h.planner_t[k - 1] == 1 + MAX_REPEATS:
                    prev = prev + FORCED  # the previous run was cut by the repeat limit
                logits, out, state = model.plan(frames[i, pt][None, None], prev.view(1, 1),
                                                q[i : i + 1], state)  # fmt: skip
                outs.append(out[0, 0])
                want = logits[0, 0].log_softmax(-1)[h.planner_action[k]]
                assert torch.allclose(planner[i][k], want, atol=1e-5)
            for c, (ct, run) in enumerate(zip(h.controller_t, h.controller_run, strict=True)):
                logits = model.control(
                    frames[i, ct], torch.tensor(h.planner_action[run]), outs[run]
                )
                want = logits.log_softmax(-1)[h.controller_label[c]]
                assert torch.allclose(controller[i][c], want, atol=1e-5)


def _episode(distances, rooms, target_room=2, stopped=True, answer=0, scores=(2.0, 1.0, 0.5)):
    n = len(distances)
    return Episode(
        question="q", spawn="T10", row="test", poses=[[0.0, 0.0, 0]] * n,
        actions=[F] * (n - 2) + [S] if stopped else [F] * (n - 1), stopped=stopped,
        distances=list(distances), rooms=list(rooms), target_room=target_room,
        scores=np.array(scores), answer=answer,
    )  # fmt: skip


def test_metrics_of_an_agent_that_ends_in_the_target_region():
    m = episode_metrics(_episode([3.0, 2.0, 0.0, 0.0], [1, 1, 2, 2]))
    assert m["d_T"] == 0.0 and m["d_delta"] == 3.0 and m["d_min"] == 0.0
    assert m["r_T"] == 1.0 and m["r_e"] == 1.0 and m["stop"] == 1.0
    assert m["mean_rank"] == 1.0 and m["accuracy"] == 1.0


def test_metrics_of_an_agent_that_only_passed_through_the_target_room():
    e = _episode([4.0, 1.0, 0.5, 2.5, 5.0], [1, 2, 2, 1, 1], stopped=False, answer=2)
    m = episode_metrics(e)
    assert m["d_T"] == 5.0 and m["d_delta"] == -1.0 and m["d_min"] == 0.5
    assert m["r_T"] == 0.0 and m["r_e"] == 1.0 and m["stop"] == 0.0
    # Two answers score higher than the truth: rank 3, not correct.
    assert m["mean_rank"] == 3.0 and m["accuracy"] == 0.0


def test_the_expert_ends_inside_the_target_region_and_one_step_out_is_not(tiny):
    from eqa.data.format import house_path, load_dataset, target_margin
    from eqa.house.grid import OccupancyGrid
    from eqa.house.model import load_house
    from eqa.params import AGENT
    from eqa.sim.agent import FORWARD, TURN_LEFT, Collider, Pose, step_pose

    d = load_dataset(tiny)
    margin = target_margin(d)
    stepped_out = 0
    for hid in sorted(h for h in d["questions"] if d["questions"][h]):
        house = load_house(house_path(tiny, d, hid))
        grid, collider = OccupancyGrid(house), Collider(house)
        for q in d["questions"][hid]:
            field = grid.distance_to(question_region(grid, house, q, margin))
            x, y, h = q["expert"]["poses"][-1]
            assert distance_at(field, grid, x, y) == 0.0, q["id"]
            x0, y0, _ = q["expert"]["poses"][0]
            assert distance_at(field, grid, x0, y0) > 0.0
            # Back away from the view until one forward step has left the region: d_T > 0.
            pose = Pose(x, y, int(h))
            for _ in range(20):  # turn around
                pose, _ = step_pose(pose, TURN_LEFT, collider)
            for _ in range(10):
                pose, hit = step_pose(pose, FORWARD, collider)
                if hit:
                    break
                d_t = distance_at(field, grid, pose.x, pose.y)
                if d_t > 0:
                    assert d_t <= AGENT.forward_step + 0.15  # just outside, not far
                    stepped_out += 1
                    break
    assert stepped_out > 0


def test_reinforce_raises_the_log_probability_of_a_rewarded_action():
    for sign in (1.0, -1.0):
        logits = torch.zeros(4, requires_grad=True)
        opt = torch.optim.SGD([logits], lr=0.5)
        before = logits.log_softmax(-1)[2].item()
        loss = reinforce_loss(logits.log_softmax(-1)[2:3], torch.tensor([sign]))
        opt.zero_grad()
        loss.backward()
        opt.step()
        after = logits.log_softmax(-1)[2].item()
        assert (after > before) if sign > 0 else (after < before)


def test_rewards_pay_for_progress_and_a_correct_answer_after_stopping():
    cfg = RLConfig(preset="t", iterations=1, houses=1, questions=1, lr=1e-4)
    e = _episode([3.0, 2.0, 1.0, 1.0], [1, 1, 2, 2])
    r = episode_rewards(e, cfg)
    assert r == pytest.approx([0.1 - 0.005, 0.1 - 0.005, 1.0 - 0.005])
    wrong = _episode([3.0, 2.0, 1.0, 1.0], [1, 1, 2, 2], answer=1)
    assert episode_rewards(wrong, cfg)[-1] == pytest.approx(-0.005)
    g = discounted(np.array([0.0, 0.0, 1.0]), 0.5)
    assert g.tolist() == [0.25, 0.5, 1.0]


def test_the_view_reward_pays_for_stopping_with_the_object_in_view_only():
    cfg = RLConfig(preset="t", iterations=1, houses=1, questions=1, lr=1e-4, view_reward=0.5)
    base = episode_rewards(_episode([3.0, 2.0, 1.0, 1.0], [1, 1, 2, 2]), cfg)
    for visible, stopped, bonus in ((0.05, True, 0.5), (0.001, True, 0.0),
                                    (float("nan"), True, 0.0), (0.05, False, 0.0)):  # fmt: skip
        e = _episode([3.0, 2.0, 1.0, 1.0], [1, 1, 2, 2], stopped=stopped)
        e.visible = visible
        r = episode_rewards(e, cfg)
        plain = base if stopped else episode_rewards(e, replace(cfg, view_reward=0.0))
        assert r[:-1] == pytest.approx(plain[:-1]) and r[-1] == pytest.approx(plain[-1] + bonus)


def test_rewards_stay_finite_where_a_distance_is_unknown():
    cfg = RLConfig(preset="t", iterations=1, houses=1, questions=1, lr=1e-4)
    e = _episode([float("inf"), float("inf"), 1.0, 1.0], [1, 1, 2, 2])
    r = episode_rewards(e, cfg)
    assert np.isfinite(r).all() and r[-1] == pytest.approx(1.0 - 0.005)


def test_the_expert_policy_reaches_the_view_from_states_off_its_path(tiny):
    """DAgger's labels: following the expert's action from perturbed states reaches the view."""
    from eqa.data.format import house_path, load_dataset
    from eqa.expert.policy import REACH, ExpertPolicy
    from eqa.house.model import load_house
    from eqa.sim.agent import STOP, Collider, Pose, step_pose

    d = load_dataset(tiny)
    rng = np.random.default_rng(0)
    tried = reached = hits = 0
    extra = []
    for hid in sorted(h for h in d["questions"] if d["questions"][h]):
        collider = Collider(load_house(house_path(tiny, d, hid)))
        for q in d["questions"][hid][:3]:
            goal = q["target"]["pose"]
            policy = ExpertPolicy(collider, goal)
            poses = q["expert"]["poses"]
            assert policy.action(*goal) == STOP
            # Off the path: nudged positions and headings, then closed loop in the simulator.
            for i in (0, len(poses) // 2):
                x, y, h = poses[i]
                pose = Pose(x + rng.normal(0, 0.04), y + rng.normal(0, 0.04), (h + 3) % 40)
                if not collider.free(pose.x, pose.y):
                    continue
                tried += 1
                needed = len(poses) - 1 - i
                steps = 0
                while steps < 3 * needed + 20:
                    a = policy.action(pose.x, pose.y, pose.heading)
                    if a == STOP:
                        break
                    steps += 1
                    assert a >= 0, "a free pose near the path has a label"
                    pose, hit = step_pose(pose, a, collider)
                    hits += hit
                near = np.hypot(pose.x - goal[0], pose.y - goal[1]) <= REACH
                if a == STOP and near and pose.heading == goal[2]:
                    reached += 1
                    extra.append(steps / needed)
    # It never walks into a wall, nearly always arrives, and about as fast as the stored path
    # (the nudged heading costs a few turns more).
    assert tried >= 20 and hits == 0
    assert reached >= 0.9 * tried
    assert np.median(extra) < 1.3
