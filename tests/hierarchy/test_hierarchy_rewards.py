"""Intrinsic rewards, exact on one-step hand-built situations (DESIGN.md section 5).

One arena, two per team; every UAV flies at 30 m/s and takes no-op unless said, so after one
step each has moved 30 m along its heading. Distances divide by D = 2000 m.
"""

from __future__ import annotations

import numpy as np
import pytest

from pipeline.env import SwarmConfig
from pipeline.env.config import FIRE as FIRE_ACTION
from pipeline.env.config import NOOP
from pipeline.hierarchy import CHASE, CRUISE, ESCAPE, FIRE, SUPPORT, intrinsic_reward, macro_targets

CFG = SwarmConfig(n_per_team=2, p_kill=1.0)
D = CFG.detect_range


def one_step(make_state, step_state, pos, heading_deg, macro, actions=NOOP, form="distance", **kw):
    before = make_state(CFG, pos, heading_deg=heading_deg, **kw)
    targets = macro_targets(CFG, before)
    tr = step_state(CFG, before, actions)
    return intrinsic_reward(CFG, before, tr.state, np.array([macro]), targets, tr, form=form), tr


# Red 0 at the origin flying +x; blue 2 1000 m ahead flying -x (head-on, not yet in range);
# red 1 800 m to the right of red 0; blue 3 550 m beyond it, flying +y (red 1 is in danger;
# blue 3 is 1350 m from red 0, farther than blue 2).
POS = [[0, 0], [0, -800], [1000, 0], [0, -1350]]
HEAD = [0, 0, 180, 90]


@pytest.mark.parametrize(
    "form, expected",
    [
        # after the step: red 0 (30, 0), red 1 (30, -800), blue 2 (970, 0)
        ("distance", {CRUISE: -1470 / D, CHASE: -940 / D, ESCAPE: 940 / D, SUPPORT: -800 / D}),
        ("delta", {CRUISE: 30 / D, CHASE: 60 / D, ESCAPE: -60 / D, SUPPORT: 0.0}),
    ],
)
def test_distance_rewards(make_state, step_state, form, expected):
    for macro, value in expected.items():
        r, _ = one_step(make_state, step_state, POS, HEAD, [macro, CRUISE], form=form)
        assert r.dtype == np.float32 and r.shape == (1, 2)
        assert r[0, 0] == pytest.approx(value, abs=1e-6), (form, macro)


def test_support_rewards_distance_to_the_endangered_ally(make_state, step_state):
    # Red 0 supports red 1: red 1 is 400 m from blue 3, red 0 is not in danger.
    pos = [[0, 0], [0, 1200], [3000, -3000], [0, 1600]]
    r, _ = one_step(make_state, step_state, pos, [90, 0, 0, 0], [SUPPORT, CRUISE])
    # after: red 0 (0, 30), red 1 (30, 1200)
    assert r[0, 0] == pytest.approx(-np.hypot(30, 1170) / D, abs=1e-6)
    r, _ = one_step(make_state, step_state, pos, [90, 0, 0, 0], [SUPPORT, CRUISE], form="delta")
    assert r[0, 0] == pytest.approx((1200 - np.hypot(30, 1170)) / D, abs=1e-6)


def test_fire_rewards_only_effective_shots(make_state, step_state):
    # Blue 2 is 500 m dead ahead of red 0; red 1 fires with nothing in its sector.
    pos = [[0, 0], [0, -3000], [500, 0], [3900, 3900]]
    r, tr = one_step(
        make_state, step_state, pos, [0, 0, 90, 0], [FIRE, FIRE], actions=[FIRE_ACTION, FIRE_ACTION, NOOP, NOOP]
    )
    assert tr.hit[0, :2].tolist() == [True, False]
    assert r[0].tolist() == [1.0, 0.0]
    # A kill under another macro earns no intrinsic reward for Fire's sake.
    r, _ = one_step(
        make_state, step_state, pos, [0, 0, 90, 0], [CHASE, CRUISE], actions=[FIRE_ACTION, NOOP, NOOP, NOOP]
    )
    assert r[0, 0] == pytest.approx(-(470 - 0) / D, abs=1e-6)  # chasing the (now dead) blue 2 at (500, 0)
    # Out of ammo: the shot never leaves the gun.
    r, _ = one_step(
        make_state, step_state, pos, [0, 0, 90, 0], [FIRE, FIRE], actions=[FIRE_ACTION, FIRE_ACTION, NOOP, NOOP], ammo=0
    )
    assert r[0].tolist() == [0.0, 0.0]


def test_no_target_dead_and_finished_give_zero(make_state, step_state):
    far = [[-1500, 0], [-1500, 200], [1500, 0], [1500, 200]]  # nothing detected
    r, _ = one_step(make_state, step_state, far, [0, 0, 180, 180], [CHASE, SUPPORT])
    assert r[0].tolist() == [0.0, 0.0]
    r, _ = one_step(make_state, step_state, far, [0, 0, 180, 180], [ESCAPE, FIRE])
    assert r[0].tolist() == [0.0, 0.0]
    r, _ = one_step(make_state, step_state, POS, HEAD, [CRUISE, CRUISE], alive=[False, True, True, True])
    assert r[0, 0] == 0.0 and r[0, 1] != 0.0
    # The episode is already over (time limit): the arena stands still, no reward.
    r, _ = one_step(make_state, step_state, POS, HEAD, [CRUISE, CRUISE], t=CFG.max_steps)
    assert r[0].tolist() == [0.0, 0.0]


def test_death_penalty_option(make_state, step_state):
    # Red 0 is shot down by blue 2 (500 m ahead of it, pointing at it).
    pos = [[0, 0], [0, -3000], [500, 0], [3900, 3900]]
    before = make_state(CFG, pos, heading_deg=[90, 0, 180, 0])
    targets = macro_targets(CFG, before)
    tr = step_state(CFG, before, [NOOP, NOOP, FIRE_ACTION, NOOP])
    assert tr.shot_down[0, 0]
    macro = np.array([[ESCAPE, CRUISE]])
    plain = intrinsic_reward(CFG, before, tr.state, macro, targets, tr)
    pen = intrinsic_reward(CFG, before, tr.state, macro, targets, tr, death_penalty=-1.0)
    assert pen[0, 0] == pytest.approx(plain[0, 0] - 1.0) and pen[0, 1] == plain[0, 1]
    with pytest.raises(ValueError):
        intrinsic_reward(CFG, before, tr.state, macro, targets, tr, form="potential")
