"""Helpers for the simulator tests: hand-built arena states and one-step drivers.

The helpers are handed out as session-scoped fixtures (hypothesis tests may use them too):

    make_state(cfg, pos, heading=..., speed=..., alive=..., ammo=..., obstacles=..., t=...)
        -> SwarmState; pos is [M, 2] (one arena) or [E, M, 2]; every per-UAV argument is a
        scalar, [M] or [E, M]; headings in radians (or heading_deg= in degrees).
    step_state(cfg, state, actions, seed=0) -> Transition   (pipeline.env.dynamics.transition)
        actions: an int, [M] or [E, M] joint actions of both teams, red first.
    batch_with(cfg, state, seed=0) -> SwarmBatch whose state is the hand-built one.
    enemy_registry: restores ENEMY_POLICIES after a test that registers policies.
    obs_parts(cfg, vector) -> (own [OWN], uav slots [M-1, PAIR], obstacle slots [K, OBST]):
        one row of RedView.obs or of the agent-specific RedView.state, decoded per the layout
        in pipeline.env.observe's docstring (slot after slot).

UAV indices are red 0..n-1, blue n..2n-1 (pipeline.env.state).
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from pipeline.env import SwarmBatch, SwarmConfig
from pipeline.env.dynamics import transition
from pipeline.env.observe import OBST, OWN, PAIR
from pipeline.env.policies import ENEMY_POLICIES
from pipeline.env.state import SwarmState, compute_geometry


def _per_uav(value, e: int, m: int, dtype) -> np.ndarray:
    arr = np.asarray(value, dtype)
    if arr.ndim == 0:
        return np.full((e, m), arr, dtype)
    if arr.shape == (m,):
        return np.broadcast_to(arr, (e, m)).astype(dtype)
    if arr.shape == (e, m):
        return arr.astype(dtype, copy=True)
    raise ValueError(f"per-UAV value of shape {arr.shape} fits neither ({m},) nor ({e}, {m})")


def build_state(
    cfg: SwarmConfig,
    pos,
    heading=None,
    *,
    heading_deg=None,
    speed=None,
    alive=True,
    ammo=None,
    obstacles=None,
    t=0,
    episode=0,
    seed=0,
) -> SwarmState:
    """A SwarmState of E arenas from explicit values (see the module docstring)."""
    pos = np.asarray(pos, np.float64)
    if pos.ndim == 2:
        pos = pos[None]
    e, m = pos.shape[:2]
    if m != cfg.n_agents or pos.shape[2] != 2:
        raise ValueError(f"pos must be [E, {cfg.n_agents}, 2], got {pos.shape}")
    if heading_deg is not None:
        heading = np.radians(np.asarray(heading_deg, np.float64))
    if heading is None:
        heading = np.concatenate([np.zeros(cfg.n_per_team), np.full(cfg.n_per_team, -np.pi)])
    heading = _per_uav(heading, e, m, np.float64)
    speed = _per_uav(cfg.speed_init if speed is None else speed, e, m, np.float64)
    alive = _per_uav(alive, e, m, bool)
    ammo = _per_uav(cfg.ammo if ammo is None else ammo, e, m, np.int32)
    k = cfg.obstacle_slots
    if obstacles is None:
        if k:
            raise ValueError("this config has obstacles: pass obstacles=[[x, y, r], ...]")
        obstacles = np.zeros((e, 0, 3))
    obstacles = np.asarray(obstacles, np.float64)
    if obstacles.ndim == 2:
        obstacles = np.broadcast_to(obstacles, (e,) + obstacles.shape).copy()
    if obstacles.shape != (e, k, 3):
        raise ValueError(f"obstacles must be [{e}, {k}, 3] for this config, got {obstacles.shape}")
    t = np.broadcast_to(np.asarray(t, np.int32), (e,)).copy()
    episode = np.broadcast_to(np.asarray(episode, np.int64), (e,)).copy()
    return SwarmState(
        pos=pos.copy(),
        heading=heading,
        speed=speed,
        alive=alive,
        ammo=ammo,
        obstacles=obstacles,
        t=t,
        episode=episode,
        arena=np.arange(e),
        seed=seed,
        geometry=compute_geometry(cfg, pos, heading, alive, obstacles),
    )


def run_transition(cfg: SwarmConfig, state: SwarmState, actions, seed: int = 0):
    e, m = state.alive.shape
    a = np.asarray(actions, np.int64)
    a = np.broadcast_to(a, (e, m)).copy() if a.ndim < 2 else a
    return transition(cfg, dataclasses.replace(state, seed=seed), a)


def install_state(cfg: SwarmConfig, state: SwarmState, seed: int = 0) -> SwarmBatch:
    sim = SwarmBatch(cfg, num_envs=state.num_envs, seed=seed)
    sim.reset()
    sim.state = dataclasses.replace(state, seed=seed)  # the state carries its stream's seed
    return sim


@pytest.fixture(scope="session")
def make_state():
    return build_state


@pytest.fixture(scope="session")
def step_state():
    return run_transition


@pytest.fixture(scope="session")
def batch_with():
    return install_state


@pytest.fixture
def enemy_registry():
    """The enemy registry, restored to its previous contents after the test."""
    saved = dict(ENEMY_POLICIES)
    yield ENEMY_POLICIES
    ENEMY_POLICIES.clear()
    ENEMY_POLICIES.update(saved)


def decode_obs(cfg: SwarmConfig, vec):
    vec = np.asarray(vec)
    m1 = cfg.n_agents - 1
    if vec.shape != (OWN + PAIR * m1 + OBST * cfg.n_obstacles,):
        raise ValueError(f"not one observation row of this config: shape {vec.shape}")
    own = vec[:OWN]
    slots = vec[OWN : OWN + PAIR * m1].reshape(m1, PAIR)  # [slot, feature]
    obstacles = vec[OWN + PAIR * m1 :].reshape(cfg.n_obstacles, OBST)
    return own, slots, obstacles


@pytest.fixture(scope="session")
def obs_parts():
    return decode_obs
