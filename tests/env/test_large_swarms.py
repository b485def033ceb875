"""Teams past 10 vs 10 (DESIGN.md section 10): ranks at the start, the nearest 19 others in
observations and states, the paper's scales unchanged."""

from __future__ import annotations

import numpy as np
import pytest

from pipeline.env import SwarmBatch, SwarmConfig
from pipeline.env.dynamics import episode_over, start_lines
from pipeline.env.mirror import either_side
from pipeline.env.observe import PAIR, agent_specific_state, local_observation, obs_dim
from pipeline.env.policies import heuristic


def test_new_fields_stay_out_of_the_config_dict_and_the_paper_scales_keep_one_line():
    assert not {"observe_nearest", "line_size", "rank_gap"} & set(SwarmConfig(n_per_team=10).to_dict())
    for n in (3, 5, 10):
        x, y = start_lines(SwarmConfig(n_per_team=n))
        line = (np.arange(n) - (n - 1) / 2) * 200.0
        assert np.array_equal(y, np.concatenate([line, line])) and set(x) == {-1500.0, 1500.0}
        assert obs_dim(SwarmConfig(n_per_team=n)) == 8 + PAIR * (2 * n - 1) + 5 * 2  # and two obstacle slots


def test_a_large_team_starts_in_ranks_each_side_the_other_turned_about():
    cfg = SwarmConfig(n_per_team=50)
    x, y = start_lines(cfg)
    red_x, red_y, blue_x, blue_y = x[:50], y[:50], x[50:], y[50:]
    assert sorted(set(red_x)) == [-1900.0, -1700.0, -1500.0] and np.bincount(
        (-1500 - red_x).astype(int) // 200
    ).tolist() == [20, 20, 10]
    assert np.array_equal(blue_x, -red_x[::-1]) and np.array_equal(blue_y, -red_y[::-1])
    assert len(set(zip(red_x, red_y))) == 50  # nobody starts on anybody
    with pytest.raises(ValueError, match="ranks"):
        SwarmConfig(n_per_team=100, rank_gap=700.0)  # the last rank would stand outside the arena


def test_observations_hold_the_nearest_19_others():
    cfg = SwarmConfig(n_per_team=20)
    assert obs_dim(cfg) == obs_dim(SwarmConfig(n_per_team=10))  # a fixed width past 10 vs 10
    sim = SwarmBatch(cfg, 4, seed=3)
    sim.reset()
    for _ in range(30):
        sim.step(heuristic(cfg, sim.state, 0))
    s = sim.state
    obs, state = local_observation(cfg, s), agent_specific_state(cfg, s)
    slots = lambda a: a[..., 8 : 8 + PAIR * 19].reshape(*a.shape[:2], 19, PAIR)  # noqa: E731
    dist = s.geometry.dist[:, :20] / cfg.detect_range
    for got, limit in ((slots(obs), 1.0), (slots(state), np.inf)):
        present = got[..., 0] > 0
        d = np.where(present, got[..., 4], np.inf)
        assert (np.diff(d, axis=2)[present[..., 1:]] >= 0).all()  # nearest first
        live = np.where(s.alive[:, None, :], dist, np.inf)
        live[:, np.arange(20), np.arange(20)] = np.inf
        live[live >= limit] = np.inf
        nineteenth = np.sort(live, axis=2)[:, :, :19]
        assert np.allclose(np.where(present, got[..., 4], np.inf), nineteenth)


def test_the_mirror_flies_blue_as_blue_at_50v50():
    cfg = SwarmConfig(n_per_team=50)
    mirrored = either_side(lambda c, st: heuristic(c, st, 0), "heuristic_mirrored")
    sim = SwarmBatch(cfg, 2, seed=5, autoreset=False)
    sim.reset()
    for _ in range(40):
        assert np.array_equal(mirrored(cfg, sim.state, 1), heuristic(cfg, sim.state, 1))
        sim.step(heuristic(cfg, sim.state, 0))
    assert not episode_over(cfg, sim.state).all()


def test_100v100_plays_an_episode_to_its_end():
    cfg = SwarmConfig(n_per_team=100, max_steps=200)
    sim = SwarmBatch(cfg, 2, seed=1, autoreset=False)
    view = sim.reset()
    assert view.obs.shape == (2, 100, obs_dim(cfg)) and np.isfinite(view.obs).all()
    while not episode_over(cfg, sim.state).all():
        sim.step(heuristic(cfg, sim.state, 0))
    assert (~sim.state.alive).sum() > 0  # they met and fought
