"""The blue team's face: the arena seen from blue as if blue were red.

The scenario is symmetric under a 180-degree rotation about the arena's centre (x -> -x,
y -> -y, heading -> heading + pi) that swaps the teams: blue's start line becomes red's, and
blue UAV j lands in red's slot n-1-j, where red's UAV n-1-j starts (the start lines run the
other way round after the rotation). Over all 2n UAVs that is one reversal of the index order.
Body-frame quantities (relative positions, distances, bearings, sectors) are unchanged by a
rotation, and so are the turn directions: LEFT stays LEFT.

So every function written for the red team (observations and masks, `pipeline.env.observe`;
the hierarchy's macro masks, targets and intrinsic observations; a learned policy) serves blue
on `mirror_state(cfg, state)`, and its actions are blue's read back in reverse order
(`either_side`). The geometry is permuted, not recomputed, so what red-side code reads of it
is exactly what blue's own functions would read.

Draws: red-side code that draws from the arena's streams (`pipeline.env.rng.per_uav`) keys
them on the state's seed, so the mirrored state carries `rng.mirrored_seed(seed)`: a red-side
random policy flying blue draws from other streams than the same policy flying red.
"""

from __future__ import annotations

from typing import Callable

import numpy as np

from pipeline.env import rng
from pipeline.env.config import SwarmConfig
from pipeline.env.state import Geometry, SwarmState, wrap_angle


def check_symmetric(cfg: SwarmConfig) -> None:
    """The rotation maps the scenario onto itself only when the start lines are opposite."""
    if cfg.x_min != -cfg.x_max:
        raise ValueError(
            f"the blue side is the mirrored red side only when x_min == -x_max (got x_min={cfg.x_min}, "
            f"x_max={cfg.x_max})"
        )


def mirror_state(cfg: SwarmConfig, s: SwarmState) -> SwarmState:
    """The state rotated by 180 degrees with the teams swapped (module docstring): UAV k of the
    result is UAV 2n-1-k of `s`, so its red team is `s`'s blue team. The inverse of itself,
    up to the rounding of heading + pi."""
    check_symmetric(cfg)
    flip = slice(None, None, -1)
    g = s.geometry
    obstacles = s.obstacles.copy()
    obstacles[..., :2] *= -1.0
    return SwarmState(
        pos=np.ascontiguousarray(-s.pos[:, flip]),
        heading=wrap_angle(s.heading[:, flip] + np.pi),
        speed=np.ascontiguousarray(s.speed[:, flip]),
        alive=np.ascontiguousarray(s.alive[:, flip]),
        ammo=np.ascontiguousarray(s.ammo[:, flip]),
        obstacles=obstacles,
        t=s.t,
        episode=s.episode,
        arena=s.arena,
        seed=rng.mirrored_seed(s.seed),
        geometry=Geometry(
            rel_x=np.ascontiguousarray(g.rel_x[:, flip, flip]),
            rel_y=np.ascontiguousarray(g.rel_y[:, flip, flip]),
            dist=np.ascontiguousarray(g.dist[:, flip, flip]),
            bearing=np.ascontiguousarray(g.bearing[:, flip, flip]),
            in_sector=np.ascontiguousarray(g.in_sector[:, flip, flip]),
            obstacle_clearance=np.ascontiguousarray(g.obstacle_clearance[:, flip]),
        ),
    )


RedTeam = Callable[[SwarmConfig, SwarmState], np.ndarray]
"""A policy written for the red team: `fn(cfg, state) -> actions [E, n]` of UAVs 0..n-1."""


def either_side(red_team: RedTeam, name: str | None = None) -> Callable[[SwarmConfig, SwarmState, int], np.ndarray]:
    """A red-side policy as a team policy `fn(cfg, state, side)`: as it is for side 0, on the
    mirrored state for side 1 (blue UAV j acts as red slot n-1-j)."""

    def team(cfg: SwarmConfig, state: SwarmState, side: int) -> np.ndarray:
        if side == 0:
            return np.asarray(red_team(cfg, state))
        if side != 1:
            raise ValueError(f"side must be 0 (red) or 1 (blue), got {side!r}")
        return np.ascontiguousarray(np.asarray(red_team(cfg, mirror_state(cfg, state)))[:, ::-1])

    team.__name__ = str(name or getattr(red_team, "__name__", "team"))
    for memory in ("state_dict", "load_state_dict"):  # a stateful team's checkpoint (pipeline.training.league)
        if hasattr(red_team, memory):
            setattr(team, memory, getattr(red_team, memory))
    return team
