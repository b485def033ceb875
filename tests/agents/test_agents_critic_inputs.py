"""What the critics see: the joint action (MADDPG), own action only (i-DDPG), death masking."""

import dataclasses

import pytest
import torch
import torch.nn.functional as F

from pipeline.agents import LEARNERS, ON_POLICY, make_learner
from pipeline.agents.base import DDPGConfig
from pipeline.env import SwarmConfig

DDPG_FAMILY = sorted(a for a in LEARNERS if a not in ON_POLICY)
"""The learners with a critic over actions (the PPO family has its own tests, test_agents_ppo.py)."""

CFG = SwarmConfig(n_per_team=3)
A = 6


def critic_parts(learner, b, joint=None):
    """The (death-masked) critic input parts for the replayed joint action."""
    joint = F.one_hot(b.action, learner.n_actions).float() if joint is None else joint
    return learner._critic_x(b.obs, b.state, joint, learner._live(b.alive))


def test_maddpg_critic_input_holds_every_agents_action(random_batch):
    learner = make_learner("maddpg", DDPGConfig(), CFG, seed=0)
    b = random_batch(learner, size=16)
    state, joint = critic_parts(learner, b)
    assert learner.critic_part_dims() == [learner.state_dim, 3 * A]
    assert torch.equal(state, b.state)
    expected = F.one_hot(b.action, A).float().reshape(16, 1, 3 * A)
    assert torch.equal(joint.expand(16, 3, 3 * A), expected.expand(16, 3, 3 * A))


def test_maddpg_q_depends_on_the_other_agents_actions_and_iddpg_does_not(random_batch):
    for algo, depends in (("maddpg", True), ("iddpg", False)):
        learner = make_learner(algo, DDPGConfig(), CFG, seed=0)
        b = random_batch(learner, size=32)
        other = b.action.clone()
        other[:, 1] = (other[:, 1] + 1) % A  # change agent 1's action only
        q = learner.critic(critic_parts(learner, b))
        q2 = learner.critic(critic_parts(learner, dataclasses.replace(b, action=other)))
        assert not torch.equal(q[:, 1], q2[:, 1])  # every critic sees its own action
        for i in (0, 2):
            assert torch.equal(q[:, i], q2[:, i]) != depends


def test_actor_loss_joint_action_has_own_sample_and_replayed_others(random_batch, monkeypatch):
    learner = make_learner("maddpg", DDPGConfig(), CFG, seed=0)
    b = random_batch(learner, size=8)
    seen = {}
    original = learner.critic_input

    def spy(obs, state, joint):
        seen["joint"] = joint
        return original(obs, state, joint)

    monkeypatch.setattr(learner, "critic_input", spy)
    learner.actor_loss(b)
    joint = seen["joint"]  # [B, n, n, A]
    replay = F.one_hot(b.action, A).float()
    for i in range(3):
        for j in range(3):
            if i != j:
                assert torch.equal(joint[:, i, j], replay[:, j])
        own = joint[:, i, i]
        assert torch.all(own.sum(-1) == 1) and own.requires_grad
        assert torch.all(b.action_mask[:, i][own.bool()])  # the sample respects the mask


@pytest.mark.parametrize("algo", DDPG_FAMILY)
def test_death_mask_zeroes_a_dead_agents_critic_input(algo, random_batch):
    alive = torch.tensor([True, False, True])
    for death_mask in (True, False):
        learner = make_learner(algo, DDPGConfig(death_mask=death_mask), CFG, seed=0)
        b = random_batch(learner, size=8, alive=alive)
        x, act = critic_parts(learner, b)
        act = act.expand(8, 3, act.shape[-1])
        if learner.uses_state:  # joint action (MADDPG, h-MADDPG)
            a = learner.n_actions
            slots = act.reshape(8, 3, 3, a)
            assert torch.all(slots[:, :, 1] == 0) == death_mask  # its slot in every row
            assert torch.equal(slots[:, :, 0], F.one_hot(b.action[:, None, 0], a).float().expand(8, 3, a))
        else:
            assert torch.all(act[:, 1] == 0) == death_mask
        assert torch.all(x[:, 1] == 0) == death_mask  # its obs / state
        assert torch.all(x[:, [0, 2]] != 0)


@pytest.mark.parametrize("algo", DDPG_FAMILY)
def test_death_mask_removes_a_dead_agents_actor_loss(algo, random_batch):
    alive = torch.tensor([True, False, True])
    for death_mask in (True, False):
        learner = make_learner(algo, DDPGConfig(death_mask=death_mask), CFG, seed=0)
        b = random_batch(learner, size=8, alive=alive)
        obs = b.obs.clone().requires_grad_(True)
        loss, reg = learner.actor_loss(dataclasses.replace(b, obs=obs))
        (loss + reg).backward()
        assert torch.all(obs.grad[:, 1] == 0) == death_mask
        assert obs.grad[:, 0].abs().sum() > 0 and obs.grad[:, 2].abs().sum() > 0
        assert all(p.grad is None for p in learner.critic.parameters())  # actor loss leaves the critic alone


@pytest.mark.parametrize("algo", DDPG_FAMILY)
def test_update_runs_and_moves_targets_softly(algo, random_batch):
    learner = make_learner(algo, DDPGConfig(), CFG, seed=0)
    before = [p.clone() for p in learner.critic_target.parameters()]
    metrics = learner.update(random_batch(learner, size=16))
    assert set(metrics) == {"loss/critic", "loss/actor", "q/mean"}
    for p0, pt, p in zip(before, learner.critic_target.parameters(), learner.critic.parameters()):
        assert torch.allclose(pt, 0.99 * p0 + 0.01 * p, atol=1e-6)


def test_concat_state_mode_feeds_the_concatenated_observations():
    cfg = SwarmConfig(n_per_team=3, state_mode="concat")
    learner = make_learner("maddpg", DDPGConfig(), cfg, seed=0)
    assert learner.state_dim == 3 * learner.obs_dim
    assert learner.critic_part_dims() == [3 * learner.obs_dim, 3 * A]
