"""The five macro actions of the red team: availability, primitive subsets, targets and
intrinsic rewards (DESIGN.md section 5; paper sections 3.3 and 4.2).

Everything is a pure function of a `SwarmState` (and, for rewards, of one transition),
batched over E arenas and the n red UAVs. UAV indices follow `pipeline.env.state`: red
0..n-1, blue n..2n-1, so a target index can be used directly on the state's [E, M] arrays
and on its geometry's [E, M, M] arrays; -1 means "no target".

Definitions (d = distance, D = cfg.detect_range, R = cfg.attack_range):

- an enemy j is *detected* by red i when both are alive and d_ij < D;
- a red UAV a is *in danger* when it is alive and some alive blue j has a inside j's attack
  sector or within R of it (d_ja < R) -- the blue heuristic turns on and fires at exactly such
  UAVs;
- availability: Cruise always; Chase and Escape when an enemy is detected; Fire when an enemy
  is in my attack sector and I have ammunition (the simulator's fire mask); Support when an
  ally other than me is in danger. A dead UAV has only Cruise, so that a masked softmax over
  macros stays defined.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import cast

import numpy as np

from pipeline.env.config import ACCEL, DECEL, LEFT, NOOP, NUM_ACTIONS, RIGHT, SwarmConfig
from pipeline.env.config import FIRE as FIRE_ACTION
from pipeline.env.dynamics import Transition, episode_over
from pipeline.env.state import SwarmState

# Macro ids. `FIRE` here is the macro; the primitive action is `pipeline.env.config.FIRE`
# (imported here as FIRE_ACTION).
CRUISE, CHASE, ESCAPE, FIRE, SUPPORT = range(5)
MACRO_NAMES = ("cruise", "chase", "escape", "fire", "support")
NUM_MACROS = len(MACRO_NAMES)

# Primitive actions each macro may use: [5 macros, 6 actions] i8, 1 = allowed.
SUBSETS = np.zeros((NUM_MACROS, NUM_ACTIONS), np.int8)
SUBSETS[:, [NOOP, LEFT, RIGHT, ACCEL, DECEL]] = 1
SUBSETS[FIRE, FIRE_ACTION] = 1
SUBSETS.setflags(write=False)

REWARD_FORMS = ("distance", "delta")


@dataclass(frozen=True)
class Targets:
    """What each red UAV's macros aim at. UAV indices are into the M = 2n UAVs, -1 = none."""

    destination: np.ndarray  # [E, n, 2] f64, Cruise's preset point, m
    chase: np.ndarray  # [E, n] i64, nearest detected enemy
    escape: np.ndarray  # [E, n] i64, nearest detected enemy that has me in its sector,
    #   else nearest detected enemy
    fire: np.ndarray  # [E, n] i64, nearest enemy inside my attack sector (the one a shot hits)
    support: np.ndarray  # [E, n] i64, nearest ally (not me) in danger


def cruise_destination(cfg: SwarmConfig) -> np.ndarray:
    """(x, y) m: the centre of the enemy's start line (x_max, 0) [ours]."""
    return np.array([cfg.x_max, 0.0])


# ---- situation predicates --------------------------------------------------------------------


def _red_alive(cfg: SwarmConfig, state: SwarmState) -> np.ndarray:
    return state.alive[:, : cfg.n_per_team]


def detected(cfg: SwarmConfig, state: SwarmState) -> np.ndarray:
    """[E, n, n] bool: blue j (column j = UAV n + j) is detected by red i."""
    n = cfg.n_per_team
    alive = state.alive
    return (state.geometry.dist[:, :n, n:] < np.float32(cfg.detect_range)) & alive[:, :n, None] & alive[:, None, n:]


def threatened_by(cfg: SwarmConfig, state: SwarmState) -> np.ndarray:
    """[E, n(red a), n(blue j)] bool: alive blue j has alive red a inside its attack sector or
    within attack range R of it."""
    n = cfg.n_per_team
    g = state.geometry
    sector = np.swapaxes(g.in_sector[:, n:, :n], 1, 2)  # j's sector holds a
    near = np.swapaxes(g.dist[:, n:, :n], 1, 2) < np.float32(cfg.attack_range)
    return (sector | near) & state.alive[:, :n, None] & state.alive[:, None, n:]


def in_danger(cfg: SwarmConfig, state: SwarmState) -> np.ndarray:
    """[E, n] bool: red a is threatened by at least one blue."""
    return cast(np.ndarray, threatened_by(cfg, state).any(axis=2))  # numpy types any() as bool or array


def can_fire(cfg: SwarmConfig, state: SwarmState) -> np.ndarray:
    """[E, n] bool: an enemy is in my attack sector and I have ammunition."""
    n = cfg.n_per_team
    return state.geometry.in_sector[:, :n, n:].any(axis=2) & (state.ammo[:, :n] > 0)


def _endangered_allies(cfg: SwarmConfig, state: SwarmState) -> np.ndarray:
    """[E, n(me), n(ally)] bool: the ally is in danger and is not me (and I am alive)."""
    n = cfg.n_per_team
    danger = in_danger(cfg, state)
    out = danger[:, None, :] & _red_alive(cfg, state)[:, :, None]
    out &= ~np.eye(n, dtype=bool)
    return out


def macro_mask(cfg: SwarmConfig, state: SwarmState) -> np.ndarray:
    """[E, n, 5] i8 availability of each macro for each red UAV (module docstring)."""
    alive = _red_alive(cfg, state)
    mask = np.zeros(alive.shape + (NUM_MACROS,), np.int8)
    mask[..., CRUISE] = 1
    seen = detected(cfg, state).any(axis=2)
    mask[..., CHASE] = seen
    mask[..., ESCAPE] = seen
    mask[..., FIRE] = can_fire(cfg, state) & alive
    mask[..., SUPPORT] = _endangered_allies(cfg, state).any(axis=2)
    return mask


def low_level_mask(macro: np.ndarray, action_mask: np.ndarray) -> np.ndarray:
    """[E, n, 6] i8: the macro's primitive subset AND the simulator's action mask. Never empty:
    no-op is in every non-Fire subset and a dead UAV's action mask is no-op; for Fire, the
    subset is all six."""
    return SUBSETS[macro] & action_mask


# ---- targets ---------------------------------------------------------------------------------


def _nearest(dist: np.ndarray, ok: np.ndarray, offset: int) -> np.ndarray:
    """[E, n] index (plus offset) of the nearest column where `ok`, -1 where none."""
    d = np.where(ok, dist, np.inf)
    k = np.argmin(d, axis=2)
    has = ok.any(axis=2)
    return np.where(has, k + offset, -1).astype(np.int64)


def macro_targets(cfg: SwarmConfig, state: SwarmState) -> Targets:
    """Each red UAV's target for every macro, from the current state.

    Escape's threat: among the detected enemies, the nearest one that has me inside its attack
    sector, because that is the UAV that can shoot me now; when none does, the nearest detected
    enemy (the one that would turn on me first: the blue heuristic engages the nearest red
    within R).
    """
    n = cfg.n_per_team
    g = state.geometry
    d_blue = g.dist[:, :n, n:]  # [E, n, n]
    seen = detected(cfg, state)
    chase = _nearest(d_blue, seen, n)
    aimed = seen & np.swapaxes(g.in_sector[:, n:, :n], 1, 2)  # j's sector holds i
    escape = np.where(aimed.any(axis=2), _nearest(d_blue, aimed, n), chase)
    fire = _nearest(d_blue, g.in_sector[:, :n, n:], n)
    support = _nearest(g.dist[:, :n, :n], _endangered_allies(cfg, state), 0)
    e = state.pos.shape[0]
    destination = np.broadcast_to(cruise_destination(cfg), (e, n, 2))
    return Targets(destination=destination, chase=chase, escape=escape, fire=fire, support=support)


def target_uav(targets: Targets, macro: np.ndarray) -> np.ndarray:
    """[E, n] i64 the UAV the current macro aims at (-1 for Cruise and for none)."""
    return np.select(
        [macro == CHASE, macro == ESCAPE, macro == FIRE, macro == SUPPORT],
        [targets.chase, targets.escape, targets.fire, targets.support],
        -1,
    )


def target_point(state: SwarmState, targets: Targets, macro: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """([E, n, 2] point, [E, n] present) the current macro aims at: Cruise's destination, or the
    target UAV's position; present is False (and the point my own position) where none."""
    n = macro.shape[1]
    uav = target_uav(targets, macro)
    pos = np.take_along_axis(state.pos, np.maximum(uav, 0)[..., None], axis=1)
    point = np.where((macro == CRUISE)[..., None], targets.destination, pos)
    present = (macro == CRUISE) | (uav >= 0)
    point = np.where(present[..., None], point, state.pos[:, :n])
    return point, present


# ---- intrinsic rewards -----------------------------------------------------------------------


def intrinsic_reward(
    cfg: SwarmConfig,
    before: SwarmState,
    after: SwarmState,
    macro: np.ndarray,
    targets: Targets,
    transition: Transition,
    form: str = "distance",
    death_penalty: float = 0.0,
) -> np.ndarray:
    """[E, n] f32 intrinsic reward of one primitive step taken under `macro` [E, n].

    `targets` are those of `before` (the state the action was chosen in); distances are taken
    in `after`, to the same target UAV (a dead UAV keeps its pose), divided by D.

    form="distance" (the paper, section 4.2): Cruise -d(me, destination), Chase -d(me, target),
    Escape +d(me, threat), Support -d(me, ally).
    form="delta": the change of that term over the step, (d_before - d_after) for approaching
    macros and (d_after - d_before) for Escape: the same ordering of one-step choices, but its
    sum over an episode telescopes, so it neither depends on where the skill started nor makes
    an early end attractive (with the distance form every step costs, so dying stops the cost).
    Fire: +1 per effective shot (a hit, shared kills included) in both forms.

    Zero where I was dead before the step, where my macro has no target, and in arenas whose
    episode was already over (they stand still). `death_penalty` is added where I died in
    this step (the paper has none: 0 by default).
    """
    if form not in REWARD_FORMS:
        raise ValueError(f"intrinsic reward form must be one of {REWARD_FORMS}, got {form!r}")
    n = cfg.n_per_team
    inv_d = 1.0 / cfg.detect_range
    point_after, present = target_point(after, targets, macro)
    d_after = np.linalg.norm(point_after - after.pos[:, :n], axis=-1) * inv_d
    if form == "delta":
        point_before, _ = target_point(before, targets, macro)
        d_before = np.linalg.norm(point_before - before.pos[:, :n], axis=-1) * inv_d
        approach = d_before - d_after
    else:
        approach = -d_after
    reward = np.where(macro == ESCAPE, -approach, approach)
    reward = np.where(present, reward, 0.0)
    reward = np.where(macro == FIRE, transition.hit[:, :n].astype(np.float64), reward)
    acting = before.alive[:, :n] & ~episode_over(cfg, before)[:, None]
    reward = np.where(acting, reward, 0.0)
    if death_penalty:
        reward = reward + death_penalty * (acting & ~after.alive[:, :n])
    return reward.astype(np.float32)
