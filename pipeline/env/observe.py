"""What the red team sees (DESIGN.md section 4): local observations, the critic's state,
action masks and death masks, as pure functions of the state.

Sizes depend only on the scale n and the obstacle count, never on who is alive or seen:
  own features      OWN = 8
  other-UAV slots   M - 1 = 2n - 1, PAIR = 12 features each, stored feature-major:
                    for each feature, its value in every slot
  obstacle slots    n_obstacles (zeros when obstacles are off), OBST = 5 features each
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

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


def _own_features(cfg: SwarmConfig, s: SwarmState) -> np.ndarray:
    """[E, n, OWN] f32."""
    n = cfg.n_per_team
    out = np.empty(s.alive[:, :n].shape + (OWN,), np.float32)
    h = s.heading[:, :n]
    out[..., 0] = s.pos[:, :n, 0] / cfg.arena_half
    out[..., 1] = s.pos[:, :n, 1] / cfg.arena_half
    out[..., 2] = np.cos(h)
    out[..., 3] = np.sin(h)
    out[..., 4] = (s.speed[:, :n] - cfg.speed_min) / (cfg.speed_max - cfg.speed_min)
    out[..., 5] = s.ammo[:, :n] / max(cfg.ammo, 1)
    out[..., 6] = s.alive[:, :n]
    out[..., 7] = (s.t / cfg.max_steps)[:, None]
    return out


def pair_features(cfg: SwarmConfig, s: SwarmState) -> np.ndarray:
    """[E, n, PAIR, M + 1] f32: every UAV j (self included) as seen by red UAV i, and a last
    all-zero column that empty slots point at.

    Feature-major per agent, so that gathering slots copies runs of M values, not scalars.
    """
    g = s.geometry
    n, m = cfg.n_per_team, cfg.n_agents
    out = np.empty((s.pos.shape[0], n, PAIR, m + 1), np.float32)
    inv_d = 1.0 / cfg.detect_range
    c, sn = np.cos(s.heading), np.sin(s.heading)
    out[:, :, 0, :m] = s.alive[:, None, :]
    out[:, :, 1, :m] = np.arange(m) >= n
    out[:, :, 2, :m] = g.rel_x[:, :n] * inv_d
    out[:, :, 3, :m] = g.rel_y[:, :n] * inv_d
    out[:, :, 4, :m] = g.dist[:, :n] * inv_d
    out[:, :, 5, :m] = c[:, None, :] * c[:, :n, None] + sn[:, None, :] * sn[:, :n, None]   # cos(h_j - h_i)
    out[:, :, 6, :m] = sn[:, None, :] * c[:, :n, None] - c[:, None, :] * sn[:, :n, None]   # sin(h_j - h_i)
    out[:, :, 7, :m] = g.bearing[:, :n] * (1 / np.pi)
    out[:, :, 8, :m] = np.swapaxes(g.bearing[:, :, :n], 1, 2) * (1 / np.pi)
    out[:, :, 9, :m] = ((s.speed - cfg.speed_min) / (cfg.speed_max - cfg.speed_min))[:, None, :]
    out[:, :, 10, :m] = g.in_sector[:, :n]
    out[:, :, 11, :m] = np.swapaxes(g.in_sector[:, :, :n], 1, 2)
    out[..., m] = 0.0
    return out


def _obstacle_features(cfg: SwarmConfig, s: SwarmState, local: bool) -> np.ndarray:
    """[E, n, n_obstacles * OBST]; in local observations only obstacles within detection range."""
    n = cfg.n_per_team
    e = s.pos.shape[0]
    out = np.zeros((e, n, cfg.n_obstacles, OBST), np.float32)
    k = s.obstacles.shape[1]
    if k:
        d = s.obstacles[:, None, :, :2] - s.pos[:, :n, None, :]                   # [E, n, K, 2]
        c, sn = np.cos(s.heading[:, :n, None]), np.sin(s.heading[:, :n, None])
        clearance = s.geometry.obstacle_clearance[:, :n]
        present = clearance < cfg.detect_range if local else np.ones_like(clearance, bool)
        inv_d = 1.0 / cfg.detect_range
        out[:, :, :k, 0] = 1.0
        out[:, :, :k, 1] = (d[..., 0] * c + d[..., 1] * sn) * inv_d
        out[:, :, :k, 2] = (d[..., 1] * c - d[..., 0] * sn) * inv_d
        out[:, :, :k, 3] = clearance * inv_d
        out[:, :, :k, 4] = s.obstacles[:, None, :, 2] * inv_d
        out[:, :, :k] *= present[..., None]
    return out.reshape(e, n, -1)


@lru_cache(maxsize=64)
def _slot_offsets(n: int, m: int, arenas: int) -> np.ndarray:
    """[arenas, n, PAIR, 1] offsets of the (arena, i, feature) rows of `pair_features`."""
    rows = np.arange(arenas)[:, None, None] * n * PAIR + np.arange(n)[:, None] * PAIR + np.arange(PAIR)
    out = rows[..., None] * (m + 1)
    out.setflags(write=False)
    return out


def _gather_slots(pairs: np.ndarray, slot_uav: np.ndarray) -> np.ndarray:
    """[E, n, PAIR, S] features of UAV slot_uav[e, i, k] in slot k; index M gives zeros."""
    e, n, _, m1 = pairs.shape
    flat = _slot_offsets(n, m1 - 1, e) + slot_uav[:, :, None, :]
    return pairs.reshape(-1).take(flat)


def local_observation(cfg: SwarmConfig, s: SwarmState, pairs: np.ndarray | None = None,
                      out: np.ndarray | None = None) -> np.ndarray:
    """[E, n, obs_dim]: UAVs in detection range sorted nearest first, zero padded."""
    n, m = cfg.n_per_team, cfg.n_agents
    pairs = pair_features(cfg, s) if pairs is None else pairs
    dist = np.where(s.alive[:, None, :], s.geometry.dist[:, :n], np.inf)
    dist[:, np.arange(n), np.arange(n)] = np.inf
    dist[dist >= cfg.detect_range] = np.inf
    order = np.argsort(dist, axis=2, kind="stable")[:, :, : m - 1]                      # [E, n, M-1]
    seen = np.isfinite(np.take_along_axis(dist, order, 2))
    slots = _gather_slots(pairs, np.where(seen, order, m))
    return _assemble(cfg, s, slots, _obstacle_features(cfg, s, local=True), out)


@lru_cache(maxsize=64)
def _others_offsets(n: int, m: int) -> np.ndarray:
    """[n, PAIR, M-1] offsets, in one arena's block of `pair_features`, of every j != i in
    index order (allies first)."""
    others = np.array([[j for j in range(m) if j != i] for i in range(n)])             # [n, M-1]
    out = _slot_offsets(n, m, 1)[0] + others[:, None, :]
    out.setflags(write=False)
    return out


def agent_specific_state(cfg: SwarmConfig, s: SwarmState, pairs: np.ndarray | None = None,
                         out: np.ndarray | None = None) -> np.ndarray:
    """[E, n, obs_dim]: own features, then every other UAV (seen or not) in a fixed order with
    alive flags, then every obstacle, all relative to agent i (paper section 4.5)."""
    n, m = cfg.n_per_team, cfg.n_agents
    e = s.pos.shape[0]
    pairs = pair_features(cfg, s) if pairs is None else pairs
    # One index for every arena (a static take), then dead UAVs zeroed by their alive flag:
    # a dead UAV's stale pose is not information.
    others = pairs.reshape(e, -1).take(_others_offsets(n, m), axis=1)                   # [E, n, PAIR, M-1]
    others *= others[:, :, :1, :]
    return _assemble(cfg, s, others, _obstacle_features(cfg, s, local=False), out)


def _assemble(cfg: SwarmConfig, s: SwarmState, slots: np.ndarray, obstacles: np.ndarray,
              out: np.ndarray | None) -> np.ndarray:
    """own | slots | obstacles along the last axis, written into `out` when given."""
    e, n = slots.shape[:2]
    if out is None:
        out = np.empty((e, n, obs_dim(cfg)), np.float32)
    a, b = OWN, OWN + slots.shape[2] * slots.shape[3]
    out[..., :a] = _own_features(cfg, s)
    out[..., a:b] = slots.reshape(e, n, -1)
    out[..., b:] = obstacles
    return out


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


# Observations are built over blocks of arenas so that their temporaries stay in cache:
# at 10v10 and E=1024 this is about 1.4x faster than one pass over the whole batch.
BLOCK = 128


def arena_block(s: SwarmState, lo: int, hi: int) -> SwarmState:
    """Arenas lo..hi-1 of a state, as views (no copy)."""
    g = s.geometry
    return SwarmState(
        pos=s.pos[lo:hi], heading=s.heading[lo:hi], speed=s.speed[lo:hi], alive=s.alive[lo:hi],
        ammo=s.ammo[lo:hi], obstacles=s.obstacles[lo:hi], t=s.t[lo:hi], episode=s.episode[lo:hi],
        arena=s.arena[lo:hi], seed=s.seed,
        geometry=type(g)(**{k: v[lo:hi] for k, v in vars(g).items()}))


def red_view(cfg: SwarmConfig, s: SwarmState) -> RedView:
    e, n = s.alive.shape[0], cfg.n_per_team
    obs = np.empty((e, n, obs_dim(cfg)), np.float32)
    state = np.empty((e, n, state_dim(cfg)), np.float32)
    for lo in range(0, e, BLOCK):
        block = arena_block(s, lo, min(lo + BLOCK, e))
        pairs = pair_features(cfg, block)
        local_observation(cfg, block, pairs, out=obs[lo:lo + BLOCK])
        if cfg.state_mode == "concat":
            state[lo:lo + BLOCK] = concat_state(obs[lo:lo + BLOCK])
        else:
            agent_specific_state(cfg, block, pairs, out=state[lo:lo + BLOCK])
    return RedView(obs=obs, state=state, action_mask=action_mask(cfg, s), alive=s.alive[:, :n].copy())
