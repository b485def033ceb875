"""h-MADDPG: the decision clock, eq. 7's target, macro masking, the run, its recording, resume."""

import argparse
import dataclasses

import numpy as np
import pytest
import torch
from run_helpers import Stop, assert_same_learner, weights

from pipeline.agents import make_learner
from pipeline.agents.base import DDPGConfig
from pipeline.agents.buffer import Batch
from pipeline.agents.hmaddpg import HIGH_LEVEL_LEARNER, HierarchyConfig
from pipeline.cli import train as cli
from pipeline.core import checkpoint as ckpt
from pipeline.env import RedView, SwarmBatch, SwarmConfig, obs_dim
from pipeline.env.dynamics import episode_over
from pipeline.hierarchy import MACRO_NAMES, NUM_MACROS
from pipeline.hierarchy.skills import SkillNet, save_skills
from pipeline.record import read
from pipeline.record.episode import label_path
from pipeline.training.collectors import low_level_of
from pipeline.training.config import TrainConfig
from pipeline.training.evaluate import evaluate_references
from pipeline.training.train import make_run, train

ENV = SwarmConfig(n_per_team=2, max_steps=40, x_min=-700.0, x_max=700.0)


@pytest.fixture
def tiny_hrun(tiny_run):
    def make(**changes):
        hierarchy = changes.pop("hierarchy", {})
        return tiny_run(algo="hmaddpg", hierarchy=HierarchyConfig(**{"interval": 3, **hierarchy}), **changes)

    return make


def test_high_level_decides_every_interval_and_stores_the_summed_reward(tmp_path, tiny_hrun, monkeypatch):
    run = make_run(tiny_hrun(hierarchy={"interval": 3}), tmp_path)  # T = 40 ends mid-interval
    decisions, rewards, stepped = [], [], []
    act = run.learner.act
    monkeypatch.setattr(
        run.learner,
        "act",
        lambda v, explore, memory=None: decisions.append(run.collector.sim.state.t.copy()) or act(v, explore, memory),
    )
    step = SwarmBatch.step

    def spy(self, actions, observe=True):
        active = ~episode_over(self.cfg, self.state)
        out = step(self, actions, observe)
        rewards.append(out.reward.copy())
        stepped.append(active)
        return out

    monkeypatch.setattr(SwarmBatch, "step", spy)
    for k in range(16):
        before = run.env_steps
        rewards.clear(), stepped.clear()
        run.collect_and_learn()
        assert len(decisions) == k + 1 and len(rewards) == 3  # one decision, three primitive steps
        row = run.buffer.arrays
        assert np.allclose(row["reward"][k], np.sum(rewards, axis=0), atol=1e-6)
        assert np.array_equal(row["steps"][k], np.sum(stepped, axis=0))
        assert run.env_steps - before == int(np.sum(stepped))
    assert np.all(np.array(decisions) % 3 == 0)  # decisions at t = 0, 3, 6, ...
    assert {1, 3} <= set(np.unique(run.buffer.arrays["steps"][:16]))  # an episode ended after 1 of 3


def hand_batch(gamma_steps, d):
    """Two transitions of two agents with known rewards; the second ends the episode."""
    n = 2
    mask = torch.ones(2, n, NUM_MACROS, dtype=torch.bool)
    alive = torch.ones(2, n, dtype=torch.bool)
    z = torch.zeros(2, n, d)
    return Batch(
        obs=z,
        state=z,
        action=torch.zeros(2, n, dtype=torch.long),
        action_mask=mask,
        alive=alive,
        reward=torch.tensor([[1.0, -1.0], [3.0, 4.0]]),
        done=torch.tensor([0.0, 1.0]),
        next_obs=z,
        next_state=z,
        next_action_mask=mask,
        next_alive=alive,
        steps=torch.tensor(gamma_steps),
    )


@pytest.mark.parametrize("smdp", [False, True])
def test_eq7_target_on_a_hand_made_batch(smdp):
    env = SwarmConfig(n_per_team=2)
    learner = make_learner("hmaddpg", DDPGConfig(gamma=0.9), env, seed=0, smdp_discount=smdp)
    assert learner.n_actions == NUM_MACROS and learner.actor.net.rest[-1].out_features == NUM_MACROS
    with torch.no_grad():  # Q'(s', omega') = 2 for every input
        last = learner.critic_target.net.rest[-1]
        last.weight.zero_()
        last.bias.fill_(2.0)
    y = learner.target(hand_batch([3, 2], obs_dim(env)))
    g = 0.9**3 if smdp else 0.9  # eq. 7: gamma; SMDP: gamma ** steps taken
    expected = torch.tensor([[1.0 + 2 * g, -1.0 + 2 * g], [3.0, 4.0]])
    assert torch.allclose(y, expected, atol=1e-6)


def test_an_unavailable_macro_is_never_chosen():
    env = SwarmConfig(n_per_team=3)
    learner = make_learner("hmaddpg", DDPGConfig(), env, seed=1)
    g = np.random.default_rng(0)
    e = 500
    mask = (g.random((e, 3, NUM_MACROS)) < 0.4).astype(np.int8)
    mask[..., 0] = 1  # Cruise is always available
    with torch.no_grad():  # the actor prefers masked macros
        learner.actor.net.rest[-1].bias.copy_(torch.tensor([-5.0, 5, 5, 5, 5]))
    view = RedView(
        obs=g.normal(size=(e, 3, 78)).astype(np.float32), state=None, action_mask=mask, alive=np.ones((e, 3), bool)
    )
    for explore in (True, False, True):
        macros = learner.act(view, explore)
        assert np.all(np.take_along_axis(mask, macros[..., None], 2) == 1)
    assert np.any(macros != 0)


def parse(argv):
    p = argparse.ArgumentParser()
    cli.add_arguments(p)
    return p.parse_args(argv)


def test_hmaddpg_run_from_the_cli_writes_the_table_and_labels_macros(tmp_path):
    net = SkillNet(hidden=(16,), seed=0)
    skills = save_skills(net, {}, tmp_path / "skills.pt")
    out = tmp_path / "run"
    argv = [
        "--algo",
        "hmaddpg",
        "--scale",
        "3",
        "--seed",
        "2",
        "--steps",
        "2000",
        "--num-envs",
        "8",
        "--eval-every",
        "1000",
        "--eval-episodes",
        "6",
        "--ckpt-every",
        "100000",
        "--skills",
        str(skills),
        "--interval",
        "5",
        "--no-progress",
        "--set",
        "learning_starts=300",
        "--set",
        "update_every=20",
        "--set",
        "batch_size=16",
        "--set",
        "buffer_size=2000",
        "--out",
        str(out),
    ]
    assert cli.run(parse(argv)) == 0
    final = ckpt.load(out / "final.pt")
    assert final["config"]["hierarchy"]["skills"] == str(skills) and final["config"]["algo"] == "hmaddpg"
    assert final["config"]["learner"]["logit_reg"] == HIGH_LEVEL_LEARNER["logit_reg"]  # the high level's own
    table = final["table"]
    assert [r["env_steps"] for r in table][0] == 0 and table[-1]["env_steps"] >= 2000 and table[-1]["updates"] > 50
    for col in (
        "win_rate",
        "draw_rate",
        "loss_rate",
        "mean_return",
        "kills",
        "losses",
        "updates",
        "loss/critic",
        "macro/chase",
    ):
        assert col in table[-1]
    labels = read.column(out / "eval_episode.rrd", label_path(0), "TextLog:text")
    assert labels and all(text[0] in MACRO_NAMES for _, text in labels)
    assert labels[0][0] == 0


def test_interrupted_hmaddpg_run_resumes_to_the_same_weights(tmp_path, tiny_hrun):
    skills = save_skills(SkillNet(hidden=(16,), seed=3), {}, tmp_path / "skills.pt")
    cfg = tiny_hrun(
        steps=2400,
        ckpt_every=600,
        hierarchy={"skills": str(skills), "smdp_discount": True},
        learner={"buffer_size": 400},
    )  # the ring wraps
    full = train(cfg, tmp_path / "full", progress=False)

    def crash(env_steps):
        if env_steps >= 1200:
            raise Stop

    with pytest.raises(Stop):
        train(cfg, tmp_path / "cut", progress=False, on_checkpoint=crash)
    resumed = train(cfg, tmp_path / "cut", progress=False)
    assert_same_learner(weights(tmp_path / "full"), weights(tmp_path / "cut"))
    cols = ["env_steps", "win_rate", "mean_return", "loss/critic", "updates"]
    assert resumed[cols].equals(full[cols])


def test_a_moved_run_resumes_and_other_skills_are_refused(tmp_path, tiny_hrun):
    """The checkpoint matches the skills file by its SHA-256, not its path: a results folder
    moved mid-run (skills and run together) resumes to the same weights; a run pointed at
    different skills is refused."""

    def config(skills):
        return tiny_hrun(steps=1800, ckpt_every=600, hierarchy={"skills": str(skills)})

    old = save_skills(SkillNet(hidden=(16,), seed=3), {}, tmp_path / "old" / "skills.pt")
    full = tmp_path / "full"
    train(config(old), full, progress=False)

    def crash(env_steps):
        if env_steps >= 1200:
            raise Stop

    with pytest.raises(Stop):
        train(config(old), tmp_path / "old" / "run", progress=False, on_checkpoint=crash)
    (tmp_path / "old").rename(tmp_path / "moved")
    moved = tmp_path / "moved"
    train(config(moved / "skills.pt"), moved / "run", progress=False)
    assert_same_learner(weights(full), weights(moved / "run"))
    assert train(config(moved / "skills.pt"), moved / "run", progress=False)["env_steps"].iloc[-1] >= 1800

    other = save_skills(SkillNet(hidden=(16,), seed=4), {}, tmp_path / "other" / "skills.pt")
    with pytest.raises(Stop):
        train(config(old.parent.parent / "moved" / "skills.pt"), tmp_path / "cut", progress=False, on_checkpoint=crash)
    with pytest.raises(ValueError, match="different configuration"):
        train(config(other), tmp_path / "cut", progress=False)
    with pytest.raises(ValueError, match="different configuration"):
        train(config(other), full, progress=False)  # a finished run, too


def test_config_round_trip_and_primitive_configs_unchanged(tiny_hrun, tiny_run):
    cfg = tiny_hrun(hierarchy={"reward": "team", "fire_interrupt": False})
    assert TrainConfig.from_dict(cfg.to_dict()) == cfg
    assert "hierarchy" not in tiny_run().to_dict()
    with pytest.raises(ValueError, match="hierarchy"):
        dataclasses.replace(tiny_run(), hierarchy=HierarchyConfig())


def test_references_on_the_evaluation_episodes(tmp_path):
    skills = save_skills(SkillNet(hidden=(8,), seed=0), {}, tmp_path / "skills.pt")
    df = evaluate_references(ENV, skills, episodes=6)
    assert list(zip(df.policy, df.low_level)) == [
        ("expert", "scripted"),
        ("expert", "pretrained"),
        ("random", "scripted"),
        ("random", "pretrained"),
    ]
    assert np.allclose(df[["win_rate", "draw_rate", "loss_rate"]].sum(axis=1), 1.0)
    again = evaluate_references(ENV, None, episodes=6, policies=("expert",))
    assert again.win_rate.iloc[0] == df.win_rate.iloc[0]  # the same fixed episodes


def test_obstacle_guard_is_left_out_of_the_config_dict_when_off(tiny_hrun, tmp_path):
    # runs made before the switch existed keep their cache keys and checkpoints
    assert "obstacle_guard" not in tiny_hrun().to_dict()["hierarchy"]
    on = tiny_hrun(hierarchy={"obstacle_guard": True})
    assert on.to_dict()["hierarchy"]["obstacle_guard"] is True
    assert TrainConfig.from_dict(on.to_dict()) == on
    assert TrainConfig.from_dict(tiny_hrun().to_dict()) == tiny_hrun()
    with pytest.raises(ValueError, match="obstacle_guard must be a bool"):
        HierarchyConfig(obstacle_guard="yes")
    assert low_level_of(None, obstacle_guard=True).__name__ == "scripted_low_level+obstacle_guard"
    assert make_run(on, tmp_path).collector.low_level.__name__ == "scripted_low_level+obstacle_guard"
