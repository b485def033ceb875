"""The batched arena state and the pairwise geometry derived from it.

Arrays are batch-first: E arenas, M = 2n UAVs (red 0..n-1, then blue n..2n-1), K obstacle
slots. Geometry is a pure function of the state, computed once per transition and carried
with it, because the enemy policy, the shot resolution and the observations all read it.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from pipeline.env.config import SwarmConfig

RED, BLUE = 0, 1


@dataclass(frozen=True)
class Geometry:
    """Pairwise relations; entry [e, i, j] is UAV j seen from UAV i."""

    rel_x: np.ndarray  # [E, M, M] f32, j's position in i's body frame (ahead), m
    rel_y: np.ndarray  # [E, M, M] f32, j's position in i's body frame (to the left), m
    dist: np.ndarray  # [E, M, M] f32, m
    bearing: np.ndarray  # [E, M, M] f32, angle of j off i's heading in [-pi, pi], rad
    in_sector: np.ndarray  # [E, M, M] bool, i alive, j an alive enemy inside i's attack sector
    obstacle_clearance: np.ndarray  # [E, M, K] f64, distance to each obstacle's edge, m


@dataclass(frozen=True)
class SwarmState:
    """Physical state of E arenas. Dead UAVs keep the pose they died in."""

    pos: np.ndarray  # [E, M, 2] f64, m
    heading: np.ndarray  # [E, M] f64, rad in [-pi, pi)
    speed: np.ndarray  # [E, M] f64, m/s
    alive: np.ndarray  # [E, M] bool
    ammo: np.ndarray  # [E, M] i32
    obstacles: np.ndarray  # [E, K, 3] f64, (x, y, radius); K = cfg.obstacle_slots
    t: np.ndarray  # [E] i32, steps taken in the current episode
    episode: np.ndarray  # [E] i64, index of the current episode of each arena
    arena: np.ndarray  # [E] i64, the arena's id in its stream: draws depend on (seed, arena, episode)
    seed: int  # the stream's seed
    geometry: Geometry

    @property
    def num_envs(self) -> int:
        return self.pos.shape[0]


ARENA_FIELDS = ("pos", "heading", "speed", "alive", "ammo", "obstacles", "t", "episode", "arena")


def select_arenas(s: SwarmState, idx: slice | np.ndarray) -> SwarmState:
    """The arenas `idx` of a state (a slice gives views, an index array copies), geometry included."""
    g = s.geometry
    return SwarmState(
        **{name: getattr(s, name)[idx] for name in ARENA_FIELDS},
        seed=s.seed,
        geometry=type(g)(**{k: v[idx] for k, v in vars(g).items()}),
    )


def team_of(cfg: SwarmConfig) -> np.ndarray:
    """[M] i8 team of each UAV index, red first."""
    return np.repeat(np.array([RED, BLUE], np.int8), cfg.n_per_team)


def wrap_angle(a: np.ndarray) -> np.ndarray:
    """Into [-pi, pi)."""
    w = np.mod(a + np.pi, 2 * np.pi) - np.pi
    # Just below -pi the sum rounds up to 2 pi and the result to +pi: fold it back.
    return np.where(w >= np.pi, -np.pi, w)


def compute_geometry(
    cfg: SwarmConfig, pos: np.ndarray, heading: np.ndarray, alive: np.ndarray, obstacles: np.ndarray
) -> Geometry:
    """Pairwise relations in float32 (0.5 mm resolution in this arena), which halves the
    memory traffic of the step's largest arrays; the kinematics stay float64."""
    n = cfg.n_per_team
    p32 = pos.astype(np.float32)
    dx = p32[:, None, :, 0] - p32[:, :, None, 0]  # [E, M(i), M(j)]
    dy = p32[:, None, :, 1] - p32[:, :, None, 1]
    c = np.cos(heading).astype(np.float32)[:, :, None]
    s = np.sin(heading).astype(np.float32)[:, :, None]
    rel_x = dx * c + dy * s
    rel_y = dy * c - dx * s
    dist = np.sqrt(dx * dx + dy * dy)
    bearing = np.arctan2(rel_y, rel_x)
    # Eq. 2-3: d_ij < R and |theta_ij| < beta/2, between alive enemies only.
    in_sector = (dist < np.float32(cfg.attack_range)) & (np.abs(bearing) < np.float32(cfg.half_beta))
    in_sector &= alive[:, :, None] & alive[:, None, :]
    in_sector[:, :n, :n] = False
    in_sector[:, n:, n:] = False
    ox = obstacles[:, None, :, 0] - pos[:, :, None, 0]  # [E, M, K]
    oy = obstacles[:, None, :, 1] - pos[:, :, None, 1]
    clearance = np.sqrt(ox * ox + oy * oy) - obstacles[:, None, :, 2]
    return Geometry(rel_x, rel_y, dist, bearing, in_sector, clearance)
