"""Episode start and one transition of E arenas (paper section 3.1, eq. 1-3).

Order within a step: shots are resolved from the pre-move state (all at once), then the
survivors move by eq. 1 (position from the old speed and heading), are clipped into the
arena, and crash into obstacles; then rewards and the episode end are decided.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from pipeline.env import rng
from pipeline.env.config import ACCEL, DECEL, FIRE, LEFT, RIGHT, SwarmConfig
from pipeline.env.state import SwarmState, compute_geometry, wrap_angle

# Turn direction p and acceleration sign of each primitive action, indexed by action id.
_TURN = np.array([0.0, 1.0, -1.0, 0.0, 0.0, 0.0])
_ACCEL = np.array([0.0, 0.0, 0.0, 1.0, -1.0, 0.0])
assert _TURN[LEFT] == 1 and _TURN[RIGHT] == -1 and _ACCEL[ACCEL] == 1 and _ACCEL[DECEL] == -1


@dataclass(frozen=True)
class Transition:
    """What happened in one step, for every UAV of both teams."""

    state: SwarmState  # the state after the step (before any restart)
    reward: np.ndarray  # [E, M] f32 extrinsic reward of every UAV (both teams)
    fired: np.ndarray  # [E, M] bool, a shot left the gun (ammo was spent)
    hit: np.ndarray  # [E, M] bool, the shot destroyed its target
    target: np.ndarray  # [E, M] i64, the UAV a hit destroyed, -1 where no hit
    shot_down: np.ndarray  # [E, M] bool, destroyed by a shot this step
    crashed: np.ndarray  # [E, M] bool, destroyed by an obstacle this step
    done: np.ndarray  # [E] bool, the episode ended with this step
    truncated: np.ndarray  # [E] bool, it ended at the time limit with both sides standing
    outcome: np.ndarray  # [E] i8, +1 red win, 0 draw, -1 red loss (meaningful where done)
    red_lost: np.ndarray  # [E] i32 red UAVs destroyed so far
    blue_lost: np.ndarray  # [E] i32


def episode_over(cfg: SwarmConfig, state: SwarmState) -> np.ndarray:
    """[E] bool: one side is wiped out or the time limit is reached."""
    n = cfg.n_per_team
    alive = state.alive
    return ~alive[:, :n].any(1) | ~alive[:, n:].any(1) | (state.t >= cfg.max_steps)


def start_lines(cfg: SwarmConfig) -> tuple[np.ndarray, np.ndarray]:
    """[M] x and [M] y of every UAV's start before the jitter. Red slot i stands in rank
    i // line_size, `rank_gap` behind x_min per rank, in a line centred on y = 0; blue is red
    turned 180 degrees about the start lines' midpoint and read in reverse slot order (blue j
    where red n-1-j stands), so either side sees the same start (`pipeline.env.mirror`). A team
    of at most `line_size` is one line: the paper's."""
    n, size = cfg.n_per_team, cfg.line_size
    i = np.arange(n)
    rank, place = i // size, i % size
    in_rank = np.minimum(size, n - rank * size)  # the last rank may be short; each is centred
    red_y = (place - (in_rank - 1) / 2) * cfg.dy
    red_x = cfg.x_min - rank * cfg.rank_gap
    blue_x = cfg.x_max + rank[::-1] * cfg.rank_gap
    return np.concatenate([red_x, blue_x]).astype(np.float64), np.concatenate([red_y, -red_y[::-1]])


def initial_state(cfg: SwarmConfig, seed: int, arena: np.ndarray, episode: np.ndarray) -> SwarmState:
    """Start positions for the given arenas' given episodes: [E] arena ids, [E] episode ids."""
    n, m = cfg.n_per_team, cfg.n_agents
    e = len(arena)
    a = arena[:, None]
    k = episode[:, None]
    slot = np.arange(m)[None, :]
    x0, y0 = start_lines(cfg)
    h0 = np.concatenate([np.zeros(n), np.full(n, np.pi)])
    pos = np.empty((e, m, 2))
    # Truncated at 3 sigma so that obstacles placed clear of the lines stay clear.
    pos[..., 0] = x0 + cfg.jitter_pos * np.clip(rng.normal(seed, a, k, 0, slot, rng.JITTER_X), -3, 3)
    pos[..., 1] = y0 + cfg.jitter_pos * np.clip(rng.normal(seed, a, k, 0, slot, rng.JITTER_Y), -3, 3)
    np.clip(pos, -cfg.arena_half, cfg.arena_half, out=pos)
    jitter_h = np.radians(cfg.jitter_heading_deg) * (2 * rng.uniform(seed, a, k, 0, slot, rng.JITTER_HEADING) - 1)
    heading = wrap_angle(h0 + jitter_h)
    n_obs = cfg.obstacle_slots
    obstacles = np.empty((e, n_obs, 3))
    oslot = np.arange(n_obs)[None, :]
    lo, hi = cfg.x_min + cfg.obstacle_x_margin, cfg.x_max - cfg.obstacle_x_margin
    obstacles[..., 0] = lo + (hi - lo) * rng.uniform(seed, a, k, 0, oslot, rng.OBSTACLE_X)
    obstacles[..., 1] = cfg.obstacle_y_half * (2 * rng.uniform(seed, a, k, 0, oslot, rng.OBSTACLE_Y) - 1)
    obstacles[..., 2] = cfg.obstacle_radius
    alive = np.ones((e, m), bool)
    return SwarmState(
        pos=pos,
        heading=heading,
        speed=np.full((e, m), float(cfg.speed_init)),
        alive=alive,
        ammo=np.full((e, m), cfg.ammo, np.int32),
        obstacles=obstacles,
        t=np.zeros(e, np.int32),
        episode=episode.astype(np.int64),
        arena=np.asarray(arena, np.int64),
        seed=int(seed),
        geometry=compute_geometry(cfg, pos, heading, alive, obstacles),
    )


def restart(cfg: SwarmConfig, state: SwarmState, mask: np.ndarray) -> SwarmState:
    """Begin the next episode in the arenas where `mask` [E] is true."""
    idx = np.flatnonzero(mask)
    if idx.size == 0:
        return state
    fresh = initial_state(cfg, state.seed, state.arena[idx], state.episode[idx] + 1)
    merged = {}
    for name in ("pos", "heading", "speed", "alive", "ammo", "obstacles", "t", "episode"):
        arr = getattr(state, name).copy()
        arr[idx] = getattr(fresh, name)
        merged[name] = arr
    return SwarmState(
        **merged,
        arena=state.arena,
        seed=state.seed,
        geometry=compute_geometry(cfg, merged["pos"], merged["heading"], merged["alive"], merged["obstacles"]),
    )


def transition(cfg: SwarmConfig, state: SwarmState, actions: np.ndarray) -> Transition:
    """Apply one joint primitive action [E, M] (both teams, validated by the caller)."""
    n = cfg.n_per_team
    geo = state.geometry
    e_count, m = state.alive.shape
    # An arena whose episode is already over (possible without autoreset) stands still.
    active = ~episode_over(cfg, state)
    alive0 = state.alive & active[:, None]

    # Shots: from pre-move positions, all at once; a shot is spent even with no target.
    fired = alive0 & (actions == FIRE) & (state.ammo > 0)
    ammo = state.ammo - fired
    target_dist = np.where(geo.in_sector, geo.dist, np.inf)
    target = np.argmin(target_dist, axis=2)  # [E, M]
    has_target = np.take_along_axis(target_dist, target[..., None], 2)[..., 0] < np.inf
    u = rng.per_uav(state, m, rng.SHOT)
    hit = fired & has_target & (u < cfg.p_kill)
    hits_on = (hit[:, :, None] & (target[:, :, None] == np.arange(m))).sum(1)  # [E, M(target)]
    shot_down = hits_on > 0
    # One kill is worth reward_kill in all, shared by the shooters that hit it together.
    kill_share = np.where(hit, 1.0 / np.maximum(np.take_along_axis(hits_on, target, 1), 1), 0.0)

    # Eq. 1 for the UAVs still flying: position from the old speed and heading.
    movers = alive0 & ~shot_down
    step = np.where(movers, state.speed * cfg.dt, 0.0)
    pos = state.pos + np.stack([step * np.cos(state.heading), step * np.sin(state.heading)], -1)
    np.clip(pos, -cfg.arena_half, cfg.arena_half, out=pos)
    heading = np.where(movers, wrap_angle(state.heading + _TURN[actions] * cfg.phi_max), state.heading)
    speed = np.where(
        movers, np.clip(state.speed + _ACCEL[actions] * cfg.accel * cfg.dt, cfg.speed_min, cfg.speed_max), state.speed
    )

    # Crashes, from the new positions.
    ox = state.obstacles[:, None, :, 0] - pos[:, :, None, 0]
    oy = state.obstacles[:, None, :, 1] - pos[:, :, None, 1]
    too_close = ox * ox + oy * oy < (state.obstacles[:, None, :, 2] + cfg.uav_radius) ** 2
    crashed = movers & too_close.any(axis=2)
    alive = (movers & ~crashed) | (state.alive & ~active[:, None])

    t = state.t + active
    red_lost = n - alive[:, :n].sum(1, dtype=np.int32)
    blue_lost = n - alive[:, n:].sum(1, dtype=np.int32)
    wiped = (red_lost == n) | (blue_lost == n)
    done = (wiped | (t >= cfg.max_steps)) & active
    outcome = np.sign(blue_lost - red_lost).astype(np.int8)

    reward = cfg.reward_kill * kill_share + cfg.reward_death * (alive0 & ~alive)
    reward[:, :n] += cfg.reward_win * (done & (outcome > 0))[:, None]
    reward[:, n:] += cfg.reward_win * (done & (outcome < 0))[:, None]

    new_state = SwarmState(
        pos=pos,
        heading=heading,
        speed=speed,
        alive=alive,
        ammo=ammo,
        obstacles=state.obstacles,
        t=t,
        episode=state.episode,
        arena=state.arena,
        seed=state.seed,
        geometry=compute_geometry(cfg, pos, heading, alive, state.obstacles),
    )
    return Transition(
        state=new_state,
        reward=reward.astype(np.float32),
        fired=fired,
        hit=hit,
        target=np.where(hit, target, -1),
        shot_down=shot_down,
        crashed=crashed,
        done=done,
        truncated=done & ~wiped,
        outcome=outcome,
        red_lost=red_lost,
        blue_lost=blue_lost,
    )
