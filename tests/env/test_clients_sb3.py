"""SB3 and sb3-contrib's MaskablePPO over SuperSuit's vector env of uav_swarm_v0 (3v3, short
episodes, a few thousand steps: seconds each)."""

import warnings

import numpy as np
import pytest

torch = pytest.importorskip("torch")
ss = pytest.importorskip("supersuit")
sb3 = pytest.importorskip("stable_baselines3")
sb3_contrib = pytest.importorskip("sb3_contrib")

from sb3_contrib import MaskablePPO
from sb3_contrib.common.maskable.utils import get_action_masks
from stable_baselines3 import PPO
from stable_baselines3.common.vec_env import VecMonitor

from pipeline.env import SwarmConfig, obs_dim, uav_swarm_v0
from pipeline.env.config import NOOP, NUM_ACTIONS
from pipeline.env.sb3 import MaskedVecEnv, make_vec_env

N = 3  # UAVs per team
ARENAS = 2
KW = {"n_per_team": N, "max_cycles": 60}
PPO_KW = {"n_steps": 128, "batch_size": 256, "n_epochs": 2, "verbose": 0}  # 768 samples a rollout
NOOP_ONLY = np.eye(NUM_ACTIONS, dtype=bool)[NOOP]


@pytest.fixture(autouse=True)
def one_thread(tmp_path, monkeypatch):
    """Two shared cores: keep torch off the second one, and SuperSuit's warnings quiet; SB3's
    logger makes a folder per learn() (SB3-<time> in /tmp unless SB3_LOGDIR), here the test's."""
    monkeypatch.setenv("SB3_LOGDIR", str(tmp_path / "sb3"))
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        yield
    torch.set_num_threads(threads)


def supersuit_chain(num_vec_envs=ARENAS, **kw):
    """The docs/clients.md recipe, as a user writes it: no flattening, no observation_lambda."""
    env = uav_swarm_v0.parallel_env(obs_format="flat", dead_agents="keep", **KW, **kw)
    venv = ss.pettingzoo_env_to_vec_env_v1(env)
    return ss.concat_vec_envs_v1(venv, num_vec_envs, num_cpus=0, base_class="stable_baselines3")


def params(model):
    return torch.cat([p.detach().flatten().clone() for p in model.policy.parameters()])


def true_masks(venv: MaskedVecEnv) -> np.ndarray:
    """Every row's mask as the envs themselves say (arena-major, agent order)."""
    return np.stack(
        [sub.par_env.action_mask(a) for sub in venv._vector.vec_envs for a in sub.par_env.possible_agents]
    ).astype(bool)


# ---- SB3 PPO, one policy for the whole red team ---------------------------------------------


def test_supersuit_vec_env_ppo_parameter_sharing_learns_and_predicts():
    venv = supersuit_chain()
    assert venv.num_envs == ARENAS * N  # one row per red UAV
    assert venv.observation_space.shape == (obs_dim(SwarmConfig(n_per_team=N)),)
    model = PPO("MlpPolicy", venv, **PPO_KW)  # unseeded: SuperSuit's SB3 wrapper
    before = params(model)
    model.learn(total_timesteps=2048)
    assert model.num_timesteps >= 2048
    assert not torch.equal(before, params(model))  # the shared policy was updated

    obs = venv.reset()
    actions, _ = model.predict(obs, deterministic=True)
    assert actions.shape == (ARENAS * N,) and set(actions.tolist()) <= set(range(NUM_ACTIONS))
    one, _ = model.predict(obs[0], deterministic=True)  # a single UAV's observation
    assert one.shape == () and 0 <= int(one) < NUM_ACTIONS
    _, rewards, dones, infos = venv.step(actions)
    assert rewards.shape == dones.shape == (ARENAS * N,) and len(infos) == ARENAS * N


def test_seeded_ppo_learns_and_is_reproducible():
    """PPO(seed=) and reset(seed=) go through MaskedVecEnv (SuperSuit's own wrapper raises
    AttributeError on both); same seed, same trained policy."""

    def train():
        venv = MaskedVecEnv(supersuit_chain())
        model = PPO("MlpPolicy", venv, seed=7, **PPO_KW)
        model.learn(total_timesteps=1536)
        return venv, model

    venv, model = train()
    assert model.num_timesteps >= 1536
    obs = venv.reset(seed=11)
    assert obs.shape == (ARENAS * N, venv.observation_space.shape[0])
    model.predict(obs)
    _, again = train()
    assert torch.equal(params(model), params(again))


def test_time_limit_is_truncation_with_terminal_observation():
    venv = make_vec_env(num_vec_envs=ARENAS, seed=0, n_per_team=N, max_cycles=5)
    venv.reset()
    for t in range(5):
        obs, _rewards, dones, infos = venv.step(np.zeros(venv.num_envs, np.int64))
        assert dones.all() == (t == 4) and dones.any() == (t == 4)  # the team ends together
    for info in infos:  # alive at the time limit: truncated; destroyed (zero observation): not
        assert "terminal_observation" in info
        assert info["TimeLimit.truncated"] == bool(info["terminal_observation"].any())
    assert any(info["TimeLimit.truncated"] for info in infos)
    # what comes back is the next episode's observation and mask: arena k's stream 0 + k, episode 1
    for k in range(ARENAS):
        par = uav_swarm_v0.parallel_env(obs_format="flat", dead_agents="keep", n_per_team=N, max_cycles=5)
        par.reset(seed=k)
        while par.agents:
            par.step({a: NOOP for a in par.agents})
        nxt, nxt_infos = par.reset()
        rows = slice(k * N, (k + 1) * N)
        np.testing.assert_array_equal(obs[rows], np.stack([nxt[a] for a in par.possible_agents]))
        np.testing.assert_array_equal(
            venv.action_masks()[rows], np.stack([nxt_infos[a]["action_mask"] for a in par.possible_agents])
        )


# ---- MaskablePPO -------------------------------------------------------------------------


def test_maskable_ppo_learns_and_never_picks_a_masked_action():
    venv = VecMonitor(make_vec_env(num_vec_envs=ARENAS, seed=3, **KW))  # masks pass through
    model = MaskablePPO("MlpPolicy", venv, seed=3, **PPO_KW)
    before = params(model)
    model.learn(total_timesteps=2048)
    assert model.num_timesteps >= 2048 and not torch.equal(before, params(model))
    buf = model.rollout_buffer  # the last rollout, as trained on
    masks, actions = buf.action_masks.reshape(-1, NUM_ACTIONS), buf.actions.reshape(-1).astype(np.int64)
    assert len(actions) == PPO_KW["n_steps"] * ARENAS * N
    assert masks[np.arange(len(actions)), actions].all() and (masks.sum(1) < NUM_ACTIONS).any()

    inner = venv.venv
    obs = venv.reset()
    dead_rows = ends = 0
    for _ in range(150):  # 2.5 episodes per arena
        masks = get_action_masks(venv)  # sb3-contrib's own lookup
        np.testing.assert_array_equal(masks, true_masks(inner))  # at reset and after autoreset too
        actions, _ = model.predict(obs, action_masks=masks, deterministic=False)
        assert masks[np.arange(len(actions)), actions].all()
        dead = (obs == 0).all(axis=1)
        assert (masks[dead] == NOOP_ONLY).all() and (actions[dead] == NOOP).all()
        dead_rows += int(dead.sum())
        obs, _, dones, _ = venv.step(actions)
        ends += int(dones.sum())
    assert dead_rows > 0 and ends > 0  # both cases were exercised


def test_dict_observations_give_their_masks_too():
    venv = make_vec_env(num_vec_envs=1, seed=0, obs_format="dict", **KW)
    obs = venv.reset()
    np.testing.assert_array_equal(venv.action_masks(), obs["action_mask"].astype(bool))
    assert venv.env_method("action_masks", indices=[1])[0].shape == (NUM_ACTIONS,)


def test_make_vec_env_needs_a_fixed_team():
    with pytest.raises(ValueError, match="dead_agents"):
        make_vec_env(dead_agents="remove")


# ---- determinism ---------------------------------------------------------------------------


def test_same_seed_same_first_observations():
    first = make_vec_env(num_vec_envs=ARENAS, seed=5, **KW).reset()
    np.testing.assert_array_equal(first, make_vec_env(num_vec_envs=ARENAS, seed=5, **KW).reset())
    assert not np.array_equal(first[:N], first[N:])  # the arenas play different streams
    assert not np.array_equal(first, make_vec_env(num_vec_envs=ARENAS, seed=6, **KW).reset())

    venv = make_vec_env(num_vec_envs=ARENAS, seed=0, **KW)  # seed() (SB3's set_random_seed)
    venv.reset()
    venv.seed(5)
    np.testing.assert_array_equal(venv.reset(), first)
    np.testing.assert_array_equal(venv.reset(seed=5), first)
    # arena k is the env's own stream seed + k
    par = uav_swarm_v0.parallel_env(obs_format="flat", dead_agents="keep", **KW)
    own, _ = par.reset(seed=5 + 1)
    np.testing.assert_array_equal(first[N:], np.stack([own[a] for a in par.possible_agents]))
