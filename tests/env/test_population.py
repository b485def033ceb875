"""Populations of blue teams (pipeline.env.population): one member per arena episode."""

from __future__ import annotations

import numpy as np
import pytest

from pipeline.core.errors import ConfigError
from pipeline.env import SwarmBatch, SwarmConfig, get_enemy
from pipeline.env.policies import heuristic
from pipeline.env.state import select_arenas
from pipeline.hierarchy import REFERENCES, MacroTeam, scripted_low_level

MIX = "mix:heuristic+flank*2+hold"


def test_names_are_checked():
    assert SwarmConfig(enemy=MIX).enemy == MIX
    for bad in ("mix:", "mix:nobody", "mix:heuristic+", "mix:heuristic*0", "mix:policy:abc"):
        with pytest.raises(ConfigError, match="not a registered enemy policy"):
            SwarmConfig(enemy=bad)


def test_each_arena_flies_its_member():
    cfg = SwarmConfig(n_per_team=3, enemy=MIX)
    sim = SwarmBatch(cfg, 400, seed=3)
    sim.reset()
    for _ in range(5):
        sim.step(heuristic(cfg, sim.state, 0))
    mix = sim.enemy
    who = mix.members_of(sim.state)
    shares = np.bincount(who, minlength=3) / len(who)
    np.testing.assert_allclose(shares, [0.25, 0.5, 0.25], atol=0.07)
    actions = mix(cfg, sim.state, 1)
    for k, name in enumerate(mix.names):
        mine = who == k
        np.testing.assert_array_equal(actions[mine], get_enemy(name)(cfg, sim.state, 1)[mine])


def test_member_depends_on_arena_and_episode_only():
    cfg = SwarmConfig(n_per_team=2, enemy=MIX, max_steps=5)
    big = SwarmBatch(cfg, 64, seed=8)
    big.reset()
    alone = SwarmBatch(cfg, 1, seed=8, first_arena=37)
    alone.reset()
    assert big.enemy.members_of(big.state)[37] == alone.enemy.members_of(alone.state)[0]
    first = big.enemy.members_of(big.state)
    for _ in range(5):  # max_steps: every arena restarts into episode 1
        big.step(np.zeros((64, 2), np.int64))
    assert (big.state.episode == 1).all()
    assert (big.enemy.members_of(big.state) != first).mean() > 0.3


def test_macro_team_keys_its_clock_by_arena():
    """Called on the arenas in another order, or on fewer of them (a population member flies
    the arenas that drew it), a MacroTeam flies each arena as it does in one full batch."""
    cfg = SwarmConfig(n_per_team=3)
    full, parts = (MacroTeam(cfg, REFERENCES["expert"], scripted_low_level, interval=5) for _ in range(2))
    sim = SwarmBatch(cfg, 6, seed=1)
    sim.reset()
    for step in range(23):
        s = sim.state
        want = full(cfg, s, 0)
        # the arenas in another order; from step 10 without arena 0 (as when its next episode
        # drew another member)
        order = np.array([5, 3, 1, 4, 2, 0] if step % 2 else [0, 1, 2, 3, 4, 5])
        order = order[order != 0] if step >= 10 else order
        got = want.copy()
        got[order] = parts(cfg, select_arenas(s, order), 0)
        np.testing.assert_array_equal(got, want)
        sim.step(want)
