"""Scripted red teams against the blue enemy: the calibration table of DESIGN.md section 3.

Each arena of one batch plays one episode, so 1,000 episodes are one batch run to the end.
"""

from __future__ import annotations

import numpy as np

from .batch import SwarmBatch
from .config import SwarmConfig
from .policies import get_enemy

CALIBRATION_SEED = 20_000  # [ours] disjoint from training seeds (< 10,000) and evaluation seeds


def play(cfg: SwarmConfig, red_policy: str, episodes: int, seed: int = CALIBRATION_SEED) -> dict:
    """Play `episodes` episodes with a registered team policy flying red; return rates."""
    sim = SwarmBatch(cfg, num_envs=episodes, seed=seed, autoreset=False)
    sim.reset()
    policy = get_enemy(red_policy)
    finished = np.zeros(episodes, bool)
    outcome = np.zeros(episodes, np.int8)
    length = np.zeros(episodes, np.int32)
    red_lost = np.zeros(episodes, np.int32)
    blue_lost = np.zeros(episodes, np.int32)
    n = cfg.n_per_team
    crashes = np.zeros((episodes, 2), np.int32)   # red, blue
    while not finished.all():
        out = sim.step(np.asarray(policy(cfg, sim.state, 0), np.int64))
        crashed = out.transition.crashed
        crashes += np.stack([crashed[:, :n].sum(1), crashed[:, n:].sum(1)], 1)
        new = out.done & ~finished
        outcome[new], length[new] = out.outcome[new], out.length[new]
        red_lost[new], blue_lost[new] = out.red_lost[new], out.blue_lost[new]
        finished |= out.done
    return {
        "red_policy": red_policy, "enemy": cfg.enemy, "n_per_team": cfg.n_per_team,
        "obstacles": cfg.obstacles, "episodes": episodes,
        "win_rate": float(np.mean(outcome > 0)), "draw_rate": float(np.mean(outcome == 0)),
        "loss_rate": float(np.mean(outcome < 0)), "mean_length": float(length.mean()),
        "red_lost": float(red_lost.mean()), "blue_lost": float(blue_lost.mean()),
        "red_crashed": float(crashes[:, 0].mean()), "blue_crashed": float(crashes[:, 1].mean()),
    }


def calibration_table(episodes: int = 1000, scales=(3, 5, 10), obstacles=(False, True)) -> list[dict]:
    rows = []
    for obst in obstacles:
        for n in scales:
            for red in ("heuristic", "pursuit"):
                rows.append(play(SwarmConfig(n_per_team=n, obstacles=obst), red, episodes))
    return rows
