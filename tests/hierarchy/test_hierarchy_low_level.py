"""The scripted low level and the intrinsic observation: invariants over random states (hypothesis)
and each rule on a hand-built situation."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from macro_helpers import random_state

from pipeline.env import SwarmConfig
from pipeline.env.config import ACCEL, LEFT, NOOP, RIGHT
from pipeline.env.config import FIRE as FIRE_ACTION
from pipeline.env.dynamics import initial_state
from pipeline.env.observe import action_mask
from pipeline.hierarchy import (
    CHASE,
    CRUISE,
    ESCAPE,
    FIRE,
    INTRINSIC_DIM,
    INTRINSIC_FEATURES,
    NUM_MACROS,
    SUBSETS,
    SUPPORT,
    intrinsic_observation,
    macro_targets,
    scripted_low_level,
)
from pipeline.hierarchy.intrinsic import F, wall_distance
from pipeline.hierarchy.scripted import obstacle_swerve


@settings(max_examples=60, deadline=None)
@given(
    seed=st.integers(0, 2**32 - 1),
    n=st.sampled_from([1, 2, 3, 5]),
    obstacles=st.booleans(),
    spread=st.sampled_from([600.0, 1500.0, 4000.0]),
)
def test_scripted_low_level_stays_inside_subset_and_action_mask(seed, n, obstacles, spread):
    cfg, state, macro = random_state(seed, n, obstacles, spread)
    targets = macro_targets(cfg, state)
    actions = scripted_low_level(cfg, state, macro, targets)
    assert actions.shape == macro.shape and actions.dtype == np.int64
    allowed = SUBSETS[macro] & action_mask(cfg, state)
    assert np.take_along_axis(allowed, actions[..., None], 2).all()
    # Fire is chosen whenever the Fire macro can fire and no obstacle is in the way.
    x = intrinsic_observation(cfg, state, macro, targets)
    fire_ready = (macro == FIRE) & (action_mask(cfg, state)[..., FIRE_ACTION] == 1)
    clear = obstacle_swerve(cfg, state) < 0
    assert (actions[fire_ready & clear] == FIRE_ACTION).all()
    # A narrower mask is respected.
    only_noop = np.zeros_like(allowed)
    only_noop[..., NOOP] = 1
    assert (scripted_low_level(cfg, state, macro, targets, x, only_noop) == NOOP).all()


@settings(max_examples=40, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), n=st.sampled_from([1, 3, 5, 10]), obstacles=st.booleans())
def test_intrinsic_observation_is_finite_bounded_and_zero_when_dead(seed, n, obstacles):
    cfg, state, macro = random_state(seed, n, obstacles, 3000.0, arenas=4)
    x = intrinsic_observation(cfg, state, macro, macro_targets(cfg, state))
    assert x.shape == (4, n, INTRINSIC_DIM) and x.dtype == np.float32
    assert np.isfinite(x).all() and np.abs(x).max() <= 6.0
    assert (x[~state.alive[:, :n]] == 0).all()
    alive = state.alive[:, :n]
    onehot = x[..., F["macro_cruise"] : F["macro_cruise"] + NUM_MACROS]
    assert np.array_equal(onehot[alive].argmax(-1), macro[alive])
    assert (x[alive][:, F["alive"]] == 1).all()
    # Cruise always has its destination.
    assert (x[alive & (macro == CRUISE)][:, F["tgt_present"]] == 1).all()


@pytest.mark.parametrize("obstacles", [False, True])
def test_intrinsic_observation_size_does_not_depend_on_the_scale(obstacles):
    sizes = set()
    for n in (1, 3, 5, 10):
        cfg = SwarmConfig(n_per_team=n, obstacles=obstacles)
        state = initial_state(cfg, 0, np.arange(2), np.zeros(2, np.int64))
        macro = np.zeros((2, n), np.int64)
        sizes.add(intrinsic_observation(cfg, state, macro, macro_targets(cfg, state)).shape[2])
    assert sizes == {INTRINSIC_DIM} and len(INTRINSIC_FEATURES) == INTRINSIC_DIM


def test_intrinsic_observation_features_on_a_hand_built_situation(make_state):
    cfg = SwarmConfig(n_per_team=2)
    # Red 0 at the origin flying +x at 40 m/s, 5 shots; blue 2 400 m ahead and 300 m to the left,
    # flying -x: I am 36.9 deg to its left (its left is -y), outside its 30 deg half-sector.
    state = make_state(
        cfg,
        [[0, 0], [0, -3000], [400, 300], [3900, 3900]],
        heading_deg=[0, 0, 180, 0],
        speed=[40, 30, 30, 30],
        ammo=[5, 10, 10, 10],
    )
    x = intrinsic_observation(cfg, state, np.array([[CHASE, CRUISE]]), macro_targets(cfg, state))[0]
    a = x[0]
    assert a[F["speed"]] == 1.0 and a[F["ammo"]] == 0.5 and a[F["macro_chase"]] == 1
    assert a[F["tgt_present"]] == 1
    assert a[F["tgt_x"]] == pytest.approx(0.2) and a[F["tgt_y"]] == pytest.approx(0.15)
    assert a[F["tgt_dist"]] == pytest.approx(0.25)
    assert a[F["tgt_cos"]] == pytest.approx(0.8) and a[F["tgt_sin"]] == pytest.approx(0.6)
    assert a[F["tgt_in_my_sector"]] == 0  # 36.9 deg off my nose
    assert a[F["tgt_bearing_to_me"]] == pytest.approx(np.degrees(np.arctan2(300, 400)) / 180, abs=1e-6)
    assert a[F["me_in_tgt_sector"]] == 0
    assert a[F["tgt_rel_cos"]] == pytest.approx(-1.0) and a[F["tgt_rel_sin"]] == pytest.approx(0.0, abs=1e-6)
    assert a[F["tgt_speed"]] == pytest.approx(0.5)
    assert a[F["obst_present"]] == 0
    assert a[F["wall_ahead"]] == 1.0  # 4000 m ahead, clipped at D
    # Red 1 cruises to (1500, 0) from (0, -3000) flying +x: the point is 1500 ahead, 3000 left.
    b = x[1]
    assert b[F["tgt_x"]] == pytest.approx(0.75) and b[F["tgt_y"]] == pytest.approx(1.5)
    assert b[F["tgt_bearing_to_me"]] == 0 and b[F["tgt_rel_cos"]] == 0


def test_wall_distance():
    cfg = SwarmConfig()
    pos = np.array([[0.0, 0.0], [3000.0, 0.0], [0.0, 0.0]])
    h = np.array([0.0, np.pi, np.pi / 4])
    assert wall_distance(cfg, pos, h) == pytest.approx([4000.0, 7000.0, 4000.0 * np.sqrt(2)])


# ---- the rules, one situation each ---------------------------------------------------------------

CFG = SwarmConfig(n_per_team=1, obstacles=True, obstacle_x_margin=0.0)
NO_OBSTACLE = [[3500.0, -3500.0, 300.0], [3500.0, 3500.0, 300.0]]


def act(make_state, pos, heading_deg, macro, obstacles=NO_OBSTACLE, **kw):
    state = make_state(CFG, pos, heading_deg=heading_deg, obstacles=obstacles, **kw)
    return int(scripted_low_level(CFG, state, np.array([[macro]]), macro_targets(CFG, state))[0, 0])


def test_rules(make_state):
    ahead_left = [[0, 0], [800, 800]]  # blue 45 deg to my left, 1131 m
    assert act(make_state, ahead_left, [0, 0], CHASE) == LEFT
    assert act(make_state, ahead_left, [45, 0], CHASE) == ACCEL  # on course: close in
    assert act(make_state, ahead_left, [0, 0], ESCAPE) == RIGHT  # put it astern
    assert act(make_state, ahead_left, [225, 0], ESCAPE) == ACCEL
    assert act(make_state, ahead_left, [0, 0], CRUISE) == NOOP  # (1500, 0) is dead ahead
    assert act(make_state, ahead_left, [0, 0], FIRE) == LEFT  # no shot: turn to the enemy
    assert act(make_state, [[0, 0], [400, 0]], [0, 0], FIRE) == FIRE_ACTION
    assert act(make_state, [[0, 0], [400, 0]], [0, 0], FIRE, ammo=0) == NOOP
    assert act(make_state, [[0, 0], [400, 0]], [0, 0], CHASE) == ACCEL  # never fires outside Fire
    assert act(make_state, ahead_left, [0, 0], SUPPORT) == NOOP  # no ally: as Cruise
    # Dead: no-op.
    assert act(make_state, ahead_left, [0, 0], CHASE, alive=[False, True]) == NOOP
    # An obstacle 60 m ahead and a little to the left: swerve right, even with a shot ready.
    obst = [[370.0, 30.0, 300.0], [3500.0, 3500.0, 300.0]]
    assert act(make_state, [[0, 0], [2000, 3000]], [0, 0], CRUISE, obstacles=obst) == RIGHT
    obst_right = [[370.0, -30.0, 300.0], [3500.0, 3500.0, 300.0]]
    assert act(make_state, [[0, 0], [2000, 3000]], [0, 0], CRUISE, obstacles=obst_right) == LEFT
    # Near field: the edge 100 m away, the centre 60 deg to the right, the course clear of it.
    c = 400.0 * np.array([np.cos(np.radians(-60)), np.sin(np.radians(-60))])
    near = [[c[0], c[1], 300.0], [3500.0, 3500.0, 300.0]]
    assert act(make_state, [[0, 0], [2000, 0]], [0, 0], CRUISE, obstacles=near) == LEFT
    # ... and abaft the beam (120 deg): no swerve.
    c = 400.0 * np.array([np.cos(np.radians(-120)), np.sin(np.radians(-120))])
    behind = [[c[0], c[1], 300.0], [3500.0, 3500.0, 300.0]]
    assert act(make_state, [[0, 0], [2000, 0]], [0, 0], CRUISE, obstacles=behind) == NOOP


def test_obstacle_guard_turns_a_low_level_away_only_where_the_swerve_applies(make_state):
    from pipeline.hierarchy import with_obstacle_guard

    cfg = SwarmConfig(n_per_team=2, obstacles=True, obstacle_x_margin=0.0)
    # red 0 flies at an obstacle 60 m ahead, a little to its left; red 1 is far from both
    obst = [[370.0, 30.0, 300.0], [3500.0, 3500.0, 300.0]]
    state = make_state(
        cfg, [[0, 0], [-3000, -3000], [2000, 3000], [2500, 3000]], heading_deg=[0, 0, 0, 0], obstacles=obst
    )
    macro = np.array([[CRUISE, CRUISE]])
    targets = macro_targets(cfg, state)

    def straight_on(cfg, state, macro, targets, x=None, low_mask=None):
        return np.full(macro.shape, ACCEL, np.int64)

    guarded = with_obstacle_guard(straight_on)
    assert guarded(cfg, state, macro, targets).tolist() == [[RIGHT, ACCEL]]
    # a turn the mask forbids is not forced on the low level
    low = np.ones((1, 2, 6), np.int8)
    low[0, 0, RIGHT] = 0
    assert guarded(cfg, state, macro, targets, None, low).tolist() == [[ACCEL, ACCEL]]
    assert with_obstacle_guard(straight_on).__name__ == "straight_on+obstacle_guard"
