"""The PettingZoo face: PettingZoo's own checks, and that it is a thin adapter over SwarmBatch."""

import re
import warnings

import numpy as np
import pytest
from pettingzoo.test import parallel_api_test, parallel_seed_test, render_test
from pettingzoo.utils.conversions import parallel_to_aec

from pipeline.env import SwarmBatch, SwarmConfig, obs_dim, parallel_env, state_dim
from pipeline.env.config import FIRE, NOOP

CFG = SwarmConfig(n_per_team=3)
CFG_OBST = SwarmConfig(n_per_team=3, obstacles=True)


def random_policy(rng):
    """Uniform over each live agent's available actions."""

    def act(obs, agents):
        return {a: int(rng.choice(np.flatnonzero(obs[a]["action_mask"]))) for a in agents}

    return act


def run_episode(env, seed, policy_seed=0):
    """-> list of per-step (obs, rewards, terminations, truncations, infos), reset included."""
    act = random_policy(np.random.default_rng(policy_seed))
    obs, infos = env.reset(seed=seed)
    trace = [(obs, {}, {}, {}, infos)]
    while env.agents:
        out = env.step(act(obs, env.agents))
        obs = out[0]
        trace.append(out)
    return trace


def first_death(seed_range=range(30), cfg=CFG):
    """A (seed, step) where red flying straight loses a UAV while the episode goes on."""
    for seed in seed_range:
        env = parallel_env(cfg)
        env.reset(seed=seed)
        for k in range(cfg.max_steps):
            _, _, term, _, _ = env.step({a: NOOP for a in env.agents})
            if env.agents and len(env.agents) < cfg.n_per_team:
                return seed, k
            if not env.agents:
                break
    raise AssertionError("no seed with a mid-episode red death")


# ---- PettingZoo's own tests ----------------------------------------------------------------


@pytest.mark.parametrize("cfg", [CFG, CFG_OBST], ids=["open", "obstacles"])
def test_pettingzoo_parallel_api(cfg):
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # the API test reports most problems as warnings
        parallel_api_test(parallel_env(cfg), num_cycles=cfg.max_steps + 10)


def test_pettingzoo_seed():
    parallel_seed_test(lambda: parallel_env(CFG_OBST))


def test_pettingzoo_render():
    # render_test first builds the env with render_mode="human" only to read its metadata;
    # this env offers "rgb_array" alone, so the factory maps other modes to None.
    def aec_fn(render_mode=None):
        mode = render_mode if render_mode == "rgb_array" else None
        return parallel_to_aec(parallel_env(CFG_OBST, render_mode=mode))

    render_test(aec_fn)


# ---- spaces and shapes ----------------------------------------------------------------------


def test_spaces_and_observations():
    env = parallel_env(CFG_OBST)
    assert env.possible_agents == ["red_0", "red_1", "red_2"]
    assert env.metadata["name"] == "uav_swarm_v0"
    obs, infos = env.reset(seed=1)
    assert env.agents == env.possible_agents and set(infos) == set(env.agents)
    for a in env.agents:
        assert env.observation_space(a) is env.observation_space(a)
        assert env.action_space(a).n == 6
        assert obs[a]["observation"].dtype == np.float32
        assert obs[a]["observation"].shape == (obs_dim(CFG_OBST),)
        assert obs[a]["action_mask"].dtype == np.int8 and obs[a]["action_mask"].shape == (6,)
        assert env.observation_space(a).contains(obs[a])
    assert env.state().shape == env.state_space.shape == (3 * state_dim(CFG_OBST),)
    assert env.state_space.contains(env.state())
    concat = parallel_env(CFG.replace(state_mode="concat"))
    concat.reset(seed=0)
    assert concat.state().shape == concat.state_space.shape == (3 * 3 * obs_dim(CFG),)
    with pytest.raises(ValueError, match="red_9"):
        env.action_space("red_9")


def test_snapshot_is_the_batch_snapshot():
    env = parallel_env(CFG_OBST)
    env.reset(seed=4)
    snap = env.snapshot()
    assert snap["pos"].shape == (6, 2) and snap["obstacles"].shape == (2, 3) and snap["t"] == 0
    assert list(snap["team"]) == [0, 0, 0, 1, 1, 1]


# ---- determinism and agreement with the batch -------------------------------------------------


def test_same_seed_same_episode():
    a = run_episode(parallel_env(CFG_OBST), seed=11)
    b = run_episode(parallel_env(CFG_OBST), seed=11)
    assert len(a) == len(b)
    for (oa, ra, ta, ua, ia), (ob, rb, tb, ub, ib) in zip(a, b):
        assert oa.keys() == ob.keys() and (ra, ta, ua, ia) == (rb, tb, ub, ib)
        for k in oa:
            np.testing.assert_array_equal(oa[k]["observation"], ob[k]["observation"])
            np.testing.assert_array_equal(oa[k]["action_mask"], ob[k]["action_mask"])
    c = run_episode(parallel_env(CFG_OBST), seed=12)
    assert not np.array_equal(a[0][0]["red_0"]["observation"], c[0][0]["red_0"]["observation"])


def test_unseeded_resets_are_reproducible_and_follow_the_stream():
    e1, e2 = parallel_env(CFG), parallel_env(CFG)
    np.testing.assert_array_equal(e1.reset()[0]["red_0"]["observation"], e2.reset()[0]["red_0"]["observation"])
    # reset(seed=s) then reset() walks the episodes of SwarmBatch(seed=s)'s arena 0.
    env = parallel_env(CFG)
    env.reset(seed=5)
    obs, _ = env.reset()
    batch = SwarmBatch(CFG, num_envs=1, seed=5, autoreset=False)
    batch.reset()
    view = batch.reset(mask=np.ones(1, bool))
    np.testing.assert_array_equal(obs["red_1"]["observation"], view.obs[0, 1])


def test_values_match_swarm_batch():
    seed = 7
    env = parallel_env(CFG_OBST)
    batch = SwarmBatch(CFG_OBST, num_envs=1, seed=seed, autoreset=False)
    view = batch.reset()
    obs, _ = env.reset(seed=seed)
    act = random_policy(np.random.default_rng(3))
    while True:
        for i, a in enumerate(env.possible_agents):
            if a in obs:
                np.testing.assert_array_equal(obs[a]["observation"], view.obs[0, i])
                np.testing.assert_array_equal(obs[a]["action_mask"], view.action_mask[0, i])
        np.testing.assert_array_equal(env.state(), view.state[0].reshape(-1))
        if not env.agents:
            break
        actions = act(obs, env.agents)
        joint = np.array([[actions.get(a, NOOP) for a in env.possible_agents]])
        obs, rew, _, _, _ = env.step(actions)
        out = batch.step(joint)
        view = out.view
        for a in rew:
            assert rew[a] == out.reward[0, env.possible_agents.index(a)]
        snap, ref = env.snapshot(), batch.snapshot(0)
        for k in ("pos", "heading", "alive", "ammo"):
            np.testing.assert_array_equal(snap[k], ref[k])


# ---- agents leaving -----------------------------------------------------------------------------


def test_dead_agents_leave():
    seed, k = first_death()
    env = parallel_env(CFG)
    env.reset(seed=seed)
    for _ in range(k):
        env.step({a: NOOP for a in env.agents})
    before = env.agents[:]
    obs, rew, term, trunc, infos = env.step({a: NOOP for a in env.agents})
    dead = [a for a in before if a not in env.agents]
    assert dead and set(obs) == set(rew) == set(term) == set(infos) == set(before)
    for a in dead:
        assert term[a] and not trunc[a] and rew[a] <= CFG.reward_death + CFG.reward_kill
        assert infos[a]["death"] in ("shot", "crash")
        assert obs[a]["action_mask"].tolist() == [1, 0, 0, 0, 0, 0]
    # a client that keeps stepping every agent it knows (TorchRL) is not an error: ignored
    live = env.agents[:]
    obs, rew, term, trunc, infos = env.step({dead[0]: FIRE, **{a: NOOP for a in live}})
    assert dead[0] not in obs and set(obs) == set(live)
    with pytest.raises(ValueError, match="unknown agent 'red_99'"):
        env.step({"red_99": NOOP})
    with pytest.raises(ValueError, match=re.escape(repr(dead[0]))):
        env.step({dead[0]: 7})


def test_time_limit_truncates_everyone():
    cfg = SwarmConfig(n_per_team=3, enemy="idle", max_steps=15)
    env = parallel_env(cfg)
    env.reset(seed=0)
    for _ in range(cfg.max_steps):
        assert env.agents
        obs, rew, term, trunc, infos = env.step({a: NOOP for a in env.agents})
    assert env.agents == []
    assert all(trunc.values()) and not any(term.values())
    assert all(i["outcome"] == 0 and i["length"] == cfg.max_steps and not i["red_win"] for i in infos.values())
    with pytest.raises(RuntimeError):
        env.step({})


def test_wipe_out_terminates_everyone():
    cfg = SwarmConfig(n_per_team=2, p_kill=1.0)
    env = parallel_env(cfg)
    env.reset(seed=0)
    while env.agents:
        obs, rew, term, trunc, infos = env.step({a: NOOP for a in env.agents})
    assert all(term.values()) and not any(trunc.values())
    info = next(iter(infos.values()))
    assert info["length"] < cfg.max_steps and 2 in (info["red_lost"], info["blue_lost"])


# ---- actions --------------------------------------------------------------------------------------


def test_bad_actions_raise_naming_the_agent():
    env = parallel_env(CFG)
    env.reset(seed=0)
    for actions, name in [
        ({"blue_0": 0}, "blue_0"),
        ({"red_3": 0}, "red_3"),
        ({"red_1": 6}, "red_1"),
        ({"red_2": -1}, "red_2"),
        ({"red_0": 1.5}, "red_0"),
        ({"red_0": None}, "red_0"),
    ]:
        with pytest.raises(ValueError, match=re.escape(repr(name))):
            env.step(actions)
    assert env.snapshot()["t"] == 0  # a rejected step changes nothing


def test_masked_fire_is_a_wasted_shot_not_an_error():
    env = parallel_env(CFG)
    obs, _ = env.reset(seed=0)
    assert obs["red_0"]["action_mask"][FIRE] == 0  # enemies start 3 km away
    env.step({a: FIRE for a in env.agents})
    assert env.snapshot()["ammo"][:3].tolist() == [CFG.ammo - 1] * 3


def test_missing_actions_are_no_ops():
    a, b = parallel_env(CFG), parallel_env(CFG)
    a.reset(seed=2)
    b.reset(seed=2)
    oa = a.step({"red_0": 1})[0]
    ob = b.step({"red_0": 1, "red_1": NOOP, "red_2": NOOP})[0]
    for k in oa:
        np.testing.assert_array_equal(oa[k]["observation"], ob[k]["observation"])
