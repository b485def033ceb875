"""What the red team sees (DESIGN.md section 4): local observations, the critic's state,
action masks and death masks, as pure functions of the state.

Sizes depend only on the scale n and the obstacle count, never on who is alive or seen:
  own features      OWN = 8
  other-UAV slots   S = min(2n - 1, observe_nearest = 19), PAIR = 12 features each (slot
                    after slot): every other UAV up to 10 vs 10, the nearest 19 beyond
  obstacle slots    n_obstacles (zeros when obstacles are off), OBST = 5 features each
"""

from __future__ import annotations

from dataclasses import dataclass, fields
from functools import lru_cache
from typing import Any

import numpy as np

from pipeline.env.config import FIRE, NOOP, NUM_ACTIONS, SwarmConfig
from pipeline.env.state import SwarmState, select_arenas

OWN = 8  # x, y, cos h, sin h, speed, ammo, alive, t/T
PAIR = 12  # present, enemy, rel x, rel y, dist, cos dh, sin dh, bearing, its bearing to me,
# its speed, it is in my sector, I am in its sector
OBST = 5  # present, rel x, rel y, clearance, radius


@dataclass(frozen=True)
class RedView:
    """The red team's inputs for one step, batch first. `arena`, `episode` and `t` say which
    arena, episode and time each row is (`red_view` fills them from the state; None where a
    view is built by hand): a recurrent policy keys its memory on them (`pipeline.agents.memory`)."""

    obs: np.ndarray  # [E, n, obs_dim] f32 local observation o_i
    state: np.ndarray  # [E, n, state_dim] f32 critic input s_i (per cfg.state_mode)
    action_mask: np.ndarray  # [E, n, 6] i8, 1 = available; a dead UAV has only no-op
    alive: np.ndarray  # [E, n] bool, the death mask (False = dead)
    arena: np.ndarray | None = None  # [E] i64 the arena's id in its stream (SwarmState.arena)
    episode: np.ndarray | None = None  # [E] i64 its current episode (SwarmState.episode)
    t: np.ndarray | None = None  # [E] i32 steps taken in that episode (SwarmState.t)


def view_rows(view: RedView, rows: np.ndarray) -> RedView:
    """The rows `rows` (an index array) of a view, every field (None stays None)."""
    parts: dict[str, Any] = {}
    for f in fields(view):
        v = getattr(view, f.name)
        parts[f.name] = None if v is None else v[rows]
    return RedView(**parts)


def obs_dim(cfg: SwarmConfig) -> int:
    return OWN + PAIR * cfg.other_slots + OBST * cfg.n_obstacles


def state_dim(cfg: SwarmConfig) -> int:
    if cfg.state_mode == "concat":
        return cfg.n_per_team * obs_dim(cfg)
    return obs_dim(cfg)


BOUND_SLACK = 1e-4  # float32 rounding: cos(a)cos(b) + sin(a)sin(b) can come out at 1 + 1e-7


def observation_bounds(cfg: SwarmConfig, local: bool = True) -> tuple[np.ndarray, np.ndarray]:
    """(low, high), each (obs_dim,) f32: the range of every feature of a local observation
    (`local`: other UAVs and obstacles only within the detection range D) or of an
    agent-specific state row (everything, anywhere in the arena). The functions below divide
    positions by the arena's half width, distances by D and angles by pi; widened by BOUND_SLACK."""
    r = cfg.obstacle_radius / cfg.detect_range
    span = 1.0 if local else 2 * np.sqrt(2) * cfg.arena_half / cfg.detect_range  # largest distance / D
    far = span  # relative x, y are in the UAV's own frame: as far as the distance
    own_lo = [-1, -1, -1, -1, 0, 0, 0, 0]
    pair_lo = [0, 0, -far, -far, 0, -1, -1, -1, -1, 0, 0, 0]
    pair_hi = [1, 1, far, far, span, 1, 1, 1, 1, 1, 1, 1]
    reach = span + r  # an obstacle's centre, its edge within span
    obst_lo = [0, -reach, -reach, -r, 0]
    obst_hi = [1, reach, reach, span, r]
    m = cfg.other_slots
    low = np.array(own_lo + pair_lo * m + obst_lo * cfg.n_obstacles, np.float32) - BOUND_SLACK
    high = np.array([1] * OWN + pair_hi * m + obst_hi * cfg.n_obstacles, np.float32) + BOUND_SLACK
    return low, high


def state_bounds(cfg: SwarmConfig) -> tuple[np.ndarray, np.ndarray]:
    """(low, high), each (state_dim,) f32, of one agent's critic input s_i (cfg.state_mode)."""
    if cfg.state_mode == "concat":
        low, high = observation_bounds(cfg)
        return np.tile(low, cfg.n_per_team), np.tile(high, cfg.n_per_team)
    return observation_bounds(cfg, local=False)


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
    """[E, n, M + 1, PAIR] f32: every UAV j (self included) as seen by red UAV i, and a last
    all-zero row that empty slots point at.

    Slot-major, so that gathering a slot copies one contiguous row of PAIR values.
    """
    g = s.geometry
    n, m = cfg.n_per_team, cfg.n_agents
    out = np.empty((s.pos.shape[0], n, m + 1, PAIR), np.float32)
    inv_d = 1.0 / cfg.detect_range
    c, sn = np.cos(s.heading), np.sin(s.heading)
    out[:, :, :m, 0] = s.alive[:, None, :]
    out[:, :, :m, 1] = np.arange(m) >= n
    out[:, :, :m, 2] = g.rel_x[:, :n] * inv_d
    out[:, :, :m, 3] = g.rel_y[:, :n] * inv_d
    out[:, :, :m, 4] = g.dist[:, :n] * inv_d
    out[:, :, :m, 5] = c[:, None, :] * c[:, :n, None] + sn[:, None, :] * sn[:, :n, None]  # cos(h_j - h_i)
    out[:, :, :m, 6] = sn[:, None, :] * c[:, :n, None] - c[:, None, :] * sn[:, :n, None]  # sin(h_j - h_i)
    out[:, :, :m, 7] = g.bearing[:, :n] * (1 / np.pi)
    out[:, :, :m, 8] = np.swapaxes(g.bearing[:, :, :n], 1, 2) * (1 / np.pi)
    out[:, :, :m, 9] = ((s.speed - cfg.speed_min) / (cfg.speed_max - cfg.speed_min))[:, None, :]
    out[:, :, :m, 10] = g.in_sector[:, :n]
    out[:, :, :m, 11] = np.swapaxes(g.in_sector[:, :, :n], 1, 2)
    out[:, :, m] = 0.0
    return out


def _obstacle_features(cfg: SwarmConfig, s: SwarmState, local: bool) -> np.ndarray:
    """[E, n, n_obstacles * OBST]; in local observations only obstacles within detection range."""
    n = cfg.n_per_team
    e = s.pos.shape[0]
    out = np.zeros((e, n, cfg.n_obstacles, OBST), np.float32)
    k = s.obstacles.shape[1]
    if k:
        d = s.obstacles[:, None, :, :2] - s.pos[:, :n, None, :]  # [E, n, K, 2]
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
def _row_offsets(n: int, m: int, arenas: int) -> np.ndarray:
    """[arenas, n, 1] index of the first row of each (arena, i) block of `pair_features`."""
    out = (np.arange(arenas * n) * (m + 1)).reshape(arenas, n, 1)
    out.setflags(write=False)
    return out


def _gather_slots(pairs: np.ndarray, slot_uav: np.ndarray) -> np.ndarray:
    """[E, n, S, PAIR] features of UAV slot_uav[e, i, k] in slot k; index M gives zeros."""
    e, n, m1, p = pairs.shape
    rows = _row_offsets(n, m1 - 1, e) + slot_uav
    return pairs.reshape(-1, p).take(rows, axis=0)


def _nearest(cfg: SwarmConfig, s: SwarmState, within: float) -> np.ndarray:
    """[E, n, S] the live UAVs closer than `within` to each red UAV, nearest first (ties in
    index order), M (the zero row) in the slots left over."""
    n, m = cfg.n_per_team, cfg.n_agents
    dist = np.where(s.alive[:, None, :], s.geometry.dist[:, :n], np.inf)
    dist[:, np.arange(n), np.arange(n)] = np.inf
    dist[dist >= within] = np.inf
    order = np.argsort(dist, axis=2, kind="stable")[:, :, : cfg.other_slots]  # [E, n, S]
    return np.where(np.isfinite(np.take_along_axis(dist, order, 2)), order, m)


def local_observation(
    cfg: SwarmConfig, s: SwarmState, pairs: np.ndarray | None = None, out: np.ndarray | None = None
) -> np.ndarray:
    """[E, n, obs_dim]: UAVs in detection range sorted nearest first, zero padded."""
    pairs = pair_features(cfg, s) if pairs is None else pairs
    slots = _gather_slots(pairs, _nearest(cfg, s, cfg.detect_range))
    return _assemble(cfg, s, slots, _obstacle_features(cfg, s, local=True), out)


@lru_cache(maxsize=64)
def _others(n: int, m: int) -> np.ndarray:
    """[n, M-1]: for each red i, every j != i in index order (allies first)."""
    out = np.array([[j for j in range(m) if j != i] for i in range(n)])
    out.setflags(write=False)
    return out


def agent_specific_state(
    cfg: SwarmConfig, s: SwarmState, pairs: np.ndarray | None = None, out: np.ndarray | None = None
) -> np.ndarray:
    """[E, n, obs_dim]: own features, then every other UAV (seen or not) in a fixed order with
    alive flags, then every obstacle, all relative to agent i (paper section 4.5). Beyond
    `observe_nearest` others, the nearest that many live ones, nearest first (DESIGN.md 10)."""
    n, m = cfg.n_per_team, cfg.n_agents
    pairs = pair_features(cfg, s) if pairs is None else pairs
    if cfg.other_slots < m - 1:
        slot_uav = _nearest(cfg, s, np.inf)
    else:
        others = _others(n, m)
        # A dead UAV's slot points at the zero row: its stale pose is not information.
        slot_uav = np.where(s.alive[:, others], others, m)  # [E, n, M-1]
    return _assemble(cfg, s, _gather_slots(pairs, slot_uav), _obstacle_features(cfg, s, local=False), out)


def _assemble(
    cfg: SwarmConfig, s: SwarmState, slots: np.ndarray, obstacles: np.ndarray, out: np.ndarray | None
) -> np.ndarray:
    """own | slots | obstacles along the last axis, written into `out` when given."""
    e, n = slots.shape[:2]
    if out is None:
        out = np.empty((e, n, obs_dim(cfg)), np.float32)
    a, b = OWN, OWN + slots.shape[2] * slots.shape[3]  # slots [E, n, M-1, PAIR]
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
    return select_arenas(s, slice(lo, hi))


def red_view(cfg: SwarmConfig, s: SwarmState) -> RedView:
    e, n = s.alive.shape[0], cfg.n_per_team
    obs = np.empty((e, n, obs_dim(cfg)), np.float32)
    state = np.empty((e, n, state_dim(cfg)), np.float32)
    for lo in range(0, e, BLOCK):
        block = arena_block(s, lo, min(lo + BLOCK, e))
        pairs = pair_features(cfg, block)
        local_observation(cfg, block, pairs, out=obs[lo : lo + BLOCK])
        if cfg.state_mode == "concat":
            state[lo : lo + BLOCK] = concat_state(obs[lo : lo + BLOCK])
        else:
            agent_specific_state(cfg, block, pairs, out=state[lo : lo + BLOCK])
    return RedView(
        obs=obs,
        state=state,
        action_mask=action_mask(cfg, s),
        alive=s.alive[:, :n].copy(),
        arena=s.arena.copy(),
        episode=s.episode.copy(),
        t=s.t.copy(),
    )
