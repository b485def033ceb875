"""Scripted team policies and the registry the blue team's policy is chosen from.

A team policy is `fn(cfg, state, side) -> actions [E, n]` for the UAVs of `side` (0 red,
1 blue); actions of dead UAVs are ignored. The same rules play either side, so the blue
heuristic can also fly red (the calibration of DESIGN.md section 3).
"""

from __future__ import annotations

from typing import Callable

import numpy as np

from pipeline.env import rng
from pipeline.env.config import FIRE, LEFT, NOOP, NUM_ACTIONS, RIGHT, SwarmConfig
from pipeline.env.registry import ENEMY_LOADERS, ENEMY_POLICIES, loadable
from pipeline.env.state import SwarmState

TeamPolicy = Callable[[SwarmConfig, SwarmState, int], np.ndarray]


def register_enemy(name: str, fn: TeamPolicy | None = None):
    """Register a team policy under `name` (usable as a decorator)."""

    def add(f: TeamPolicy) -> TeamPolicy:
        ENEMY_POLICIES[name] = f
        return f

    return add(fn) if fn is not None else add


def get_enemy(name: str, cfg: SwarmConfig | None = None) -> TeamPolicy:
    """The team policy `name`; a loadable name (`policy:<sha256>`) is loaded for scenario
    `cfg`, a fresh policy on every call (it may keep per-arena state)."""
    if name in ENEMY_POLICIES:
        return ENEMY_POLICIES[name]
    ref = loadable(name)
    if ref is None:
        raise ValueError(f"unknown enemy policy {name!r}; registered: {sorted(ENEMY_POLICIES)}")
    prefix, reference = ref
    if prefix not in ENEMY_LOADERS:
        raise ValueError(f"enemy {name!r} needs a loader for {prefix!r} names: import pipeline.zoo first")
    return ENEMY_LOADERS[prefix](reference, cfg)


def sides(cfg: SwarmConfig, side: int) -> tuple[slice, slice]:
    """(own, other) UAV index slices of `side` (0 red, 1 blue)."""
    n = cfg.n_per_team
    own, other = slice(0, n), slice(n, 2 * n)
    return (own, other) if side == 0 else (other, own)


def home_of_enemy(cfg: SwarmConfig, side: int) -> np.ndarray:
    """Centre of the opposing team's start line, (x, y) m."""
    return np.array([cfg.x_max if side == 0 else cfg.x_min, 0.0])


def steer(cfg: SwarmConfig, bearing_error: np.ndarray) -> np.ndarray:
    """Turn toward a bearing when it is off by more than the threshold, else hold course."""
    thr = np.radians(cfg.enemy_turn_threshold_deg)
    return np.where(bearing_error > thr, LEFT, np.where(bearing_error < -thr, RIGHT, NOOP))


def bearing_to_point(state: SwarmState, members: slice, point: np.ndarray) -> np.ndarray:
    """[E, n] angle of a fixed point off each member's heading, rad in [-pi, pi]."""
    d = point - state.pos[:, members]
    ang = np.arctan2(d[..., 1], d[..., 0]) - state.heading[:, members]
    return np.arctan2(np.sin(ang), np.cos(ang))


def would_hit_obstacle(
    cfg: SwarmConfig, state: SwarmState, members: slice, actions: np.ndarray | None = None
) -> np.ndarray:
    """[E, n] the course flown after `actions` (default: hold course) meets an obstacle within
    `enemy_lookahead_steps` steps. By eq. 1 the next move still follows the current heading;
    a turn chosen now bends only the moves after it."""
    if state.obstacles.shape[1] == 0 or cfg.enemy_lookahead_steps == 0:
        return np.zeros(state.pos[:, members, 0].shape, bool)
    k = np.arange(cfg.enemy_lookahead_steps)  # [L]
    v = (state.speed[:, members] * cfg.dt)[..., None]  # [E, n, 1]
    h = state.heading[:, members, None]
    if actions is not None:
        h2 = h + (np.where(actions == LEFT, 1.0, np.where(actions == RIGHT, -1.0, 0.0)) * cfg.phi_max)[..., None]
    else:
        h2 = h
    px = state.pos[:, members, 0, None] + v * np.cos(h) + v * k * np.cos(h2)
    py = state.pos[:, members, 1, None] + v * np.sin(h) + v * k * np.sin(h2)
    ox = state.obstacles[:, None, None, :, 0] - px[..., None]  # [E, n, L, K]
    oy = state.obstacles[:, None, None, :, 1] - py[..., None]
    reach = (state.obstacles[:, None, None, :, 2] + cfg.uav_radius) ** 2
    return (ox * ox + oy * oy < reach).any(axis=(2, 3))


def away_from_obstacle(state: SwarmState, members: slice) -> np.ndarray:
    """[E, n] LEFT when the nearest obstacle's centre lies to the right of the heading, else RIGHT."""
    d = state.obstacles[:, None, :, :2] - state.pos[:, members, None, :]  # [E, n, K, 2]
    nearest = np.argmin((d * d).sum(-1), axis=2)[..., None, None]
    d = np.take_along_axis(d, nearest, 2)[:, :, 0]
    h = state.heading[:, members]
    side = d[..., 1] * np.cos(h) - d[..., 0] * np.sin(h)  # > 0: centre on my left
    return np.where(side > 0, RIGHT, LEFT)


def pursue(cfg: SwarmConfig, state: SwarmState, side: int, engage_range: float) -> np.ndarray:
    """Fire at anything in the sector, else turn toward the nearest enemy within
    `engage_range`, else fly toward the enemy's start line; swerve left from obstacles."""
    own, other = sides(cfg, side)
    geo = state.geometry
    d = np.where(state.alive[:, None, other], geo.dist[:, own, other], np.inf)  # [E, n, n]
    nearest = np.argmin(d, axis=2)
    engaged = np.take_along_axis(d, nearest[..., None], 2)[..., 0] < engage_range
    to_enemy = np.take_along_axis(geo.bearing[:, own, other], nearest[..., None], 2)[..., 0]
    to_home = bearing_to_point(state, own, home_of_enemy(cfg, side))
    return fire_and_swerve(cfg, state, side, steer(cfg, np.where(engaged, to_enemy, to_home)))


def fire_and_swerve(cfg: SwarmConfig, state: SwarmState, side: int, actions: np.ndarray) -> np.ndarray:
    """`actions` with FIRE wherever an enemy is in the sector and ammunition is left, then a
    swerve wherever the course would meet an obstacle: the last lines of every scripted team."""
    own, other = sides(cfg, side)
    can_fire = state.geometry.in_sector[:, own, other].any(axis=2) & (state.ammo[:, own] > 0)
    actions = np.where(can_fire, FIRE, actions)
    if state.obstacles.shape[1] == 0:
        return actions
    return np.where(would_hit_obstacle(cfg, state, own, actions), away_from_obstacle(state, own), actions)


@register_enemy("heuristic")
def heuristic(cfg: SwarmConfig, state: SwarmState, side: int) -> np.ndarray:
    """The paper's enemy: attack the nearest opponent within attack range R (section 5.1)."""
    return pursue(cfg, state, side, engage_range=cfg.attack_range)


@register_enemy("pursuit")
def pursuit(cfg: SwarmConfig, state: SwarmState, side: int) -> np.ndarray:
    """Turn toward the nearest *detected* opponent and fire when possible (a red reference)."""
    return pursue(cfg, state, side, engage_range=cfg.detect_range)


@register_enemy("idle")
def idle(cfg: SwarmConfig, state: SwarmState, side: int) -> np.ndarray:
    """Fly straight and never fire: a target for sanity checks of learners."""
    return np.zeros(state.alive[:, sides(cfg, side)[0]].shape, np.int64)


@register_enemy("random")
def uniform_random(cfg: SwarmConfig, state: SwarmState, side: int) -> np.ndarray:
    """Uniform primitive actions, from the arena's own stream so runs stay reproducible."""
    own, _ = sides(cfg, side)
    m = state.alive[:, own].shape[1]
    u = rng.per_uav(state, m, rng.TEAM_POLICY + side)
    return np.minimum((u * NUM_ACTIONS).astype(np.int64), NUM_ACTIONS - 1)
