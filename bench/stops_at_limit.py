"""How many of a row's stops come at the episode's last action, and how many before it.

    python bench/stops_at_limit.py --data D [--row LSTM+Q-PPO+Look] [--split test] [--workers 2]

``eqa eval nav``'s %stop counts every episode that ends on a stop within the action limit. A
look or search row (:class:`eqa.rollout.look.LookAgent`) used to stop one action before the
limit whatever it was doing then, so part of its %stop was the wrapper's and not a decision of
the agent (docs/NAVIGATION.md item 20); it no longer does (item 22), and this shows what is
left. Runs the row over the split as the table does (shipped checkpoints) and prints, per
spawn, %stop, the share of episodes that stop at the limit (at least ``AGENT.max_actions`` - 1
actions) and the share that stop before it.
"""

from __future__ import annotations

import argparse

import numpy as np

from eqa.evaluate.nav import SPAWNS, episode_metrics, eval_nav
from eqa.params import AGENT

# actions: a stop from here on comes at the episode's last two actions
LAST = AGENT.max_actions - 1


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data", default="data/eqa-v1")
    ap.add_argument("--row", default="LSTM+Q-PPO+Look")
    ap.add_argument("--split", default="test")
    ap.add_argument("--workers", type=int, default=2)
    args = ap.parse_args()
    out = eval_nav(args.data, split=args.split, rows=[args.row], workers=args.workers,
                   keep_episodes=True)  # fmt: skip
    for sp in SPAWNS:
        m = [episode_metrics(e) for e in out["episodes"] if e.row == args.row and e.spawn == sp]
        stop = np.array([x["stop"] for x in m], bool)
        last = np.array([x["actions"] for x in m]) >= LAST
        print(
            f"{sp} {len(m)} episodes: %stop {100 * stop.mean():.1f}, at the limit "
            f"{100 * (stop & last).mean():.1f}, before it {100 * (stop & ~last).mean():.1f}"
        )


if __name__ == "__main__":
    main()
