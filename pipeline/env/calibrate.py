"""Scripted red teams against the blue enemy: the calibration table of DESIGN.md section 3.

Each arena of one batch plays one episode, so 1,000 episodes are one batch run to the end.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable

from pipeline.env import rollout
from pipeline.env.config import SwarmConfig
from pipeline.env.policies import get_enemy
from pipeline.env.rng import CALIBRATION_SEED


def play(cfg: SwarmConfig, red_policy: str, episodes: int, seed: int = CALIBRATION_SEED) -> dict:
    """Play `episodes` episodes with a registered team policy flying red; return rates."""
    stats = rollout.play_team(cfg, get_enemy(red_policy), episodes, seed)
    return {
        "red_policy": red_policy,
        "enemy": cfg.enemy,
        "n_per_team": cfg.n_per_team,
        "obstacles": cfg.obstacles,
        "episodes": episodes,
        **{key: stats[key] for key in ("win_rate", "draw_rate", "loss_rate", "mean_length")},
        "red_lost": stats["losses"],
        "blue_lost": stats["kills"],
        "red_crashed": stats["red_crashed"],
        "blue_crashed": stats["blue_crashed"],
    }


def calibration_table(
    episodes: int = 1000,
    scales=(3, 5, 10),
    obstacles=(False, True),
    seed: int = CALIBRATION_SEED,
    each: Callable[[list], Iterable] = iter,
) -> list[dict]:
    """`play` for every obstacle setting x scale x scripted red team; `each` hands out the
    list of (obstacles, scale, red team) rows (a progress bar's wrapper)."""
    rows = [(obst, n, red) for obst in obstacles for n in scales for red in ("heuristic", "pursuit")]
    return [play(SwarmConfig(n_per_team=n, obstacles=obst), red, episodes, seed) for obst, n, red in each(rows)]
