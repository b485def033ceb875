"""TorchRL's PettingZooWrapper over `uav_swarm_v0.parallel_env`, as researchers use it.

    env = PettingZooWrapper(env=uav_swarm_v0.parallel_env(...), use_mask=True, done_on_any=False)

One group, "red" (TorchRL's default grouping of "red_0".."red_{n-1}"); keys ("red", "observation",
"observation") (the dict format's inner Box), ("red", "action_mask") and ("red", "mask"). Each
rollout records what our env returned at every step and checks TorchRL passed it on: rewards,
per-agent terminated/truncated, action masks, and "mask" = the agents still in `env.agents`.
Configs where UAVs die within a few steps (start lines 1400 m apart) and episodes of 40 steps.
"""

from __future__ import annotations

import importlib.util
import warnings

import numpy as np
import pytest
import torch

from pipeline.env import uav_swarm_v0
from pipeline.env.config import NOOP, NUM_ACTIONS

# TorchRL (the `clients` extra) is imported where a test uses it, not at collection: ~3 s that
# every pytest worker would pay whether it runs this file or not. It warns that it is tested
# with PettingZoo 1.24.3 only.
pytestmark = [
    pytest.mark.skipif(importlib.util.find_spec("torchrl") is None, reason="torchrl is not installed"),
    pytest.mark.filterwarnings("ignore:PettingZoo in TorchRL is tested"),
    pytest.mark.filterwarnings("ignore::DeprecationWarning"),
    pytest.mark.filterwarnings("ignore:The env passed to Collector is missing transforms"),
]


@pytest.fixture(autouse=True, scope="module")
def one_torch_thread():
    """Tiny tensors: with two intra-op threads on a busy 2-core box the collector test takes
    ~15 s of CPU instead of ~2 s."""
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(threads)


FAST = {"x_min": -700.0, "x_max": 700.0, "max_cycles": 40}  # deaths in the first steps, short episodes
NOOP_ONLY = np.eye(NUM_ACTIONS, dtype=bool)[NOOP]


def make(n=3, dead_agents="remove", obs_format="dict", done_on_any=False, use_mask=True, **kw):
    """(TorchRL env, our env, log): `log` gets (actions, step output) of every `step`, and
    None for every `reset`, in call order."""
    pz = uav_swarm_v0.parallel_env(n_per_team=n, dead_agents=dead_agents, obs_format=obs_format, **FAST)
    log = []
    step, reset = pz.step, pz.reset

    def logged_step(actions):
        out = step(actions)
        log.append((dict(actions), out))
        return out

    def logged_reset(*args, **kwargs):
        log.append(None)
        return reset(*args, **kwargs)

    pz.step, pz.reset = logged_step, logged_reset
    from torchrl.envs.libs.pettingzoo import PettingZooWrapper

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        env = PettingZooWrapper(env=pz, use_mask=use_mask, done_on_any=done_on_any, seed=0, **kw)
    return env, pz, log


def masked_random(pz, checks):
    """A random policy sampled within TorchRL's action mask; before acting it checks TorchRL's
    "action_mask" against ours for every agent still listed, and "mask" against `pz.agents`."""
    gen = torch.Generator().manual_seed(0)

    def policy(td):
        am, mask = td["red", "action_mask"], td["red", "mask"]
        for i, agent in enumerate(pz.possible_agents):
            listed = agent in pz.agents
            assert bool(mask[i]) == listed, agent
            if listed:
                assert np.array_equal(am[i].numpy(), pz.action_mask(agent).astype(bool)), agent
        checks.append(len(pz.agents))
        td["red", "action"] = torch.multinomial(am.float(), 1, generator=gen).squeeze(-1)
        return td

    return policy


def steps_of(log):
    """The logged steps, each with the index of its episode (resets counted)."""
    out, episode = [], -1
    for entry in log:
        if entry is None:
            episode += 1
        else:
            out.append((episode, *entry))
    return out


def check_against_ours(env, r, pz, log):
    """TorchRL's rollout `r` carries, step by step, exactly what our env returned.
    -> (episodes that ended, deaths within an episode)."""
    agents = pz.possible_agents
    steps = steps_of(log)
    assert len(steps) == r.shape[0]
    nxt = r["next"]
    done, ep_term, ep_trunc = (nxt[k].squeeze(-1).numpy() for k in ("done", "terminated", "truncated"))
    reward, a_term, a_trunc, a_done = (
        nxt["red", k].squeeze(-1).numpy() for k in ("reward", "terminated", "truncated", "done")
    )
    mask, next_mask = r["red", "mask"].numpy(), nxt["red", "mask"].numpy()
    agg = any if env.done_on_any else all  # TorchRL's episode flags; agents gone count as done
    ended = deaths = 0
    for t, (_, actions, (_, rew, term, trunc, infos)) in enumerate(steps):
        assert set(actions) == set(agents)  # TorchRL sends an action for every agent
        done_here = all(term[a] or trunc[a] for a in term)
        assert done[t] == done_here
        if done_here:
            ended += 1
            # at the time limit every listed agent is truncated, so TorchRL's episode is too
            assert ep_trunc[t] == any(trunc.values())
            assert ep_term[t] == agg(term.values())
        for i, agent in enumerate(agents):
            if agent in rew:  # listed before this step: ours, passed on
                assert reward[t, i] == pytest.approx(rew[agent])
                assert (a_term[t, i], a_trunc[t, i]) == (term[agent], trunc[agent])
                deaths += "death" in infos[agent] and not done_here
            else:  # left earlier: masked, done, reward 0
                assert not mask[t, i] and not next_mask[t, i]
                assert reward[t, i] == 0.0 and a_done[t, i]
    assert np.isfinite(reward).all()
    # a reward is never hidden behind "mask": the agent acting when it was earned is unmasked
    assert not ((reward != 0) & ~mask).any()
    return ended, deaths


@pytest.mark.parametrize("dead_agents", ["remove", "keep"])
def test_specs(dead_agents):
    env, pz, _ = make(3, dead_agents, return_state=True)
    assert env.group_map == {"red": pz.possible_agents}
    spec = env.observation_spec
    obs_dim = pz.observation_space("red_0")["observation"].shape[0]
    assert spec["red", "observation", "observation"].shape == (3, obs_dim)
    assert spec["red", "action_mask"].shape == (3, NUM_ACTIONS)
    assert spec["red", "mask"].shape == (3,)
    assert spec["state"].shape == pz.state_space.shape
    assert env.full_action_spec["red", "action"].shape == (3,)
    from torchrl.envs.utils import check_env_specs

    check_env_specs(env)


@pytest.mark.parametrize("n", [3, 10])
@pytest.mark.parametrize("dead_agents", ["remove", "keep"])
def test_rollout_across_deaths_and_resets(n, dead_agents):
    env, pz, log = make(n, dead_agents)
    checks = []
    r = env.rollout(400, masked_random(pz, checks), break_when_any_done=False)
    assert r.shape == (400,) and len(checks) == 400
    ended, deaths = check_against_ours(env, r, pz, log)
    assert ended >= 400 // 40 and log.count(None) >= ended + 1  # every end was followed by a reset
    assert deaths > 0
    assert env.observation_spec["red", "observation"].is_in(r["next", "red", "observation"])
    alive_in_tr = r["red", "mask"].sum(-1)
    if dead_agents == "remove":
        # the dead leave TorchRL's "mask"; their TorchRL action mask is all-ones (its filler)
        assert (alive_in_tr < n).any()
        assert r["red", "action_mask"][~r["red", "mask"]].all()
    else:
        # "keep": "mask" stays whole; the dead show as a no-op-only mask and a zero observation
        assert (alive_in_tr == n).all()
        dead = (r["red", "action_mask"] == torch.as_tensor(NOOP_ONLY)).all(-1)
        assert dead.any()
        assert (r["red", "observation", "observation"][dead] == 0).all()
        assert (r["red", "action"][dead] == NOOP).all()


@pytest.mark.parametrize("dead_agents", ["remove", "keep"])
def test_done_on_any_default(dead_agents):
    """TorchRL's default for parallel envs, done_on_any=True: "remove" ends TorchRL's episode
    at the first death (reset mid-episode); "keep" is unaffected (nobody is done early)."""
    env, pz, log = make(3, dead_agents, done_on_any=None)
    assert env.done_on_any
    r = env.rollout(120, masked_random(pz, []), break_when_any_done=False)
    steps = steps_of(log)
    first_death_ends = 0
    for t, (_, _, (_, _, term, trunc, infos)) in enumerate(steps):
        ours_ended = all(term[a] or trunc[a] for a in term)
        death = any("death" in i for i in infos.values())
        assert bool(r["next", "done"][t]) == (ours_ended or (death and dead_agents == "remove"))
        first_death_ends += death and not ours_ended
    assert first_death_ends > 0
    if dead_agents == "remove":
        assert (~r["next", "red", "mask"]).any()
        assert r["red", "mask"].all()  # no TorchRL episode ever has a dead agent
    else:
        check_against_ours(env, r, pz, log)


def test_keep_without_agent_mask():
    """ "keep" needs no "mask" at all (use_mask=False, as BenchMARL's wrappers use it); with
    "remove" TorchRL refuses the first death without use_mask."""
    env, _, _ = make(3, "keep", use_mask=False, done_on_any=False)
    r = env.rollout(100, break_when_any_done=False)
    assert int(r["next", "done"].sum()) >= 2
    act, am = r["red", "action"], r["red", "action_mask"]
    assert am.gather(-1, act.unsqueeze(-1)).all()  # env.rand_action samples within the mask
    env, _, _ = make(3, "remove", use_mask=False, done_on_any=False)
    with pytest.raises(ValueError, match="use_mask=True"):
        env.rollout(100, break_when_any_done=False)


@pytest.mark.parametrize(
    "obs_format, key", [("flat", ("red", "observation")), ("rllib", ("red", "observation", "observations"))]
)
def test_other_obs_formats(obs_format, key):
    """ "flat" gives a plain observation, the mask TorchRL takes from infos; "rllib" nests it
    under "observations"; the action mask is TorchRL's "action_mask" either way."""
    env, pz, log = make(3, "remove", obs_format=obs_format)
    space = pz.observation_space("red_0")
    box = space if obs_format == "flat" else space["observations"]
    assert env.observation_spec[key].shape == (3, *box.shape)
    r = env.rollout(120, masked_random(pz, []), break_when_any_done=False)
    check_against_ours(env, r, pz, log)
    assert ("red", "info") not in r.keys(True)  # no info entries besides the mask


def test_collector_multiagent_mlp():
    """A SyncDataCollector with a shared MultiAgentMLP and a masked categorical actor."""
    from tensordict.nn import TensorDictModule
    from torchrl.modules import MaskedCategorical, MultiAgentMLP, ProbabilisticActor

    try:
        from torchrl.collectors import SyncDataCollector
    except ImportError:  # torchrl 0.15 names it Collector
        from torchrl.collectors import Collector as SyncDataCollector

    torch.manual_seed(0)
    env, pz, _ = make(3, "remove", return_state=True)
    obs_key = ("red", "observation", "observation")
    net = MultiAgentMLP(
        n_agent_inputs=env.observation_spec[obs_key].shape[-1],
        n_agent_outputs=NUM_ACTIONS,
        n_agents=3,
        centralised=False,
        share_params=True,
        depth=1,
        num_cells=32,
    )
    policy = ProbabilisticActor(
        TensorDictModule(net, in_keys=[obs_key], out_keys=[("red", "logits")]),
        in_keys={"logits": ("red", "logits"), "mask": ("red", "action_mask")},
        out_keys=[("red", "action")],
        distribution_class=MaskedCategorical,
        spec=env.full_action_spec["red", "action"],
        return_log_prob=True,
        log_prob_key=("red", "log_prob"),
    )
    collector = SyncDataCollector(env, policy, frames_per_batch=100, total_frames=300)
    batches = list(collector)
    collector.shutdown()
    assert [b.batch_size for b in batches] == [torch.Size([100])] * 3
    data = torch.cat(batches)
    assert data["red", "action_mask"].gather(-1, data["red", "action"].unsqueeze(-1)).all()
    assert torch.isfinite(data["red", "log_prob"]).all()
    assert data["next", "done"].sum() >= 300 // 40 and (~data["next", "red", "mask"]).any()
    assert data["state"].shape == (300, *pz.state_space.shape)
