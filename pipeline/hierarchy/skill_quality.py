"""How well a low level flies each macro: the skill-quality report of the pretraining.

`skill_quality` compares low levels (pretrained, scripted, random, ...) on the same states:
evaluation episodes flown by the expert macro policy over the scripted low level (fire
interrupt on), from which every `probe_every`-th decision point is copied; from each copy every
macro is flown for `horizon` steps (fire interrupt off: the skill alone) by every UAV for which
it is available, once per low level, with the same random draws. The episodes are arenas
0..episodes-1 of stream 30_000 + n [ours], which no training or evaluation run uses; the
expert's episodes are `rollout.play`ed, the probes taken in its policy before each decision.
"""

from __future__ import annotations

import itertools

import numpy as np
import pandas as pd

from pipeline.env import SwarmConfig
from pipeline.env.dynamics import episode_over
from pipeline.env.rng import skill_eval_seed
from pipeline.env.rollout import play
from pipeline.hierarchy import MACRO_NAMES, NUM_MACROS, MacroBatch, MacroView, PrimitiveStep, expert, scripted_low_level
from pipeline.hierarchy.macros import macro_targets, target_point, target_uav


def target_in_sector(cfg: SwarmConfig, state, target: np.ndarray) -> np.ndarray:
    """[E, n] bool: UAV target [E, n] (-1 = none) is inside red i's attack sector in `state`."""
    n = cfg.n_per_team
    inside = np.take_along_axis(state.geometry.in_sector[:, :n], np.maximum(target, 0)[..., None], 2)[..., 0]
    return inside & (target >= 0)


_SUMS = ("decisions", "r_int", "dist_change_m", "near", "hits", "shots", "died", "reached")
"""What the probes of one (low level, macro) add up: UAV-probes, then the sums over them of the
intrinsic return, the distance change (over the `near` probes whose target exists), hits,
shots, deaths and probes whose target entered the sector."""


def skill_quality(
    cfg: SwarmConfig,
    low_levels: dict,
    episodes: int = 100,
    seed: int | None = None,
    interval: int = 5,
    horizon: int = 10,
    probe_every: int = 2,
) -> pd.DataFrame:
    """Each low level of `low_levels` (name -> LowLevel) flying each macro from the same states.

    One row per (low level, macro): `decisions` (UAV-probes where the macro was available),
    `r_int` (mean delta-form intrinsic return over `horizon` steps, unscaled), `dist_change_m`
    (mean change of the distance to the macro's target at the probe's start: the destination,
    the target UAV, the ally; negative = closer), `hits` and `shots` per decision (Fire), and
    `died` (share of decisions in which the UAV was destroyed within the horizon) and `reached`
    (share of decisions in which the target UAV was inside my attack sector at some step).
    """
    seed = skill_eval_seed(cfg) if seed is None else seed
    driver = MacroBatch(cfg, num_envs=episodes, seed=seed, interval=interval, autoreset=False, fire_interrupt=True)
    sums = {(name, m): np.zeros(len(_SUMS)) for name in low_levels for m in range(NUM_MACROS)}
    decision = itertools.count()

    def expert_probed(view: MacroView) -> np.ndarray:
        """The expert's macros, every `probe_every`-th decision after probing its state."""
        if next(decision) % probe_every == 0:
            _probe(cfg, driver.state, view, low_levels, sums, seed, horizon)
        return expert(cfg, view.swarm, view.macro_mask)

    play(driver, expert_probed, low_level=scripted_low_level)
    about = {
        "horizon": horizon,
        "n_per_team": cfg.n_per_team,
        "obstacles": cfg.obstacles,
        "enemy": cfg.enemy,
        "seed": seed,
        "episodes": episodes,
    }
    return pd.DataFrame([{"low_level": k, "macro": MACRO_NAMES[m], **_means(a), **about} for (k, m), a in sums.items()])


def _means(a: np.ndarray) -> dict:
    """One row's statistics from its `_SUMS`."""
    dec = max(a[0], 1)
    return {
        "decisions": int(a[0]),
        "r_int": a[1] / dec,
        "dist_change_m": a[2] / max(a[3], 1),
        "hits": a[4] / dec,
        "shots": a[5] / dec,
        "died": a[6] / dec,
        "reached": a[7] / dec,
    }


def _probe(cfg: SwarmConfig, snap, view: MacroView, low_levels: dict, sums: dict, seed: int, horizon: int) -> None:
    """From state `snap`, every macro flown by every low level for the UAVs it is available to
    in an episode not over; their `_SUMS` added to `sums`."""
    active = view.alive & ~episode_over(cfg, snap)[:, None]
    targets = macro_targets(cfg, snap)
    for m in range(NUM_MACROS):
        ok = active & (view.macro_mask[..., m] > 0)
        if ok.any():
            for name, low in low_levels.items():
                sums[name, m] += _fly(cfg, snap, targets, m, ok, low, seed, horizon)


def _fly(cfg: SwarmConfig, snap, targets, m: int, ok: np.ndarray, low, seed: int, horizon: int) -> list:
    """Every UAV flying macro m from `snap` for `horizon` steps under `low` (fire interrupt off,
    delta-form reward, the simulator's draws of stream `seed`): the `_SUMS` over the UAVs `ok`."""
    n, episodes = cfg.n_per_team, len(ok)
    macro = np.full((episodes, n), m, np.int64)
    p0, present = target_point(snap, targets, macro)
    d0 = np.linalg.norm(p0 - snap.pos[:, :n], axis=-1)
    probe = MacroBatch(cfg, num_envs=episodes, seed=seed, interval=horizon, autoreset=False, reward_form="delta")
    probe.reset()
    probe.sim.state = snap
    probe.observe()
    hits = np.zeros((episodes, n))
    reached = np.zeros((episodes, n), bool)
    target = target_uav(targets, macro)

    def on_step(p: PrimitiveStep) -> None:
        hits[...] += p.out.transition.hit[:, :n]
        reached[...] |= target_in_sector(cfg, p.out.transition.state, target)

    res = probe.step(macro, low, on_step=on_step)
    end = probe.state
    p1, _ = target_point(end, targets, macro)
    d1 = np.linalg.norm(p1 - end.pos[:, :n], axis=-1)
    shots = snap.ammo[:, :n] - end.ammo[:, :n]
    near = ok & present
    return [
        ok.sum(),
        res.intrinsic[ok].sum(),
        (d1 - d0)[near].sum(),
        near.sum(),
        hits[ok].sum(),
        shots[ok].sum(),
        (~end.alive[:, :n])[ok].sum(),
        reached[ok].sum(),
    ]
