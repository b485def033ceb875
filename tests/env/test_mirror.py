"""The blue side's face (pipeline.env.mirror): red-side code on the mirrored state flies blue."""

from __future__ import annotations

import numpy as np
import pytest

from pipeline.env import SwarmBatch, SwarmConfig, rollout
from pipeline.env.dynamics import episode_over
from pipeline.env.mirror import either_side, mirror_state
from pipeline.env.observe import red_view
from pipeline.env.policies import heuristic, uniform_random
from pipeline.env.registry import ENEMY_POLICIES
from pipeline.env.rng import mirrored_seed

red_only_heuristic = either_side(lambda cfg, state: heuristic(cfg, state, 0), "heuristic_mirrored")


@pytest.mark.parametrize("n,obstacles", [(3, False), (10, True)])
def test_heuristic_on_the_mirror_is_blue_heuristic_step_by_step(n, obstacles):
    cfg = SwarmConfig(n_per_team=n, obstacles=obstacles)
    sim = SwarmBatch(cfg, 16, seed=5, autoreset=False)
    sim.reset()
    steps = 0
    while not episode_over(cfg, sim.state).all():
        assert np.array_equal(red_only_heuristic(cfg, sim.state, 1), heuristic(cfg, sim.state, 1))
        sim.step(heuristic(cfg, sim.state, 0))
        steps += 1
    assert steps > 20


def test_heuristic_against_itself_same_outcomes_as_the_mirrored_episode(monkeypatch):
    monkeypatch.setitem(ENEMY_POLICIES, "heuristic_mirrored", red_only_heuristic)
    direct = rollout.play_team(SwarmConfig(n_per_team=3), heuristic, 64, seed=7)
    mirrored = rollout.play_team(SwarmConfig(n_per_team=3, enemy="heuristic_mirrored"), heuristic, 64, seed=7)
    assert direct == mirrored
    assert 0 < direct["win_rate"] < 1 and direct["kills"] > 0


def test_mirror_swaps_teams_and_rotates():
    cfg = SwarmConfig(n_per_team=3, obstacles=True)
    sim = SwarmBatch(cfg, 4, seed=1)
    sim.reset()
    for _ in range(7):
        sim.step(heuristic(cfg, sim.state, 0))
    s = sim.state
    m = mirror_state(cfg, s)
    # blue UAV j (index 3 + j) is red slot n-1-j; red UAV i is blue slot n-1-i
    np.testing.assert_array_equal(m.pos[:, 0], -s.pos[:, 5])
    np.testing.assert_array_equal(m.pos[:, 5], -s.pos[:, 0])
    np.testing.assert_array_equal(m.alive, s.alive[:, ::-1])
    np.testing.assert_array_equal(m.obstacles[..., :2], -s.obstacles[..., :2])
    np.testing.assert_allclose(np.cos(m.heading), -np.cos(s.heading[:, ::-1]), atol=1e-12)
    np.testing.assert_array_equal(m.geometry.in_sector, s.geometry.in_sector[:, ::-1, ::-1])
    assert m.seed == mirrored_seed(s.seed) != s.seed and mirrored_seed(m.seed) == s.seed
    back = mirror_state(cfg, m)
    np.testing.assert_array_equal(back.pos, s.pos)
    np.testing.assert_allclose(np.sin(back.heading), np.sin(s.heading), atol=1e-12)


def test_blue_view_has_enemies_in_enemy_slots():
    """Blue's observation from the mirror: allies first, the enemy flag on red's UAVs, own
    position in the rotated frame (blue starts on the red start line)."""
    cfg = SwarmConfig(n_per_team=3, detect_range=1e5)
    sim = SwarmBatch(cfg, 2, seed=3)
    sim.reset()
    view = red_view(cfg, mirror_state(cfg, sim.state))
    red = red_view(cfg, sim.state)
    assert view.obs.shape == red.obs.shape
    own_x = view.obs[..., 0] * cfg.arena_half
    np.testing.assert_allclose(own_x, -sim.state.pos[:, 3:, 0][:, ::-1], rtol=1e-5)
    enemy_flags = view.obs[..., 8 + 1 :: 12][..., :5]  # the `enemy` feature of the 5 other slots
    assert enemy_flags.sum(-1).tolist() == [[3, 3, 3], [3, 3, 3]]


def test_random_team_on_the_mirror_draws_other_streams():
    cfg = SwarmConfig(n_per_team=4)
    sim = SwarmBatch(cfg, 8, seed=2)
    sim.reset()
    blue = either_side(lambda c, s: uniform_random(c, s, 0))(cfg, sim.state, 1)
    red = uniform_random(cfg, sim.state, 0)
    assert not np.array_equal(blue, red[:, ::-1])


def test_asymmetric_start_lines_are_refused():
    cfg = SwarmConfig(n_per_team=2, x_min=-1000.0, x_max=1500.0)
    sim = SwarmBatch(cfg, 1)
    sim.reset()
    with pytest.raises(ValueError, match="x_min == -x_max"):
        mirror_state(cfg, sim.state)
