"""Macro availability and targets on hand-built situations (DESIGN.md section 5).

Two per team unless said: red 0, 1 and blue 2, 3 (pipeline.env.state's indexing). Headings
in degrees: 0 is +x, 90 is +y.
"""

from __future__ import annotations

import numpy as np
import pytest

from pipeline.env import SwarmConfig
from pipeline.env.config import FIRE as FIRE_ACTION
from pipeline.hierarchy import CHASE, CRUISE, ESCAPE, FIRE, SUBSETS, SUPPORT, macro_mask, macro_targets
from pipeline.hierarchy.macros import in_danger, low_level_mask

CFG = SwarmConfig(n_per_team=2)
FAR = [3500.0, 3500.0]  # a blue far from everything


def mask_of(make_state, pos, **kw):
    return macro_mask(CFG, make_state(CFG, pos, **kw))[0]


def row(*macros):
    out = np.zeros(5, np.int8)
    out[list(macros)] = 1
    return out


def test_subsets_are_the_design_table():
    no_fire = np.array([1, 1, 1, 1, 1, 0], np.int8)
    for m in (CRUISE, CHASE, ESCAPE, SUPPORT):
        assert np.array_equal(SUBSETS[m], no_fire)
    assert np.array_equal(SUBSETS[FIRE], np.ones(6, np.int8))
    with pytest.raises(ValueError):
        SUBSETS[0, 0] = 0  # read-only


def test_nothing_detected_only_cruise(make_state):
    m = mask_of(make_state, [[-1500, 0], [-1500, 200], [1500, 0], [1500, 200]])
    assert np.array_equal(m, np.stack([row(CRUISE), row(CRUISE)]))


def test_detected_enemy_gives_chase_and_escape_only_to_the_detector(make_state):
    # blue 2 1000 m ahead of red 0, flying away north: detected, not in any sector, no danger.
    m = mask_of(make_state, [[-1000, 0], [-1000, 2500], [0, 0], FAR], heading_deg=[0, 0, 90, 180])
    assert np.array_equal(m[0], row(CRUISE, CHASE, ESCAPE))
    assert np.array_equal(m[1], row(CRUISE))  # 2693 m from blue 2: not detected


def test_detection_is_strictly_inside_the_range(make_state):
    m = mask_of(make_state, [[0, 0], [0, -3000], [CFG.detect_range + 1.0, 0], FAR], heading_deg=[0, 0, 90, 0])
    assert np.array_equal(m[0], row(CRUISE))
    m = mask_of(make_state, [[0, 0], [0, -3000], [CFG.detect_range - 1.0, 0], FAR], heading_deg=[0, 0, 90, 0])
    assert np.array_equal(m[0], row(CRUISE, CHASE, ESCAPE))


def test_fire_needs_a_target_in_the_sector_and_ammo(make_state):
    pos = [[-500, 0], [-3000, 3000], [0, 0], FAR]  # blue 2 500 m dead ahead of red 0
    m = mask_of(make_state, pos, heading_deg=[0, 0, 90, 0])
    assert m[0, FIRE] == 1
    m = mask_of(make_state, pos, heading_deg=[0, 0, 90, 0], ammo=[0, 10, 10, 10])
    assert m[0, FIRE] == 0 and m[0, CHASE] == 1
    m = mask_of(make_state, pos, heading_deg=[45, 0, 90, 0])  # 45 deg off the nose: outside 60/2
    assert m[0, FIRE] == 0
    far = [[-700, 0], [-3000, 3000], [0, 0], FAR]  # dead ahead but beyond R = 600
    assert mask_of(make_state, far, heading_deg=[0, 0, 90, 0])[0, FIRE] == 0


def test_support_needs_an_ally_in_danger(make_state):
    # red 0 500 m ahead of blue 2 (inside its sector); red 1 far away sees nothing.
    pos = [[-500, 0], [-3000, 3000], [0, 0], FAR]
    state = make_state(CFG, pos, heading_deg=[90, 0, 180, 0])
    assert in_danger(CFG, state)[0].tolist() == [True, False]
    m = macro_mask(CFG, state)[0]
    assert np.array_equal(m[1], row(CRUISE, SUPPORT))  # support without detecting anything
    assert m[0, SUPPORT] == 0  # I am in danger, no ally is
    # Within R of a blue that does not point at it: still in danger.
    state = make_state(CFG, pos, heading_deg=[90, 0, 90, 0])
    assert in_danger(CFG, state)[0].tolist() == [True, False]
    # 700 m and outside the sector: safe.
    state = make_state(CFG, [[-700, 0], [-3000, 3000], [0, 0], FAR], heading_deg=[90, 0, 90, 0])
    assert not in_danger(CFG, state).any()
    assert macro_mask(CFG, state)[0, 1, SUPPORT] == 0
    # A dead blue endangers nobody.
    state = make_state(CFG, pos, heading_deg=[90, 0, 180, 0], alive=[True, True, False, True])
    assert not in_danger(CFG, state).any()


def test_dead_agents_have_only_cruise_and_are_not_supported(make_state):
    pos = [[-500, 0], [-800, 0], [0, 0], FAR]  # both reds in blue 2's sector
    m = mask_of(make_state, pos, heading_deg=[0, 0, 180, 0], alive=[False, True, True, True])
    assert np.array_equal(m[0], row(CRUISE))
    assert m[1, SUPPORT] == 0  # the endangered ally is dead
    assert m[1, CHASE] == 1 and m[1, FIRE] == 0  # 800 m: detected, out of range


def test_low_level_mask_is_subset_and_action_mask():
    action_mask = np.array([[[1, 1, 1, 1, 1, 0], [1, 1, 1, 1, 1, 1], [1, 0, 0, 0, 0, 0]]], np.int8)
    macro = np.array([[FIRE, CHASE, FIRE]])
    low = low_level_mask(macro, action_mask)
    assert low[0, 0, FIRE_ACTION] == 0 and low[0, 1, FIRE_ACTION] == 0 and low[0, 2].tolist() == [1, 0, 0, 0, 0, 0]
    assert low[0, 1].tolist() == [1, 1, 1, 1, 1, 0]


# ---- targets ---------------------------------------------------------------------------------------


def test_targets_nearest_aimed_in_sector(make_state):
    # Red 0 at the origin flying +x. Blue 2 300 m ahead flying north: nearest, in my sector,
    # not aiming at me. Blue 3 580 m to my right flying north: I am dead ahead of it.
    pos = [[0, 0], [-3000, -3000], [300, 0], [0, -580]]
    t = macro_targets(CFG, make_state(CFG, pos, heading_deg=[0, 0, 90, 90]))
    assert t.chase[0, 0] == 2
    assert t.escape[0, 0] == 3  # the one that has me in its sector
    assert t.fire[0, 0] == 2
    assert t.support[0, 0] == -1
    assert t.chase[0, 1] == t.escape[0, 1] == t.fire[0, 1] == -1  # red 1 sees nothing
    assert t.support[0, 1] == 0  # red 0 is in danger
    assert np.array_equal(t.destination[0], [[CFG.x_max, 0.0]] * 2)


def test_escape_falls_back_to_the_nearest_detected(make_state):
    pos = [[0, 0], [-3000, -3000], [1000, 0], [0, -1500]]
    t = macro_targets(CFG, make_state(CFG, pos, heading_deg=[0, 0, 90, 0]))
    assert t.chase[0, 0] == t.escape[0, 0] == 2 and t.fire[0, 0] == -1


def test_fire_target_is_the_nearest_in_the_sector_and_skips_the_dead(make_state):
    pos = [[0, 0], [-3000, -3000], [500, 0], [300, 50]]
    state = make_state(CFG, pos, heading_deg=[0, 0, 90, 90])
    assert macro_targets(CFG, state).fire[0, 0] == 3
    state = make_state(CFG, pos, heading_deg=[0, 0, 90, 90], alive=[True, True, True, False])
    t = macro_targets(CFG, state)
    assert t.fire[0, 0] == 2 and t.chase[0, 0] == 2


def test_support_target_is_the_nearest_endangered_ally(make_state):
    cfg = SwarmConfig(n_per_team=3)
    # Red 1 and red 2 each 400 m from a blue (in danger); red 0 is nearer to red 2.
    pos = [[0, 0], [0, 2000], [0, -1000], [0, 2400], [0, -1400], [3900, 3900]]
    t = macro_targets(cfg, make_state(cfg, pos, heading_deg=[0, 0, 0, 0, 0, 0]))
    assert t.support[0].tolist() == [2, 2, 1]
