"""Greedy evaluation on fixed episodes that training never plays (DESIGN.md section 6).

The evaluation episodes are episode 0 of arenas 0..99 of a `SwarmBatch` seeded with
`eval_seed(cfg)`. Seeds [ours]: training simulators use 1000 * seed + 1 (see
`pipeline/agents/train.py`), evaluation 10_000 + n_per_team, calibration 20_000; the
training seeds end in 001 and so never equal an evaluation or calibration seed.

`evaluate_macro` plays the same episodes with a macro policy over a low level (h-MADDPG and
the macro references), and `evaluate_references` tabulates the expert and random macro
policies over the scripted and the pretrained low levels.
"""

from __future__ import annotations

import os
from typing import Callable

import numpy as np

from pipeline.env import RedView, SwarmBatch, SwarmConfig

EVAL_EPISODES = 100
EVAL_SEED_BASE = 10_000


def eval_seed(cfg: SwarmConfig) -> int:
    """The fixed seed of a scale's evaluation episodes."""
    return EVAL_SEED_BASE + cfg.n_per_team


def evaluate(cfg: SwarmConfig, policy: Callable[[RedView], np.ndarray],
             episodes: int = EVAL_EPISODES, seed: int | None = None,
             on_step: Callable | None = None) -> dict[str, float]:
    """Play `episodes` episodes (one per arena) with `policy(view) -> actions [E, n]`.

    Returns rates of red wins/draws/losses, the mean per-UAV return (the red team's summed
    extrinsic reward over the episode divided by n), mean kills (blue UAVs destroyed), mean
    losses (red UAVs destroyed) and the mean episode length. `on_step(out)` sees every
    simulator step (`StepOut`; arenas whose episode is over stand still in it).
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
        if on_step is not None:
            on_step(out)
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


def evaluate_macro(cfg: SwarmConfig, policy: Callable, low_level: Callable, episodes: int = EVAL_EPISODES,
                   seed: int | None = None, interval: int = 5, fire_interrupt: bool = True,
                   on_step: Callable | None = None) -> dict[str, float]:
    """`evaluate` for a macro policy `policy(view: MacroView) -> macros [E, n]` over a low level:
    the same episodes (arena e's episode 0 of the same stream), the same statistics, plus
    `macro/<name>`, the share of live agent-decisions given to each macro. `on_step(step.out)`
    sees every primitive step, as in `evaluate`."""
    from pipeline.macro import MACRO_NAMES, NUM_MACROS, MacroBatch

    seed = eval_seed(cfg) if seed is None else seed
    sim = MacroBatch(cfg, num_envs=episodes, seed=seed, interval=interval, autoreset=False,
                     fire_interrupt=fire_interrupt)
    view = sim.reset()
    finished = np.zeros(episodes, bool)
    ret = np.zeros(episodes)
    counts = np.zeros(NUM_MACROS, np.int64)
    out = None
    while not finished.all():
        macros = np.asarray(policy(view), np.int64)
        out = sim.step(macros, low_level, None if on_step is None else lambda step: on_step(step.out))
        live = view.alive & ~finished[:, None]
        counts += np.bincount(out.macro[live], minlength=NUM_MACROS)
        ret += np.where(finished, 0.0, out.reward.sum(1))
        finished |= out.done
        view = out.view
    shares = counts / max(counts.sum(), 1)
    return {
        "win_rate": float(np.mean(out.outcome > 0)), "draw_rate": float(np.mean(out.outcome == 0)),
        "loss_rate": float(np.mean(out.outcome < 0)), "mean_return": float(ret.mean() / cfg.n_per_team),
        "kills": float(out.blue_lost.mean()), "losses": float(out.red_lost.mean()),
        "mean_length": float(out.length.mean()),
        **{f"macro/{name}": float(shares[k]) for k, name in enumerate(MACRO_NAMES)},
    }


def evaluate_references(cfg: SwarmConfig, skills: "str | os.PathLike | None" = None, episodes: int = EVAL_EPISODES,
                        seed: int | None = None, interval: int = 5, fire_interrupt: bool = True,
                        policies: tuple[str, ...] = ("expert", "random")):
    """The reference macro policies (`pipeline.macro.REFERENCES`) on the evaluation episodes,
    each over the scripted low level and, when `skills` names a skills file, over the
    pretrained one: a DataFrame with one row per (policy, low level)."""
    import pandas as pd

    from pipeline.macro import REFERENCES, scripted_low_level

    from .skills import load_skills

    lows = {"scripted": scripted_low_level}
    if skills is not None:
        lows["pretrained"] = load_skills(skills)
    seed = eval_seed(cfg) if seed is None else seed
    rows = []
    for name in policies:
        ref = REFERENCES[name]
        for low_name, low in lows.items():
            stats = evaluate_macro(cfg, lambda v: ref(cfg, v.swarm, v.macro_mask), low, episodes, seed,
                                   interval, fire_interrupt)
            rows.append({"policy": name, "low_level": low_name, **stats, "n_per_team": cfg.n_per_team,
                         "obstacles": cfg.obstacles, "episodes": episodes, "seed": seed, "interval": interval,
                         "fire_interrupt": fire_interrupt})
    return pd.DataFrame(rows)
