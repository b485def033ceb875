"""RLlib on the scenario: RLlib's own PettingZoo wrapper over `uav_swarm_v0.parallel_env`, and
PPO on the new API stack, one shared policy for the red team, with RLlib's action-masking
RLModule over obs_format="rllib" and with PPO's default model over obs_format="flat".

Both `dead_agents` modes work. What once broke RLlib: `ParallelPettingZooEnv` ends an episode
only when *every* agent of the last step is terminated, or every one truncated; a time limit
reached after a death (under "keep", or a death in the last step under "remove") mixed the two,
RLlib stepped the finished env again and failed. The env now truncates everyone at the limit
(the dead also stay terminated), which the first two tests pin.
"""

from __future__ import annotations

import importlib.util
import math

import numpy as np
import pytest
import torch

from pipeline.env import uav_swarm_v0
from pipeline.env.config import FIRE, NOOP

# RLlib (the `ray` extra) is imported where a test uses it, not at collection: ~2.5 s that every
# pytest worker would pay whether it runs this file or not.
pytestmark = pytest.mark.skipif(importlib.util.find_spec("ray.rllib") is None, reason="ray[rllib] is not installed")

# The armies start 1.4 km apart and a shot kills half the time: deaths within a few steps,
# and short episodes that mostly end at the time limit with both teams standing.
FAST = dict(x_min=-700.0, x_max=700.0, p_kill=0.5, max_cycles=25)


def rllib_env(par_env):
    """RLlib's own PettingZoo wrapper over `par_env`."""
    from ray.rllib.env.wrappers.pettingzoo_env import ParallelPettingZooEnv

    return ParallelPettingZooEnv(par_env)


def masked_random(rng, obs):
    return {a: int(rng.choice(np.flatnonzero(o["action_mask"]))) for a, o in obs.items()}


# ---- the wrapper alone ---------------------------------------------------------------------------


@pytest.mark.parametrize("dead_agents", ["remove", "keep"])
def test_parallel_pettingzoo_env_steps_episodes_with_deaths_and_renders(dead_agents):
    """RLlib's episode ends exactly when the PettingZoo env's does, deaths or not; render works."""
    env = rllib_env(
        uav_swarm_v0.parallel_env(render_mode="rgb_array", obs_format="rllib", dead_agents=dead_agents, **FAST)
    )
    assert sorted(env.possible_agents) == ["red_0", "red_1", "red_2"]
    endings = set()
    for seed in range(12):
        obs, _ = env.reset(seed=seed)
        if seed == 0:  # a frame costs 0.3 s: the first episode only
            frame = env.render()  # the wrapper passes render_mode along
            assert frame.ndim == 3 and frame.shape[2] == 3 and frame.dtype == np.uint8
        rng, died = np.random.default_rng(seed), set()
        while True:
            obs, rew, term, trunc, infos = env.step(masked_random(rng, obs))
            assert set(obs) == set(rew) == set(infos) == set(term) - {"__all__"} == set(trunc) - {"__all__"}
            died |= {a for a, i in infos.items() if "death" in i}
            over = not env.par_env.agents
            assert (term["__all__"] or trunc["__all__"]) == over, (seed, term, trunc)
            if over:
                break
            if dead_agents == "remove":
                assert not died & set(env.par_env.agents)
        if seed == 0:
            assert died and env.render().shape == frame.shape
        endings.add(("truncated" if trunc["__all__"] else "terminated", bool(died)))
        if trunc["__all__"]:
            assert all(trunc[a] for a in obs) and all(term[a] for a in died & set(obs))
        if ("truncated", True) in endings:  # the case that used to break RLlib
            break
    assert ("truncated", True) in endings


def test_a_death_in_the_last_step_still_ends_the_episode_for_rllib():
    """dead_agents="remove": a UAV destroyed in the time-limit step is terminated and truncated."""
    long = {**FAST, "max_cycles": 200}
    for seed in range(30):
        env = uav_swarm_v0.parallel_env(**long)
        env.reset(seed=seed)
        for k in range(1, 201):
            env.step({a: NOOP for a in env.agents})
            if 0 < len(env.agents) < 3:
                break
        if 0 < len(env.agents) < 3:
            break
    else:
        pytest.fail("no seed with a red death while the episode goes on")
    env = rllib_env(uav_swarm_v0.parallel_env(**{**FAST, "max_cycles": k}))
    env.reset(seed=seed)
    for _ in range(k):
        obs, rew, term, trunc, infos = env.step({a: NOOP for a in env.par_env.agents})
    dead = [a for a, i in infos.items() if "death" in i]
    assert dead and not env.par_env.agents and next(iter(infos.values()))["length"] == k
    assert trunc["__all__"] and all(term[a] and trunc[a] for a in dead)


# ---- PPO -------------------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def local_ray():
    import ray

    # RLlib's seeding turns on torch's deterministic algorithms for the whole process
    # (ray.rllib.utils.torch_utils.set_torch_seed, without CUDA); the tests after these in the
    # same pytest worker get the process back as it was
    deterministic, cudnn = torch.are_deterministic_algorithms_enabled(), torch.backends.cudnn.deterministic
    ray.init(num_cpus=1, include_dashboard=False, log_to_driver=False)
    yield
    ray.shutdown()
    torch.use_deterministic_algorithms(deterministic)
    torch.backends.cudnn.deterministic = cudnn


def ppo_config(env_name, **module):
    from ray.rllib.algorithms.ppo import PPOConfig

    return (
        PPOConfig()
        .environment(env_name)
        .multi_agent(policies={"shared"}, policy_mapping_fn=lambda agent_id, episode, **kw: "shared")
        .rl_module(**module)
        .env_runners(num_env_runners=0)
        .training(train_batch_size_per_learner=128, minibatch_size=64, num_epochs=1)
        .debugging(seed=0)
    )


def check_iteration(result):
    losses = result["learners"]["shared"]
    for key in ("total_loss", "policy_loss", "vf_loss"):
        assert math.isfinite(losses[key]), (key, losses[key])
    assert result["env_runners"]["num_env_steps_sampled"] > 0


def stacked(obs_list):
    """A list of {"observations", "action_mask"} dicts (or one dict of arrays) -> (obs, mask)."""
    if isinstance(obs_list, dict):
        return np.asarray(obs_list["observations"]), np.asarray(obs_list["action_mask"])
    return (np.stack([o["observations"] for o in obs_list]), np.stack([o["action_mask"] for o in obs_list]))


def test_ppo_with_the_action_masking_module_trains_and_respects_the_mask(local_ray):
    from ray.rllib.core.rl_module.multi_rl_module import MultiRLModuleSpec
    from ray.rllib.core.rl_module.rl_module import RLModuleSpec
    from ray.rllib.examples.rl_modules.classes.action_masking_rlm import ActionMaskingTorchRLModule
    from ray.tune.registry import register_env

    register_env("uav_swarm_rllib", lambda cfg: rllib_env(uav_swarm_v0.parallel_env(**cfg)))
    config = ppo_config(
        "uav_swarm_rllib",
        rl_module_spec=MultiRLModuleSpec(
            rl_module_specs={
                "shared": RLModuleSpec(
                    module_class=ActionMaskingTorchRLModule,
                    model_config={"fcnet_hiddens": [32], "head_fcnet_hiddens": [32]},
                )
            }
        ),
    )
    config.environment(env_config={"obs_format": "rllib", "dead_agents": "remove", **FAST})
    algo = config.build_algo()
    try:
        check_iteration(algo.train())

        # Every action the trained policy sampled was available to its agent.
        obs, masks, actions = [], [], []
        for episode in algo.env_runner.sample(num_timesteps=60, explore=True):
            for sa in episode.agent_episodes.values():
                if len(sa) == 0:
                    continue
                o, m = stacked(sa.get_observations())
                a = np.asarray(sa.get_actions())
                obs.append(o[: len(a)]), masks.append(m[: len(a)]), actions.append(a)
        obs, masks, actions = np.concatenate(obs), np.concatenate(masks), np.concatenate(actions)
        assert masks.dtype == np.int8 and len(actions) >= 60
        assert (masks == 0).any()  # the check has teeth: some actions were masked
        assert masks[np.arange(len(actions)), actions].all()

        # The module's own distribution puts no mass on masked actions, whatever the mask.
        module = algo.get_module("shared")
        rng = np.random.default_rng(0)
        test_masks = rng.integers(0, 2, masks.shape).astype(np.int8)
        test_masks[:, NOOP] = 1
        test_masks[:10] = [1, 0, 0, 0, 0, 0]  # a destroyed UAV's mask
        for forward in (module.forward_inference, module.forward_exploration):
            with torch.no_grad():
                out = forward(
                    {"obs": {"observations": torch.from_numpy(obs), "action_mask": torch.from_numpy(test_masks)}}
                )
            probs = torch.softmax(out["action_dist_inputs"], -1).numpy()
            assert np.isfinite(probs).all()
            assert probs[test_masks == 0].max() < 1e-6
            np.testing.assert_allclose(probs[:10, NOOP], 1.0, atol=1e-6)
        assert test_masks[:, FIRE].any() and not test_masks[:10, FIRE].any()
    finally:
        algo.stop()


def test_ppo_default_model_on_flat_observations(local_ray):
    """obs_format="flat": a Box observation, so PPO's default model builds (the mask rides in
    infos, unused: a masked fire is a wasted shot). dead_agents="keep", the other mode, here."""
    from ray.tune.registry import register_env

    register_env("uav_swarm_flat", lambda cfg: rllib_env(uav_swarm_v0.parallel_env(**cfg)))
    config = ppo_config("uav_swarm_flat", model_config={"fcnet_hiddens": [32]})
    config.environment(env_config={"obs_format": "flat", "dead_agents": "keep", **FAST})
    algo = config.build_algo()
    try:
        check_iteration(algo.train())
    finally:
        algo.stop()
