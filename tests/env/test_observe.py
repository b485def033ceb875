"""Local observations, agent-specific state, concat state, action and death masks
(DESIGN.md section 4) on hand-built arenas. Distances are normalised by the detection range
(2000 m), bearings by pi, speeds to [0, 1] over [20, 40] m/s, own position by 4000 m."""

from __future__ import annotations

import math

import numpy as np
import pytest

from pipeline.env import SwarmBatch, SwarmConfig, obs_dim, state_dim
from pipeline.env.config import FIRE
from pipeline.env.observe import observation_bounds, red_view, state_bounds

# UAV-slot features, in the order of pipeline.env.observe.PAIR
PRESENT, ENEMY, RX, RY, DIST, COS_DH, SIN_DH, BEARING, ITS_BEARING, SPEED, IN_MY_ZONE, ME_IN_ITS = range(12)
TWO = SwarmConfig(n_per_team=2)  # red 0, 1; blue 2, 3
approx = lambda v: pytest.approx(v, abs=1e-6)  # noqa: E731  (observations are float32)


def view_of(make_state, cfg, pos, **kw):
    return red_view(cfg, make_state(cfg, pos, **kw))


# ---- sizes ------------------------------------------------------------------------------------


@pytest.mark.parametrize("n, obstacles", [(1, False), (3, False), (3, True), (5, True), (10, False)])
def test_sizes_depend_only_on_scale(n, obstacles):
    cfg = SwarmConfig(n_per_team=n, obstacles=obstacles)
    assert obs_dim(cfg) == 8 + 12 * (2 * n - 1) + 5 * 2 == state_dim(cfg)
    assert state_dim(cfg.replace(state_mode="concat")) == n * obs_dim(cfg)
    v = SwarmBatch(cfg, num_envs=3, seed=0).reset()
    assert v.obs.shape == v.state.shape == (3, n, obs_dim(cfg))
    assert v.obs.dtype == v.state.dtype == np.float32
    assert v.action_mask.shape == (3, n, 6) and v.action_mask.dtype == np.int8
    assert v.alive.shape == (3, n) and v.alive.dtype == bool and v.alive.all()


# ---- local observation -------------------------------------------------------------------------


def test_own_features(make_state, obs_parts):
    cfg = TWO
    v = view_of(
        make_state,
        cfg,
        [(1000.0, -2000.0), (0.0, 3000.0), (3000.0, 0.0), (3000.0, 500.0)],
        heading=[math.pi / 2, 0.0, 0.0, 0.0],
        speed=[25.0, 40.0, 30.0, 30.0],
        ammo=[4, 0, 10, 10],
        t=50,
    )
    own, _, _ = obs_parts(cfg, v.obs[0, 0])
    assert own.tolist() == approx([0.25, -0.5, 0.0, 1.0, 0.25, 0.4, 1.0, 0.25])
    own, _, _ = obs_parts(cfg, v.obs[0, 1])
    assert own.tolist() == approx([0.0, 0.75, 1.0, 0.0, 1.0, 0.0, 1.0, 0.25])


def test_detection_range_decides_who_is_seen(make_state, obs_parts):
    # blue 2 at 1500 m is in slot 0, blue 3 at 2500 m and the ally at 3000 m are not seen.
    v = view_of(
        make_state,
        TWO,
        [(0.0, 0.0), (0.0, 3000.0), (1500.0, 0.0), (2500.0, 0.0)],
        heading=[0.0, 0.0, math.pi, math.pi],
        speed=[30.0, 30.0, 40.0, 30.0],
    )
    _, slots, _ = obs_parts(TWO, v.obs[0, 0])
    assert slots[0].tolist() == approx([1, 1, 0.75, 0, 0.75, -1, 0, 0, 0, 1, 0, 0])
    assert (slots[1:] == 0).all()
    _, slots, _ = obs_parts(TWO, v.obs[0, 1])  # red 1 sees nobody
    assert (slots == 0).all()


def test_detection_range_is_strict(make_state, obs_parts):
    v = view_of(make_state, TWO, [(0.0, 0.0), (0.0, 3000.0), (1999.0, 0.0), (0.0, -2001.0)])
    _, slots, _ = obs_parts(TWO, v.obs[0, 0])
    assert slots[:, PRESENT].tolist() == [1, 0, 0]
    assert slots[0, DIST] == approx(1999 / 2000)


def test_slots_are_sorted_nearest_first(make_state, obs_parts):
    # ally at 500 m, blue 2 at 800 m behind, blue 3 at 1200 m ahead
    v = view_of(make_state, TWO, [(0.0, 0.0), (0.0, 500.0), (-800.0, 0.0), (1200.0, 0.0)])
    _, slots, _ = obs_parts(TWO, v.obs[0, 0])
    assert slots[:, DIST].tolist() == approx([0.25, 0.4, 0.6])
    assert slots[:, ENEMY].tolist() == [0, 1, 1]
    assert slots[:, RX].tolist() == approx([0.0, -0.4, 0.6])
    assert slots[:, PRESENT].tolist() == [1, 1, 1]
    # the same UAVs moved: blue 3 now nearest
    v = view_of(make_state, TWO, [(0.0, 0.0), (0.0, 500.0), (-800.0, 0.0), (300.0, 0.0)])
    _, slots, _ = obs_parts(TWO, v.obs[0, 0])
    assert slots[:, DIST].tolist() == approx([0.15, 0.25, 0.4])
    assert slots[:, ENEMY].tolist() == [1, 0, 1]


def test_relative_position_in_the_body_frame(make_state, obs_parts):
    # red 0 at (100, 100) heading north: blue 3 400 m west is to its left, red 1 500 m east to
    # its right, blue 2 600 m north straight ahead.
    v = view_of(
        make_state,
        TWO,
        [(100.0, 100.0), (600.0, 100.0), (100.0, 700.0), (-300.0, 100.0)],
        heading=[math.pi / 2, math.pi / 2, 0.0, -math.pi / 2],
    )
    _, slots, _ = obs_parts(TWO, v.obs[0, 0])
    blue3, red1, blue2 = slots
    assert blue3[[RX, RY, DIST, BEARING]].tolist() == approx([0.0, 0.2, 0.2, 0.5])
    assert blue3[[COS_DH, SIN_DH]].tolist() == approx([-1.0, 0.0])  # flies south
    assert red1[[RX, RY, DIST, BEARING, ENEMY]].tolist() == approx([0.0, -0.25, 0.25, -0.5, 0])
    assert red1[[COS_DH, SIN_DH]].tolist() == approx([1.0, 0.0])  # same heading
    assert blue2[[RX, RY, DIST, BEARING]].tolist() == approx([0.3, 0.0, 0.3, 0.0])
    assert blue2[[COS_DH, SIN_DH]].tolist() == approx([0.0, -1.0])  # flies east
    # blue 2 (heading east) sees red 0 600 m south: 90 deg to its right
    assert blue2[ITS_BEARING] == approx(-0.5)


def test_zone_flags(make_state, obs_parts):
    # blue 2 400 m ahead flying away: in my zone, I am not in its zone (I am behind it).
    # blue 3 450 m to my right flying at me: not in my zone, I am in its zone.
    # red 1 200 m ahead of me on my heading: an ally, never flagged.
    v = view_of(
        make_state,
        TWO,
        [(0.0, 0.0), (200.0, 0.0), (400.0, 0.0), (0.0, -450.0)],
        heading=[0.0, math.pi, 0.0, math.pi / 2],
    )
    _, slots, _ = obs_parts(TWO, v.obs[0, 0])
    red1, blue2, blue3 = slots
    assert red1[[ENEMY, IN_MY_ZONE, ME_IN_ITS]].tolist() == [0, 0, 0]
    assert blue2[[ENEMY, IN_MY_ZONE, ME_IN_ITS]].tolist() == [1, 1, 0]
    assert abs(blue2[ITS_BEARING]) == approx(1.0)  # I am dead astern of it
    assert blue3[[ENEMY, IN_MY_ZONE, ME_IN_ITS]].tolist() == [1, 0, 1]
    assert blue3[ITS_BEARING] == approx(0.0) and blue3[BEARING] == approx(-0.5)
    # face to face at 400 m: both flags
    v = view_of(
        make_state, TWO, [(0.0, 0.0), (0.0, 3000.0), (400.0, 0.0), (3000.0, 3000.0)], heading=[0.0, 0.0, math.pi, 0.0]
    )
    _, slots, _ = obs_parts(TWO, v.obs[0, 0])
    assert slots[0, [IN_MY_ZONE, ME_IN_ITS]].tolist() == [1, 1]


def test_dead_uavs_are_not_observed(make_state, obs_parts):
    v = view_of(
        make_state, TWO, [(0.0, 0.0), (0.0, 100.0), (300.0, 0.0), (1500.0, 0.0)], alive=[True, False, False, True]
    )
    _, slots, _ = obs_parts(TWO, v.obs[0, 0])
    assert slots[:, PRESENT].tolist() == [1, 0, 0]
    assert slots[0, DIST] == approx(0.75)
    assert (slots[1:] == 0).all()


def test_local_obstacles_only_within_detection_range(make_state, obs_parts):
    cfg = SwarmConfig(n_per_team=1, obstacles=True)  # two obstacle slots
    s = make_state(
        cfg, [(0.0, 0.0), (3000.0, 3000.0)], heading=[0.0, 0.0], obstacles=[[1000.0, 0.0, 300.0], [0.0, 3500.0, 300.0]]
    )
    v = red_view(cfg, s)
    _, _, obst = obs_parts(cfg, v.obs[0, 0])
    assert obst[0].tolist() == approx([1.0, 0.5, 0.0, 0.35, 0.15])  # present, rx, ry, clearance, radius
    assert (obst[1] == 0).all()  # its edge is 3200 m away
    _, _, obst = obs_parts(cfg, v.state[0, 0])  # the critic sees both
    assert obst[0].tolist() == approx([1.0, 0.5, 0.0, 0.35, 0.15])
    assert obst[1].tolist() == approx([1.0, 0.0, 1.75, 1.6, 0.15])


def test_obstacle_slots_are_zero_without_obstacles(make_state, obs_parts):
    v = view_of(make_state, TWO, [(0.0, 0.0), (0.0, 500.0), (800.0, 0.0), (1200.0, 0.0)])
    for row in (v.obs[0, 0], v.state[0, 0]):
        _, _, obst = obs_parts(TWO, row)
        assert obst.shape == (2, 5) and (obst == 0).all()


# ---- agent-specific state ----------------------------------------------------------------------


def test_agent_specific_state_holds_everyone_in_index_order(make_state, obs_parts):
    # red 1 3000 m north and blue 2 2500 m east are out of detection range, blue 3 is dead.
    v = view_of(
        make_state,
        TWO,
        [(0.0, 0.0), (0.0, 3000.0), (2500.0, 0.0), (500.0, 0.0)],
        heading=[0.0, 0.0, math.pi, math.pi],
        speed=[30.0, 30.0, 20.0, 30.0],
        alive=[True, True, True, False],
    )
    _, local, _ = obs_parts(TWO, v.obs[0, 0])
    assert (local == 0).all()  # nobody seen
    own_s, slots, _ = obs_parts(TWO, v.state[0, 0])
    own_o, _, _ = obs_parts(TWO, v.obs[0, 0])
    assert own_s.tolist() == own_o.tolist()
    red1, blue2, blue3 = slots  # j != i in index order
    assert red1[[PRESENT, ENEMY, RX, RY, DIST, BEARING]].tolist() == approx([1, 0, 0, 1.5, 1.5, 0.5])
    assert blue2[[PRESENT, ENEMY, RX, RY, DIST, COS_DH, SPEED]].tolist() == approx([1, 1, 1.25, 0, 1.25, -1, 0])
    assert blue2[[IN_MY_ZONE, ME_IN_ITS]].tolist() == [0, 0]
    assert (blue3 == 0).all()  # dead: a zero slot
    _, slots, _ = obs_parts(TWO, v.state[0, 1])  # red 1's row: red 0, blue 2, blue 3
    assert slots[0, [PRESENT, ENEMY, RX, RY, DIST]].tolist() == approx([1, 0, 0, -1.5, 1.5])
    assert slots[1, DIST] == approx(math.hypot(2500, 3000) / 2000)
    assert (slots[2] == 0).all()


def test_dead_ally_is_zeros_in_the_state(make_state, obs_parts):
    v = view_of(
        make_state, TWO, [(0.0, 0.0), (0.0, 300.0), (1000.0, 0.0), (1000.0, 500.0)], alive=[True, False, True, True]
    )
    _, slots, _ = obs_parts(TWO, v.state[0, 0])
    assert (slots[0] == 0).all() and slots[1, PRESENT] == 1 and slots[2, PRESENT] == 1


def test_dead_agents_own_rows_are_not_zeroed_by_the_simulator(make_state, obs_parts):
    """QUESTIONABLE (hand-off to the learners): DESIGN.md section 4 says a dead agent's state
    input is a zero vector; the simulator leaves that to the consumer of RedView.alive. A dead
    agent's own rows keep its stale pose (alive feature 0) and it still observes the others."""
    v = view_of(
        make_state, TWO, [(0.0, 0.0), (0.0, 300.0), (1000.0, 0.0), (1000.0, 500.0)], alive=[True, False, True, True]
    )
    assert v.alive[0].tolist() == [True, False]
    own, slots, _ = obs_parts(TWO, v.obs[0, 1])
    assert own[6] == 0.0 and own[1] == approx(300 / 4000)
    assert slots[:, PRESENT].sum() == 3
    assert np.any(v.state[0, 1] != 0)


# ---- concat state -----------------------------------------------------------------------------


@pytest.mark.parametrize("n", [1, 3])
def test_concat_state_is_the_concatenation_of_observations(n):
    cfg = SwarmConfig(n_per_team=n, state_mode="concat", obstacles=True)
    sim = SwarmBatch(cfg, num_envs=4, seed=2)
    views = [sim.reset()]
    rng = np.random.default_rng(0)
    for _ in range(3):
        views.append(sim.step(rng.integers(0, 6, (4, n))).view)
    for v in views:
        assert v.state.shape == (4, n, n * obs_dim(cfg)) and v.state.dtype == np.float32
        for e in range(4):
            for i in range(n):
                assert np.array_equal(v.state[e, i], v.obs[e].reshape(-1))


def test_concat_mode_keeps_the_local_observations(make_state):
    pos = [(0.0, 0.0), (0.0, 500.0), (800.0, 0.0), (1200.0, 0.0)]
    a = view_of(make_state, TWO, pos)
    b = view_of(make_state, TWO.replace(state_mode="concat"), pos)
    assert np.array_equal(a.obs, b.obs) and np.array_equal(a.action_mask, b.action_mask)
    assert np.array_equal(b.state[0, 0], a.obs[0].reshape(-1))


# ---- action mask and death mask ----------------------------------------------------------------


def test_action_mask(make_state):
    cfg = SwarmConfig(n_per_team=4)  # red 0..3, blue 4..7
    # red 0: blue 4 in its sector -> fire; red 1: only red 0 (an ally) ahead -> no fire;
    # red 2: blue 6 in its sector but no ammo -> no fire; red 3: dead -> only no-op.
    pos = [
        (0.0, 0.0),
        (-200.0, 0.0),
        (0.0, 2000.0),
        (0.0, -2000.0),
        (400.0, 0.0),
        (-3000.0, 3000.0),
        (300.0, 2000.0),
        (3000.0, -3000.0),
    ]
    v = view_of(
        make_state,
        cfg,
        pos,
        heading=[0.0] * 8,
        ammo=[10, 10, 0, 10, 10, 10, 10, 10],
        alive=[True, True, True, False, True, True, True, True],
    )
    assert v.action_mask[0].tolist() == [
        [1, 1, 1, 1, 1, 1],
        [1, 1, 1, 1, 1, 0],
        [1, 1, 1, 1, 1, 0],
        [1, 0, 0, 0, 0, 0],
    ]
    assert v.alive[0].tolist() == [True, True, True, False]


@pytest.mark.parametrize(
    "target, available",
    [
        ((599.0, 0.0), 1),
        ((601.0, 0.0), 0),
        ((500 * math.cos(math.radians(29)), 500 * math.sin(math.radians(29))), 1),
        ((500 * math.cos(math.radians(31)), 500 * math.sin(math.radians(31))), 0),
        ((-300.0, 0.0), 0),
    ],
)
def test_fire_mask_follows_the_attack_sector(make_state, target, available):
    cfg = SwarmConfig(n_per_team=1)
    v = view_of(make_state, cfg, [(0.0, 0.0), target], heading=[0.0, 0.0])
    assert v.action_mask[0, 0, FIRE] == available
    assert v.action_mask[0, 0, :FIRE].tolist() == [1] * 5


def test_dead_blue_in_sector_does_not_enable_fire(make_state):
    cfg = SwarmConfig(n_per_team=2)
    v = view_of(
        make_state,
        cfg,
        [(0.0, 0.0), (0.0, 2000.0), (300.0, 0.0), (3000.0, 0.0)],
        heading=[0.0] * 4,
        alive=[True, True, False, True],
    )
    assert v.action_mask[0, 0, FIRE] == 0


def test_masks_after_a_death_in_a_step(make_state, step_state):
    cfg = SwarmConfig(n_per_team=2, p_kill=1.0)
    s = make_state(
        cfg, [(0.0, 0.0), (0.0, 2000.0), (-300.0, 0.0), (3000.0, 3000.0)], heading=[0.0, 0.0, 0.0, 0.0]
    )  # blue 2 behind red 0
    tr = step_state(cfg, s, [0, 0, FIRE, 0])
    v = red_view(cfg, tr.state)
    assert v.alive[0].tolist() == [False, True]
    assert v.action_mask[0, 0].tolist() == [1, 0, 0, 0, 0, 0]


@pytest.mark.parametrize(
    "n, obstacles, mode",
    [(3, True, "agent_specific"), (10, True, "agent_specific"), (2, False, "concat"), (5, True, "concat")],
)
def test_observations_and_states_stay_within_their_declared_bounds(n, obstacles, mode):
    """The bounded spaces of the PettingZoo face hold every value a random episode produces
    (deaths, crashes, arena walls included)."""
    cfg = SwarmConfig(n_per_team=n, obstacles=obstacles, state_mode=mode)
    lo, hi = observation_bounds(cfg)
    slo, shi = state_bounds(cfg)
    sim = SwarmBatch(cfg, num_envs=32, seed=n)
    view = sim.reset()
    g = np.random.default_rng(0)
    for _ in range(300):
        assert ((view.obs >= lo) & (view.obs <= hi)).all()
        assert ((view.state >= slo) & (view.state <= shi)).all()
        view = sim.step(g.integers(0, 6, (32, n))).view
