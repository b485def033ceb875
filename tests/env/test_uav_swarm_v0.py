"""The scenario as a PettingZoo environment module: PettingZoo's whole test suite on it, and
the two switches clients need (obs_format, dead_agents)."""

from __future__ import annotations

import warnings

import numpy as np
import pytest
from pettingzoo.test import api_test, max_cycles_test, parallel_api_test, parallel_seed_test, render_test, seed_test
from pettingzoo.test.state_test import state_test

from pipeline.core.errors import ConfigError
from pipeline.env import SwarmConfig, obs_dim, uav_swarm_v0
from pipeline.env.config import FIRE, NOOP

FAST = dict(x_min=-700.0, x_max=700.0, p_kill=1.0)  # deaths within a few steps


@pytest.mark.parametrize(
    "kw",
    [
        {},
        {"obs_format": "flat", "dead_agents": "keep", "n_per_team": 5, "obstacles": True},
        {"obs_format": "rllib", **FAST},
        {"dead_agents": "keep", **FAST},
        {"obs_format": "flat", "n_per_team": 10, **FAST},
    ],
)
def test_pettingzoo_parallel_and_aec_api_tests(kw):
    parallel_api_test(uav_swarm_v0.parallel_env(**kw), num_cycles=300)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # "all zeros": a destroyed UAV's observation in "keep"
        api_test(uav_swarm_v0.env(**kw), num_cycles=300)


def test_pettingzoo_seed_max_cycles_render_and_state_tests():
    parallel_seed_test(lambda: uav_swarm_v0.parallel_env(**FAST))
    seed_test(lambda: uav_swarm_v0.env(**FAST))
    max_cycles_test(uav_swarm_v0)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # "human" without a display warns, shows nothing
        render_test(uav_swarm_v0.env)
    state_test(uav_swarm_v0.env(), uav_swarm_v0.raw_env())


def test_keywords_are_the_scenario_plus_the_env_options():
    env = uav_swarm_v0.parallel_env(n_per_team=5, obstacles=True, enemy="pursuit", max_cycles=50, seed=3)
    assert env.cfg == SwarmConfig(n_per_team=5, obstacles=True, enemy="pursuit", max_steps=50)
    assert uav_swarm_v0.parallel_env(max_steps=50, max_cycles=50).cfg.max_steps == 50
    with pytest.raises(ConfigError, match="max_cycles=40 and max_steps=50 disagree"):
        uav_swarm_v0.parallel_env(max_steps=50, max_cycles=40)
    with pytest.raises(ConfigError, match="unknown SwarmConfig field"):
        uav_swarm_v0.parallel_env(n_per_tem=3)
    with pytest.raises(ValueError, match="obs_format"):
        uav_swarm_v0.parallel_env(obs_format="tuple")


def test_flat_observations_are_bounded_and_the_mask_is_in_infos():
    env = uav_swarm_v0.parallel_env(obs_format="flat", obstacles=True, **FAST)
    space = env.observation_space("red_0")
    assert space.shape == (obs_dim(env.cfg),) and np.isfinite(space.low).all() and np.isfinite(space.high).all()
    obs, infos = env.reset(seed=1)
    rng = np.random.default_rng(0)
    while env.agents:
        for a in env.agents:
            assert space.contains(obs[a])
            np.testing.assert_array_equal(infos[a]["action_mask"], env.action_mask(a))
        obs, _, _, _, infos = env.step(
            {a: int(rng.choice(np.flatnonzero(infos[a]["action_mask"]))) for a in env.agents}
        )


def test_keep_holds_the_team_until_the_end_with_zeroed_dead_agents():
    env = uav_swarm_v0.parallel_env(dead_agents="keep", **FAST)
    obs, _ = env.reset(seed=0)
    gone: set[str] = set()
    rewards_after_death = []
    while env.agents:
        assert env.agents == env.possible_agents  # nobody leaves before the end
        obs, rew, term, trunc, infos = env.step({a: FIRE for a in env.agents})  # departed: ignored
        ended = not env.agents
        for a in env.possible_agents:
            if a in gone:
                rewards_after_death.append(rew[a])
                assert not obs[a]["observation"].any()
                assert obs[a]["action_mask"].tolist() == [1, 0, 0, 0, 0, 0]
            if "death" in infos[a]:
                gone.add(a)
            assert term[a] or trunc[a] if ended else not (term[a] or trunc[a])
    assert gone and rewards_after_death and not any(rewards_after_death)
    assert all(term[a] for a in gone)


def test_keep_and_remove_fly_the_same_episode():
    """The switch changes the interface only: the same seed and live actions give the same
    simulator episode."""
    outcomes = []
    for dead in ("remove", "keep"):
        env = uav_swarm_v0.parallel_env(dead_agents=dead, **FAST)
        env.reset(seed=5)
        while env.agents:
            _, _, _, _, infos = env.step({a: NOOP for a in env.agents})
        outcomes.append(next(iter(infos.values()))["outcome"])
        outcomes.append(env.snapshot()["alive"].tolist())
    assert outcomes[0] == outcomes[2] and outcomes[1] == outcomes[3]
