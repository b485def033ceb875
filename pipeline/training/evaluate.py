"""Greedy evaluation on fixed episodes that training never plays (DESIGN.md section 6).

The evaluation episodes are episode 0 of arenas 0..99 of a `SwarmBatch` seeded with
`eval_seed(cfg)` (the seed table, `pipeline.env.rng`), played to the end by
`pipeline.env.rollout.play`.

`evaluate_macro` plays the same episodes with a macro policy over a low level (h-MADDPG and
the macro references), and `evaluate_references` tabulates the expert and random macro
policies over the scripted and the pretrained low levels.
"""

from __future__ import annotations

import os
from typing import Callable

import numpy as np
import pandas as pd

from pipeline.env import RedView, SwarmBatch, SwarmConfig, rollout
from pipeline.env.rng import eval_seed
from pipeline.hierarchy import MACRO_NAMES, NUM_MACROS, REFERENCES, MacroBatch, scripted_low_level
from pipeline.hierarchy.skills import load_skills

EVAL_EPISODES = 100
EVALUATION = ("win_rate", "draw_rate", "loss_rate", "mean_return", "kills", "losses", "mean_length")
"""The statistics of an evaluation (a training table's row), of `rollout.STATISTICS`."""


def evaluation_batch(cfg: SwarmConfig, episodes: int = EVAL_EPISODES, seed: int | None = None) -> SwarmBatch:
    """The evaluation episodes: arena e's episode 0 of stream `seed` (default `eval_seed(cfg)`)."""
    return SwarmBatch(cfg, num_envs=episodes, seed=eval_seed(cfg) if seed is None else seed, autoreset=False)


def macro_evaluation_batch(
    cfg: SwarmConfig,
    episodes: int = EVAL_EPISODES,
    seed: int | None = None,
    interval: int = 5,
    fire_interrupt: bool = True,
) -> MacroBatch:
    """The same episodes under a macro clock."""
    return MacroBatch(
        cfg,
        num_envs=episodes,
        seed=eval_seed(cfg) if seed is None else seed,
        interval=interval,
        autoreset=False,
        fire_interrupt=fire_interrupt,
    )


def evaluate(
    cfg: SwarmConfig,
    policy: Callable[[RedView], np.ndarray],
    episodes: int = EVAL_EPISODES,
    seed: int | None = None,
    on_step: Callable | None = None,
) -> dict[str, float]:
    """Play `episodes` episodes (one per arena) with `policy(view) -> actions [E, n]`.

    Returns rates of red wins/draws/losses, the mean per-UAV return (the red team's summed
    extrinsic reward over the episode divided by n), mean kills (blue UAVs destroyed), mean
    losses (red UAVs destroyed) and the mean episode length. `on_step(out)` sees every
    simulator step (`StepOut`; arenas whose episode is over stand still in it).
    """
    stats = rollout.play(evaluation_batch(cfg, episodes, seed), policy, on_step)
    return {key: stats[key] for key in EVALUATION}


def evaluate_macro(
    cfg: SwarmConfig,
    policy: Callable,
    low_level: Callable,
    episodes: int = EVAL_EPISODES,
    seed: int | None = None,
    interval: int = 5,
    fire_interrupt: bool = True,
    on_step: Callable | None = None,
) -> dict[str, float]:
    """`evaluate` for a macro policy `policy(view: MacroView) -> macros [E, n]` over a low level:
    the same episodes (arena e's episode 0 of the same stream), the same statistics, plus
    `macro/<name>`, the share of live agent-decisions given to each macro. `on_step(step.out)`
    sees every primitive step, as in `evaluate`."""
    counts = np.zeros(NUM_MACROS, np.int64)

    def count(decision: rollout.Decision) -> None:  # the macros that ran (unavailable -> Cruise)
        counts[:] += np.bincount(decision.out.macro[decision.live], minlength=NUM_MACROS)

    sim = macro_evaluation_batch(cfg, episodes, seed, interval, fire_interrupt)
    stats = rollout.play(sim, policy, on_step, on_decision=count, low_level=low_level)
    shares = counts / max(counts.sum(), 1)
    return {
        **{key: stats[key] for key in EVALUATION},
        **{f"macro/{name}": float(shares[k]) for k, name in enumerate(MACRO_NAMES)},
    }


def reference_policy(cfg: SwarmConfig, name: str) -> Callable:
    """The reference macro policy `name` (`pipeline.hierarchy.REFERENCES`) on a MacroView."""
    ref = REFERENCES[name]
    return lambda view: ref(cfg, view.swarm, view.macro_mask)


def evaluate_references(
    cfg: SwarmConfig,
    skills: "str | os.PathLike | None" = None,
    episodes: int = EVAL_EPISODES,
    seed: int | None = None,
    interval: int = 5,
    fire_interrupt: bool = True,
    policies: tuple[str, ...] = ("expert", "random"),
) -> pd.DataFrame:
    """The reference macro policies (`pipeline.hierarchy.REFERENCES`) on the evaluation episodes,
    each over the scripted low level and, when `skills` names a skills file, over the
    pretrained one: a DataFrame with one row per (policy, low level)."""
    lows: dict[str, Callable] = {"scripted": scripted_low_level}
    if skills is not None:
        lows["pretrained"] = load_skills(skills)
    seed = eval_seed(cfg) if seed is None else seed
    rows = []
    for name in policies:
        for low_name, low in lows.items():
            stats = evaluate_macro(cfg, reference_policy(cfg, name), low, episodes, seed, interval, fire_interrupt)
            rows.append(
                {
                    "policy": name,
                    "low_level": low_name,
                    **stats,
                    "n_per_team": cfg.n_per_team,
                    "obstacles": cfg.obstacles,
                    "episodes": episodes,
                    "seed": seed,
                    "interval": interval,
                    "fire_interrupt": fire_interrupt,
                }
            )
    return pd.DataFrame(rows)
