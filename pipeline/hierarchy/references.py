"""Macro-level reference policies: the expert rules, a macro script, "Chase, Fire", random.

A macro policy is `policy(cfg, state, macro_mask) -> macros [E, n]` (i64) over the red team;
every policy here only chooses available macros (`macro_mask` [E, n, 5]). They are the
reference lines of the win-rate figures (DESIGN.md section 6) and sanity checks of the learned
high level.

Situation assessment (`assess`, used by the expert): red i against its nearest detected enemy
j. With alpha = |bearing of j off my heading| and psi = |bearing of me off j's heading|, both in
[0, pi], the *turns* each side needs before the other is inside its attack sector are

    my_turns  = ceil(max(alpha - beta/2, 0) / phi_max)
    its_turns = ceil(max(psi   - beta/2, 0) / phi_max)

(angular advantage, in steps: at 30 deg per step and a 60 deg sector, 0 .. 5). Local numbers:
A = alive reds within D of me (me included), B = alive blues within D of me. The situation is
*favourable* when any of:

1. my_turns < its_turns (I can aim first), or my_turns == its_turns and A > B (an even duel,
   but we outnumber them here). A head-on meeting at even numbers is NOT favourable: both get
   their sectors at the same moment, a coin toss at p_kill each way;
2. j circles near the centre of our start line (within `loiter_radius`): the enemy flies there
   and loiters in tight turns, so it cannot hold its nose on an attacker;
3. t >= `commit_step`: time pressure, since a draw is not a win.

Rules 2 and 3 are what a human learns from watching this enemy (it flies to our start line and
loiters there); rule 1 alone escapes too often and ends in draws (see `calibrate`).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import numpy as np

from pipeline.env import rng
from pipeline.env.config import SwarmConfig
from pipeline.env.policies import home_of_enemy
from pipeline.env.state import BLUE, SwarmState
from pipeline.hierarchy.macros import CHASE, CRUISE, ESCAPE, FIRE, SUPPORT, detected, macro_targets

MacroPolicy = Callable[[SwarmConfig, SwarmState, np.ndarray], np.ndarray]


def _checked(macros: np.ndarray, mask: np.ndarray) -> np.ndarray:
    """Any unavailable choice becomes Cruise (always available)."""
    macros = np.asarray(macros, np.int64)
    ok = np.take_along_axis(mask, macros[..., None], 2)[..., 0] > 0
    return np.where(ok, macros, CRUISE)


def _avail(mask: np.ndarray, macro: int) -> np.ndarray:
    return mask[..., macro] > 0


# ---- situation assessment ----------------------------------------------------------------------


@dataclass(frozen=True)
class Situation:
    """Red i against its nearest detected enemy (zeros where none is detected)."""

    seen: np.ndarray  # [E, n] bool an enemy is detected
    target: np.ndarray  # [E, n] i64 that enemy's UAV index, -1 where none
    distance: np.ndarray  # [E, n] f64 m, to it
    my_turns: np.ndarray  # [E, n] i64 turns I need to have it in my sector
    its_turns: np.ndarray  # [E, n] i64 turns it needs to have me in its sector
    allies: np.ndarray  # [E, n] i64 alive reds within D of me, me included
    enemies: np.ndarray  # [E, n] i64 alive blues within D of me
    loitering: np.ndarray  # [E, n] bool it is within loiter_radius of our start line's centre


def assess(cfg: SwarmConfig, state: SwarmState, loiter_radius: float = 300.0) -> Situation:
    """The situation assessment of the module docstring."""
    n = cfg.n_per_team
    g = state.geometry
    target = macro_targets(cfg, state).chase
    seen = target >= 0
    k = np.maximum(target, 0)[..., None]
    alpha = np.abs(np.take_along_axis(g.bearing[:, :n], k, 2)[..., 0]).astype(np.float64)
    psi = np.abs(np.take_along_axis(np.swapaxes(g.bearing[:, :, :n], 1, 2), k, 2)[..., 0]).astype(np.float64)
    turns = lambda a: np.ceil(np.maximum(a - cfg.half_beta, 0.0) / cfg.phi_max - 1e-4).astype(np.int64)  # noqa: E731
    near = g.dist[:, :n, :n] < np.float32(cfg.detect_range)
    near &= state.alive[:, None, :n] & state.alive[:, :n, None]
    allies = near.sum(2)  # me included (d = 0)
    enemies = detected(cfg, state).sum(2)
    tpos = np.take_along_axis(state.pos, k, axis=1)  # [E, n, 2]
    loitering = np.linalg.norm(tpos - home_of_enemy(cfg, BLUE), axis=-1) < loiter_radius
    distance = np.take_along_axis(g.dist[:, :n], k, 2)[..., 0].astype(np.float64)
    zero = lambda a: np.where(seen, a, 0).astype(a.dtype)  # noqa: E731
    return Situation(
        seen=seen,
        target=target,
        distance=zero(distance),
        my_turns=zero(turns(alpha)),
        its_turns=zero(turns(psi)),
        allies=allies,
        enemies=zero(enemies),
        loitering=seen & loitering,
    )


def favourable(cfg: SwarmConfig, state: SwarmState, sit: Situation, commit_step: int) -> np.ndarray:
    """[E, n] bool, rules 1-3 of the module docstring (False where no enemy is detected)."""
    duel = (sit.my_turns < sit.its_turns) | ((sit.my_turns == sit.its_turns) & (sit.allies > sit.enemies))
    late = (state.t >= commit_step)[:, None]
    return sit.seen & (duel | sit.loitering | late)


# ---- the policies ------------------------------------------------------------------------------


@dataclass(frozen=True)
class ExpertRules:
    """The expert macro policy (paper section 3.3 and the Fig. 4 narrative, as rules):

    1. Fire when Fire is available (an enemy in my sector, ammo left);
    2. else, with an enemy detected: Chase it when the situation is favourable (module
       docstring), else Escape from it;
    3. else Support an ally in danger;
    4. else Cruise toward the enemy's start line.

    Tuned on seed 1 (`pipeline.hierarchy.calibrate`), reported on the calibration seed.
    """

    loiter_radius: float = 300.0
    """m around our start line's centre inside which an enemy counts as loitering."""
    commit_step: int = 120
    """From this step on every detected enemy is chased."""

    def __call__(self, cfg: SwarmConfig, state: SwarmState, mask: np.ndarray) -> np.ndarray:
        sit = assess(cfg, state, self.loiter_radius)
        fav = favourable(cfg, state, sit, self.commit_step)
        out = np.full(sit.seen.shape, CRUISE, np.int64)
        out = np.where(_avail(mask, SUPPORT), SUPPORT, out)
        out = np.where(sit.seen, np.where(fav, CHASE, ESCAPE), out)
        out = np.where(_avail(mask, FIRE), FIRE, out)
        return _checked(out, mask)


expert = ExpertRules()


def escape_then_chase(switch_step: int = 90) -> MacroPolicy:
    """DESIGN.md's macro script: Fire whenever a target is in the sector; otherwise Escape from
    the nearest detected enemy before step `switch_step` and Chase it from then on; Cruise when
    no enemy is detected."""

    def policy(cfg: SwarmConfig, state: SwarmState, mask: np.ndarray) -> np.ndarray:
        late = (state.t >= switch_step)[:, None]
        out = np.where(late, CHASE, ESCAPE)
        out = np.where(_avail(mask, CHASE), out, CRUISE)  # Chase and Escape go together
        out = np.where(_avail(mask, FIRE), FIRE, out)
        return _checked(out, mask)

    policy.__name__ = f"escape_then_chase_{switch_step}"
    return policy


def chase_fire(cfg: SwarmConfig, state: SwarmState, mask: np.ndarray) -> np.ndarray:
    """The trivial rule: Fire when available, else Chase the nearest detected enemy, else Cruise."""
    out = np.where(_avail(mask, CHASE), CHASE, CRUISE)
    out = np.where(_avail(mask, FIRE), FIRE, out)
    return _checked(out, mask)


def random_policy(salt: int = 0) -> MacroPolicy:
    """Uniform over the available macros, drawn from the arena's counter-based stream
    (seed, arena, episode, step, agent), so a run is reproducible whatever the batch size.
    Different `salt`s give independent random policies."""

    def policy(cfg: SwarmConfig, state: SwarmState, mask: np.ndarray) -> np.ndarray:
        n = mask.shape[1]
        u = rng.per_uav(state, n, rng.MACRO_POLICY + 100 * salt)
        return _checked(rng.kth_allowed(mask, u), mask)

    policy.__name__ = f"random_{salt}"
    return policy


random_macros = random_policy()

REFERENCES: dict[str, MacroPolicy] = {
    "expert": expert,
    "random": random_macros,
    "escape_then_chase": escape_then_chase(90),
    "chase_fire": chase_fire,
}
