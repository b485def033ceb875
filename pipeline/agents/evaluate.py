"""Greedy evaluation on fixed episodes that training never plays (DESIGN.md section 6).

The evaluation episodes are episode 0 of arenas 0..99 of a `SwarmBatch` seeded with
`eval_seed(cfg)`. Seeds [ours]: training simulators use 1000 * seed + 1 (see
`pipeline/agents/train.py`), evaluation 10_000 + n_per_team, calibration 20_000; the
training seeds end in 001 and so never equal an evaluation or calibration seed.
"""

from __future__ import annotations

from typing import Callable

import numpy as np

from pipeline.env import RedView, SwarmBatch, SwarmConfig

EVAL_EPISODES = 100
EVAL_SEED_BASE = 10_000


def eval_seed(cfg: SwarmConfig) -> int:
    """The fixed seed of a scale's evaluation episodes."""
    return EVAL_SEED_BASE + cfg.n_per_team


def evaluate(cfg: SwarmConfig, policy: Callable[[RedView], np.ndarray],
             episodes: int = EVAL_EPISODES, seed: int | None = None) -> dict[str, float]:
    """Play `episodes` episodes (one per arena) with `policy(view) -> actions [E, n]`.

    Returns rates of red wins/draws/losses, the mean per-UAV return (the red team's summed
    extrinsic reward over the episode divided by n), mean kills (blue UAVs destroyed), mean
    losses (red UAVs destroyed) and the mean episode length.
    """
    seed = eval_seed(cfg) if seed is None else seed
    sim = SwarmBatch(cfg, num_envs=episodes, seed=seed, autoreset=False)
    view = sim.reset()
    finished = np.zeros(episodes, bool)
    ret = np.zeros(episodes)
    outcome = np.zeros(episodes, np.int8)
    kills = np.zeros(episodes)
    losses = np.zeros(episodes)
    length = np.zeros(episodes)
    while not finished.all():
        out = sim.step(np.asarray(policy(view), np.int64))
        ret += np.where(finished, 0.0, out.reward.sum(1))
        new = out.done & ~finished
        outcome[new], kills[new], losses[new], length[new] = (
            out.outcome[new], out.blue_lost[new], out.red_lost[new], out.length[new])
        finished |= out.done
        view = out.view
    return {
        "win_rate": float(np.mean(outcome > 0)), "draw_rate": float(np.mean(outcome == 0)),
        "loss_rate": float(np.mean(outcome < 0)), "mean_return": float(ret.mean() / cfg.n_per_team),
        "kills": float(kills.mean()), "losses": float(losses.mean()), "mean_length": float(length.mean()),
    }
