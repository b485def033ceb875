"""Helpers for the macro tests: the simulator tests' hand-built states (tests/env/conftest.py,
loaded by path so that the two conftest modules never clash) and random scattered states."""

from __future__ import annotations

import importlib.util
from pathlib import Path

import numpy as np

from pipeline.env import SwarmConfig
from pipeline.hierarchy import NUM_MACROS

_spec = importlib.util.spec_from_file_location(
    "_env_test_helpers", Path(__file__).resolve().parent.parent / "env" / "conftest.py"
)
_env = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(_env)

build_state = _env.build_state  # (cfg, pos, heading=..., speed=..., alive=..., ammo=..., ...)
run_transition = _env.run_transition  # (cfg, state, joint actions of both teams, seed=0)


def random_state(seed: int, n: int, obstacles: bool, spread: float, arenas: int = 8):
    """(cfg, state, macros): arenas of n vs n UAVs scattered in a box of half-width `spread`
    (small: many sectors and dangers), random speeds, ammo, deaths, obstacles and macros."""
    cfg = SwarmConfig(n_per_team=n, obstacles=obstacles)
    g = np.random.default_rng(seed)
    m = cfg.n_agents
    pos = g.uniform(-spread, spread, (arenas, m, 2))
    obst = None
    if obstacles:
        obst = np.concatenate([g.uniform(-spread, spread, (arenas, 2, 2)), np.full((arenas, 2, 1), 300.0)], -1)
    state = build_state(
        cfg,
        pos,
        heading=g.uniform(-np.pi, np.pi, (arenas, m)),
        speed=g.uniform(cfg.speed_min, cfg.speed_max, (arenas, m)),
        alive=g.random((arenas, m)) < 0.8,
        ammo=g.integers(0, 3, (arenas, m)),
        obstacles=obst,
    )
    macro = g.integers(0, NUM_MACROS, (arenas, n))
    return cfg, state, macro
