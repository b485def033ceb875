"""Macro-level reference policies: only available macros, and each rule on a hand situation."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from macro_helpers import random_state

from pipeline.env import SwarmConfig
from pipeline.hierarchy import (
    CHASE,
    CRUISE,
    ESCAPE,
    FIRE,
    REFERENCES,
    SUPPORT,
    MacroBatch,
    chase_fire,
    escape_then_chase,
    expert,
    macro_mask,
    random_policy,
    scripted_low_level,
)
from pipeline.hierarchy.references import assess


@settings(max_examples=40, deadline=None)
@given(
    seed=st.integers(0, 2**32 - 1),
    n=st.sampled_from([1, 3, 5]),
    spread=st.sampled_from([700.0, 2500.0]),
    t=st.sampled_from([0, 100, 150]),
)
def test_references_choose_only_available_macros(seed, n, spread, t):
    cfg, state, _ = random_state(seed, n, False, spread)
    state = type(state)(**{**vars(state), "t": np.full(state.t.shape, t, np.int32)})
    mask = macro_mask(cfg, state)
    for name, policy in REFERENCES.items():
        m = policy(cfg, state, mask)
        assert m.shape == mask.shape[:2] and m.dtype == np.int64, name
        assert np.take_along_axis(mask, m[..., None], 2).all(), name


@pytest.mark.parametrize("name", sorted(REFERENCES))
def test_references_never_fall_back_in_play(name):
    cfg = SwarmConfig(n_per_team=3, x_min=-600.0, x_max=600.0)
    mb = MacroBatch(cfg, num_envs=16, seed=2, interval=3)
    view = mb.reset()
    for _ in range(15):
        out = mb.step(REFERENCES[name](cfg, view.swarm, view.macro_mask), scripted_low_level)
        assert not out.fallback.any()
        view = out.view


CFG = SwarmConfig(n_per_team=2)
FAR = [3900.0, -3900.0]


def choose(make_state, policy, pos, heading_deg, t=0, **kw):
    state = make_state(CFG, pos, heading_deg=heading_deg, t=t, **kw)
    return policy(CFG, state, macro_mask(CFG, state))[0].tolist()


def test_expert_rules(make_state):
    lonely = [-3900.0, 3900.0]
    # Tail chase: blue 1000 m ahead flying away (its tail to me): Chase.
    assert choose(make_state, expert, [[0, 0], lonely, [1000, 0], FAR], [0, 0, 0, 0])[0] == CHASE
    # Head-on at even numbers (one each within D): Escape.
    assert choose(make_state, expert, [[0, 0], lonely, [1000, 0], FAR], [0, 0, 180, 0])[0] == ESCAPE
    # Head-on, but two of us within D against one: Chase.
    assert choose(make_state, expert, [[0, 0], [0, 300], [1000, 0], FAR], [0, 0, 180, 0])[:2] == [CHASE, CHASE]
    # It is behind me, pointing at me: Escape.
    assert choose(make_state, expert, [[0, 0], lonely, [-1000, 0], FAR], [0, 0, 0, 0])[0] == ESCAPE
    # Head-on but it loiters at our start line's centre: Chase.
    assert choose(make_state, expert, [[-2500, 0], lonely, [CFG.x_min + 100, 0], FAR], [0, 0, 180, 0])[0] == CHASE
    # Head-on late in the episode: commit.
    assert choose(make_state, expert, [[0, 0], lonely, [1000, 0], FAR], [0, 0, 180, 0], t=120)[0] == CHASE
    # In my sector: Fire; without ammo it is an even head-on duel: Escape.
    assert choose(make_state, expert, [[0, 0], lonely, [500, 0], FAR], [0, 0, 180, 0])[0] == FIRE
    assert choose(make_state, expert, [[0, 0], lonely, [500, 0], FAR], [0, 0, 180, 0], ammo=0)[0] == ESCAPE
    # An ally in danger and no enemy of my own in sight: Support; nothing at all: Cruise.
    assert choose(make_state, expert, [[0, 0], [0, 2500], [500, 0], FAR], [0, 0, 180, 0])[1] == SUPPORT
    assert choose(make_state, expert, [[0, 0], [0, 2500], [3000, 0], FAR], [0, 0, 180, 0]) == [CRUISE, CRUISE]


def test_assessment_turns(make_state):
    # Blue 1000 m dead ahead; its heading leaves me 90 deg off its nose: 0 vs 2 turns.
    state = make_state(CFG, [[0, 0], [-3900, 3900], [1000, 0], FAR], heading_deg=[0, 0, 90, 0])
    sit = assess(CFG, state)
    assert sit.target[0, 0] == 2 and sit.my_turns[0, 0] == 0 and sit.its_turns[0, 0] == 2
    assert sit.allies[0, 0] == 1 and sit.enemies[0, 0] == 1 and not sit.loitering[0, 0]
    assert sit.distance[0, 0] == pytest.approx(1000.0)
    assert not sit.seen[0, 1] and sit.target[0, 1] == -1 and sit.my_turns[0, 1] == 0


def test_escape_then_chase(make_state):
    pos = [[0, 0], [-3900, 3900], [1000, 0], FAR]
    policy = escape_then_chase(90)
    assert choose(make_state, policy, pos, [0, 0, 180, 0], t=89) == [ESCAPE, CRUISE]
    assert choose(make_state, policy, pos, [0, 0, 180, 0], t=90) == [CHASE, CRUISE]
    assert choose(make_state, policy, [[0, 0], [-3900, 3900], [500, 0], FAR], [0, 0, 180, 0], t=10)[0] == FIRE
    assert choose(make_state, chase_fire, pos, [0, 0, 180, 0]) == [CHASE, CRUISE]


def test_random_policy_is_uniform_over_available_and_reproducible(make_state):
    cfg = SwarmConfig(n_per_team=2)
    # Red 0: blue 2 in its sector, red 1 in danger (blue 3 at 400 m) -> all five available.
    pos = np.array([[0, 0], [0, -1500], [400, 0], [0, -1100]], float)
    state = make_state(cfg, np.broadcast_to(pos, (2000, 4, 2)), heading_deg=[0, 0, 90, 0])
    mask = macro_mask(cfg, state)
    assert mask[0, 0].tolist() == [1, 1, 1, 1, 1]
    policy = random_policy()
    picks = policy(cfg, state, mask)
    counts = np.bincount(picks[:, 0], minlength=5) / 2000
    assert np.all(np.abs(counts - 0.2) < 0.04)
    assert set(picks[:, 1].tolist()) <= set(np.flatnonzero(mask[0, 1]).tolist())
    assert np.array_equal(picks, policy(cfg, state, mask))
    assert not np.array_equal(picks, random_policy(salt=1)(cfg, state, mask))


def test_play_macro_reports_rates_of_one_episode_per_arena():
    from pipeline.hierarchy.calibrate import play_macro

    cfg = SwarmConfig(n_per_team=2, x_min=-600.0, x_max=600.0, max_steps=40)
    row = play_macro(cfg, chase_fire, episodes=12, seed=4, interval=3)
    assert row["win_rate"] + row["draw_rate"] + row["loss_rate"] == pytest.approx(1.0)
    assert 0 < row["mean_length"] <= 40 and sum(row["macro_share"]) == pytest.approx(1.0, abs=0.01)
    again = play_macro(cfg, chase_fire, episodes=12, seed=4, interval=3)
    assert again == row
