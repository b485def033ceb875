"""The opponent panel's tactics: scripted team policies beyond the paper's enemy (docs/panel.md).

Each is a pure, deterministic `fn(cfg, state, side) -> actions [E, n]` like the policies of
`pipeline.env.policies`, registered as a blue enemy under its name; any phase is derived from
the state (the step `t`, distances), never kept between steps. All fire whenever an enemy is
in the sector and swerve from obstacles as `pursue` does. The numbers they use are the
scenario's own (R, beta, D, the start lines), so they hold at any scale:

- `evade`: run from the nearest enemy's attack sector, strike when it has turned away;
- `flank`: two wings sweep wide to either side of midfield, then converge;
- `hold`: circle the own start line and engage only enemies inside the guarded zone;
- `swarm`: every member steers at one enemy (the one nearest the team's centroid).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from pipeline.env.config import ACCEL, NOOP, SwarmConfig
from pipeline.env.policies import (
    bearing_to_point,
    fire_and_swerve,
    home_of_enemy,
    register_enemy,
    sides,
    steer,
)
from pipeline.env.state import SwarmState, wrap_angle

THREAT_MARGIN = 1.5
"""`evade` treats R times this as the reach of an enemy's sector [ours]."""
THREAT_MARGIN_DEG = 15.0
"""... and beta/2 plus this as its half angle, deg [ours]: a sector one turn away is a threat."""


@dataclass(frozen=True)
class Nearest:
    """Each own UAV's nearest alive enemy ([E, n]; distance inf where none is left)."""

    dist: np.ndarray  # m
    bearing: np.ndarray  # rad, the enemy off my heading
    aspect: np.ndarray  # rad, me off the enemy's heading (small: I am in front of its nose)
    heading: np.ndarray  # rad, the enemy's heading


def nearest_enemy(cfg: SwarmConfig, state: SwarmState, side: int) -> Nearest:
    own, other = sides(cfg, side)
    geo = state.geometry
    d = np.where(state.alive[:, None, other], geo.dist[:, own, other], np.inf)  # [E, n, n]
    k = np.argmin(d, axis=2)[..., None]

    def pick(a: np.ndarray) -> np.ndarray:
        return np.take_along_axis(a, k, 2)[..., 0]

    aspect = geo.bearing[:, other, own].swapaxes(1, 2)  # [e, i, j]: i seen from j
    heading = np.broadcast_to(state.heading[:, None, other], d.shape)
    return Nearest(pick(d), pick(geo.bearing[:, own, other]), pick(aspect), pick(heading))


def act(
    cfg: SwarmConfig, state: SwarmState, side: int, bearing_error: np.ndarray, hurry: np.ndarray | bool = False
) -> np.ndarray:
    """Steer by `bearing_error` (accelerating where `hurry` and already on course), fire when an
    enemy is in the sector, swerve from obstacles: the common last lines of every tactic."""
    actions = steer(cfg, bearing_error)
    return fire_and_swerve(cfg, state, side, np.where(hurry & (actions == NOOP), ACCEL, actions))


@register_enemy("evade")
def evade(cfg: SwarmConfig, state: SwarmState, side: int) -> np.ndarray:
    """Sector-aware hit and run: when the nearest enemy has me inside its sector plus a margin
    (1.5 R, beta/2 + 15 deg), run directly away from it, accelerating once on course (at full
    speed it outruns a UAV that keeps its speed), unless we are nose to nose inside R, a duel
    fought either way; otherwise turn in on it when it is within D (it has turned away, or is
    still far), else fly toward its start line."""
    own, _ = sides(cfg, side)
    near = nearest_enemy(cfg, state, side)
    cone = cfg.half_beta + np.radians(THREAT_MARGIN_DEG)
    threatened = (near.dist < THREAT_MARGIN * cfg.attack_range) & (np.abs(near.aspect) < cone)
    threatened &= (np.abs(near.bearing) >= cone) | (near.dist >= cfg.attack_range)
    to_home = bearing_to_point(state, own, home_of_enemy(cfg, side))
    strike = np.where(near.dist < cfg.detect_range, near.bearing, to_home)
    return act(cfg, state, side, np.where(threatened, wrap_angle(near.bearing + np.pi), strike), hurry=threatened)


def flank_steps(cfg: SwarmConfig) -> float:
    """`flank`'s wide phase: the time to fly from the start line's centre to a waypoint at the
    initial speed, s / dt steps."""
    gap = cfg.x_max - cfg.x_min
    return float(np.hypot(gap / 2, gap / 2) / (cfg.speed_init * cfg.dt))


@register_enemy("flank")
def flank(cfg: SwarmConfig, state: SwarmState, side: int) -> np.ndarray:
    """Two wings (the lower and upper half of the start line) fly at full speed to waypoints at
    midfield, half the line gap out to either side, and wait there until `flank_steps` have
    passed; then both converge on the nearest enemy within D (else fly toward its start line).
    An enemy within R is engaged at once, in either phase."""
    own, _ = sides(cfg, side)
    n = cfg.n_per_team
    wing = np.where(np.arange(n) < n / 2, -1.0, 1.0)  # slots are ordered by y on both lines
    gap = cfg.x_max - cfg.x_min
    waypoint = np.stack([np.full(n, (cfg.x_min + cfg.x_max) / 2), wing * gap / 2], axis=1)  # [n, 2]
    near = nearest_enemy(cfg, state, side)
    wide = (state.t[:, None] < flank_steps(cfg)) & (near.dist >= cfg.attack_range)
    to_home = bearing_to_point(state, own, home_of_enemy(cfg, side))
    converge = np.where(near.dist < cfg.detect_range, near.bearing, to_home)
    return act(cfg, state, side, np.where(wide, bearing_to_point(state, own, waypoint), converge), hurry=wide)


@register_enemy("hold")
def hold(cfg: SwarmConfig, state: SwarmState, side: int) -> np.ndarray:
    """Home guard: circle the centre of the own start line counter-clockwise at radius R (the
    course blends the tangent with a pull toward the circle); turn toward the nearest enemy
    that is inside the guarded zone (within D of that centre), and only then."""
    own, other = sides(cfg, side)
    home = home_of_enemy(cfg, 1 - side)
    off = state.pos[:, own] - home  # [E, n, 2]
    r = np.hypot(off[..., 0], off[..., 1])
    pull = np.clip(r / cfg.attack_range - 1.0, -1.0, 1.0)  # -1 at the centre, +1 at 2 R and beyond
    loiter = np.arctan2(off[..., 1], off[..., 0]) + (0.5 + 0.5 * pull) * np.pi
    geo = state.geometry
    from_home = state.pos[:, other] - home
    intruder = state.alive[:, other] & (np.hypot(from_home[..., 0], from_home[..., 1]) < cfg.detect_range)
    d = np.where(intruder[:, None, :], geo.dist[:, own, other], np.inf)  # [E, n, n]
    k = np.argmin(d, axis=2)[..., None]
    engaged = np.take_along_axis(d, k, 2)[..., 0] < np.inf
    to_intruder = np.take_along_axis(geo.bearing[:, own, other], k, 2)[..., 0]
    return act(cfg, state, side, np.where(engaged, to_intruder, wrap_angle(loiter - state.heading[:, own])))


@register_enemy("swarm")
def swarm(cfg: SwarmConfig, state: SwarmState, side: int) -> np.ndarray:
    """Focus: every member steers at the same enemy, the one nearest the centroid of the team's
    alive members, once it is within D of that centroid (else all fly toward its start line)."""
    own, other = sides(cfg, side)
    alive = state.alive[:, own, None]
    centroid = (state.pos[:, own] * alive).sum(1) / np.maximum(alive.sum(1), 1)  # [E, 2]
    gap = state.pos[:, other] - centroid[:, None]  # [E, n, 2]
    d = np.where(state.alive[:, other], np.hypot(gap[..., 0], gap[..., 1]), np.inf)  # [E, n]
    target = np.argmin(d, axis=1)  # [E]
    on_target = np.take_along_axis(d, target[:, None], 1) < cfg.detect_range  # [E, 1]
    k = np.broadcast_to(target[:, None, None], (*state.alive[:, own].shape, 1))
    to_target = np.take_along_axis(state.geometry.bearing[:, own, other], k, 2)[..., 0]
    to_home = bearing_to_point(state, own, home_of_enemy(cfg, side))
    return act(cfg, state, side, np.where(on_target, to_target, to_home))
