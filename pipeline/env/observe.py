"""What the red team sees (DESIGN.md section 4): local observations, the critic's state,
action masks and death masks, as pure functions of the state.

Sizes depend only on the scale n and the obstacle count, never on who is alive or seen:
  own features      OWN = 8
  other-UAV slots   M - 1 = 2n - 1, PAIR = 12 features each
  obstacle slots    n_obstacles (zeros when obstacles are off), OBST = 5 features each
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .config import FIRE, NOOP, NUM_ACTIONS, SwarmConfig
from .state import SwarmState

OWN = 8     # x, y, cos h, sin h, speed, ammo, alive, t/T
PAIR = 12   # present, enemy, rel x, rel y, dist, cos dh, sin dh, bearing, its bearing to me,
            # its speed, it is in my sector, I am in its sector
OBST = 5    # present, rel x, rel y, clearance, radius


@dataclass(frozen=True)
class RedView:
    """The red team's inputs for one step, batch first."""

    obs: np.ndarray          # [E, n, obs_dim] f32 local observation o_i
    state: np.ndarray        # [E, n, state_dim] f32 critic input s_i (per cfg.state_mode)
    action_mask: np.ndarray  # [E, n, 6] i8, 1 = available; a dead UAV has only no-op
    alive: np.ndarray        # [E, n] bool, the death mask (False = dead)


def obs_dim(cfg: SwarmConfig) -> int:
    return OWN + PAIR * (cfg.n_agents - 1) + OBST * cfg.n_obstacles


def state_dim(cfg: SwarmConfig) -> int:
    if cfg.state_mode == "concat":
        return cfg.n_per_team * obs_dim(cfg)
    return obs_dim(cfg)


def _others_index(m: int) -> np.ndarray:
    """[M, M-1]: for each i, every j != i in index order (allies first for red)."""
    return np.array([[j for j in range(m) if j != i] for i in range(m)])


def _own_features(cfg: SwarmConfig, s: SwarmState, rows: slice) -> np.ndarray:
    h = s.heading[:, rows]
    return np.stack([
        s.pos[:, rows, 0] / cfg.arena_half, s.pos[:, rows, 1] / cfg.arena_half,
        np.cos(h), np.sin(h),
        (s.speed[:, rows] - cfg.speed_min) / (cfg.speed_max - cfg.speed_min),
        s.ammo[:, rows] / max(cfg.ammo, 1), s.alive[:, rows],
        np.broadcast_to((s.t / cfg.max_steps)[:, None], h.shape),
    ], axis=-1)


def _pair_features(cfg: SwarmConfig, s: SwarmState, rows: slice) -> np.ndarray:
    """[E, r, M, PAIR] every UAV j as seen by each row i (self included; callers drop it)."""
    g = s.geometry
    n, m = cfg.n_per_team, cfg.n_agents
    r = range(m)[rows]
    d_scale = cfg.detect_range
    team = np.arange(m) >= n
    enemy = np.broadcast_to(team[None, :] != team[list(r)][:, None], g.dist[:, rows].shape)
    dh = s.heading[:, None, :] - s.heading[:, rows, None]
    return np.stack([
        np.broadcast_to(s.alive[:, None, :], enemy.shape),
        enemy,
        g.rel_x[:, rows] / d_scale, g.rel_y[:, rows] / d_scale, g.dist[:, rows] / d_scale,
        np.cos(dh), np.sin(dh),
        g.bearing[:, rows] / np.pi,
        np.swapaxes(g.bearing, 1, 2)[:, rows] / np.pi,
        np.broadcast_to(((s.speed - cfg.speed_min) / (cfg.speed_max - cfg.speed_min))[:, None, :], enemy.shape),
        g.in_sector[:, rows],
        np.swapaxes(g.in_sector, 1, 2)[:, rows],
    ], axis=-1).astype(np.float32)


def _obstacle_features(cfg: SwarmConfig, s: SwarmState, rows: slice, local: bool) -> np.ndarray:
    """[E, r, n_obstacles, OBST]; in local observations only obstacles within detection range."""
    e = s.pos.shape[0]
    r = len(range(cfg.n_agents)[rows])
    out = np.zeros((e, r, cfg.n_obstacles, OBST), np.float32)
    k = s.obstacles.shape[1]
    if k == 0:
        return out
    d = s.obstacles[:, None, :, :2] - s.pos[:, rows, None, :]                        # [E, r, K, 2]
    c, sn = np.cos(s.heading[:, rows, None]), np.sin(s.heading[:, rows, None])
    clearance = s.geometry.obstacle_clearance[:, rows]
    present = clearance < cfg.detect_range if local else np.ones_like(clearance, bool)
    feats = np.stack([
        np.ones_like(clearance), (d[..., 0] * c + d[..., 1] * sn) / cfg.detect_range,
        (d[..., 1] * c - d[..., 0] * sn) / cfg.detect_range, clearance / cfg.detect_range,
        s.obstacles[:, None, :, 2].repeat(r, 1) / cfg.detect_range], axis=-1)
    out[:, :, :k] = feats * present[..., None]
    return out


def local_observation(cfg: SwarmConfig, s: SwarmState) -> np.ndarray:
    """[E, n, obs_dim]: UAVs in detection range sorted nearest first, zero padded."""
    n, m = cfg.n_per_team, cfg.n_agents
    red = slice(0, n)
    pairs = _pair_features(cfg, s, red)                                               # [E, n, M, P]
    dist = s.geometry.dist[:, red]
    seen = s.alive[:, None, :] & (dist < cfg.detect_range)
    seen[:, np.arange(n), np.arange(n)] = False
    order = np.argsort(np.where(seen, dist, np.inf), axis=2, kind="stable")[:, :, : m - 1]
    slots = np.take_along_axis(pairs, order[..., None], 2)
    slots *= np.take_along_axis(seen, order, 2)[..., None]
    e = s.pos.shape[0]
    return np.concatenate([
        _own_features(cfg, s, red).astype(np.float32), slots.reshape(e, n, -1),
        _obstacle_features(cfg, s, red, local=True).reshape(e, n, -1)], axis=-1)


def agent_specific_state(cfg: SwarmConfig, s: SwarmState) -> np.ndarray:
    """[E, n, obs_dim]: own features, then every other UAV (seen or not) in a fixed order with
    alive flags, then every obstacle, all relative to agent i (paper section 4.5)."""
    n, m = cfg.n_per_team, cfg.n_agents
    red = slice(0, n)
    pairs = _pair_features(cfg, s, red)
    idx = _others_index(m)[:n]                                                        # [n, M-1]
    others = pairs[:, np.arange(n)[:, None], idx]                                     # [E, n, M-1, P]
    others *= others[..., :1]       # a dead UAV's stale pose is not information
    e = s.pos.shape[0]
    return np.concatenate([
        _own_features(cfg, s, red).astype(np.float32), others.reshape(e, n, -1),
        _obstacle_features(cfg, s, red, local=False).reshape(e, n, -1)], axis=-1)


def concat_state(obs: np.ndarray) -> np.ndarray:
    """[E, n, n * obs_dim]: the ablation's critic input (o_1, ..., o_n) for every agent."""
    e, n, d = obs.shape
    return np.broadcast_to(obs.reshape(e, 1, n * d), (e, n, n * d)).copy()


def action_mask(cfg: SwarmConfig, s: SwarmState) -> np.ndarray:
    """[E, n, 6] i8: fire needs an enemy in the attack sector and ammunition."""
    n = cfg.n_per_team
    alive = s.alive[:, :n]
    mask = np.ones(alive.shape + (NUM_ACTIONS,), np.int8)
    mask[..., FIRE] = s.geometry.in_sector[:, :n].any(axis=2) & (s.ammo[:, :n] > 0)
    mask[~alive] = 0
    mask[..., NOOP] |= ~alive
    return mask


def red_view(cfg: SwarmConfig, s: SwarmState) -> RedView:
    obs = local_observation(cfg, s)
    state = concat_state(obs) if cfg.state_mode == "concat" else agent_specific_state(cfg, s)
    return RedView(obs=obs, state=state, action_mask=action_mask(cfg, s), alive=s.alive[:, :cfg.n_per_team].copy())
