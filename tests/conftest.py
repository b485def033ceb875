"""Shared fixtures: tiny scenarios, tiny run configs and synthetic batches (learner and training tests).

tiny_run(**changes) -> TrainConfig   a 2v2 run of a few thousand env steps (seconds)
random_batch(learner, size=8, seed=0, alive=None) -> Batch   random inputs of the right shapes

The slowest files run first (`SLOWEST_FIRST`), so that `make test`'s workers (`--dist loadfile`:
a file per worker, handed out in collection order) end together instead of one worker starting
the smoke reproduce when the other is nearly done.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

import pytest
import torch

from pipeline.agents.base import DDPGConfig
from pipeline.agents.buffer import Batch
from pipeline.env import SwarmConfig
from pipeline.training.config import TrainConfig

# slowest first, by their time on 2 cores (a file not named here runs after these, in its order).
# The first worker takes the first smoke file and builds the smoke reproduce (on both cores,
# about 75-95 s); xdist gives a worker its next file when two of its tests are left, so the files
# that need no smoke results come next, enough of them to keep the other worker busy meanwhile
# instead of waiting on the reproduce's lock in a smoke file's setup.
SLOWEST_FIRST = [
    "stages/test_stages_smoke.py",
    "engine/test_engine_orphans.py",
    "record/test_web_viewer.py",
    "test_cli_view.py",
    "engine/test_engine_remote_ray.py",
    "engine/test_engine_remote.py",
    "stages/test_stages_smoke_finals.py",
    "stages/test_stages_quarantine.py",
    "stages/test_stages_smoke_crashes.py",
    "test_cli_errors.py",
    "agents/test_agents_hmaddpg.py",
    "training/test_training_league.py",
    "agents/test_agents_recurrent.py",
    "engine/test_engine_resume.py",
    "record/test_recordings_reproducible.py",
    "training/test_training_checkpoint.py",
    "env/test_clients_rllib.py",
    "zoo/test_zoo_league.py",
    "zoo/test_zoo.py",
    "training/test_training_learning.py",
    "engine/test_engine_ray.py",
    "test_cli_train.py",
    "training/test_training_trustworthy.py",
    "report/test_report_figures.py",
    "test_pipeline_threads.py",
    "stages/test_stages_plan.py",
    "env/test_clients_torchrl.py",
    "stages/test_stages_published_keys.py",
    "hierarchy/test_hierarchy_skills.py",
    "test_lint.py",
]
TESTS = Path(__file__).resolve().parent

# One torch thread, as `import pipeline` gives every command (pipeline/__init__.py), which
# cannot here: torch is loaded before it. Two pytest workers share two cores, and two torch
# threads each made the in-process replays (crashes, masking) twice as slow.
torch.set_num_threads(1)


def pytest_collection_modifyitems(items: list[pytest.Item]) -> None:
    rank = {name: k for k, name in enumerate(SLOWEST_FIRST)}

    def key(item: pytest.Item) -> int:
        path = Path(item.path)
        return rank.get(path.relative_to(TESTS).as_posix(), len(rank)) if path.is_relative_to(TESTS) else len(rank)

    items.sort(key=key)  # stable: the other files, and the tests inside each file, keep their order


@pytest.fixture
def tiny_run():
    def make(**changes) -> TrainConfig:
        learner = changes.pop("learner", {})
        env = changes.pop("env", {})
        base = TrainConfig(
            algo="maddpg",
            seed=3,
            steps=3000,
            num_envs=8,
            eval_every=1500,
            eval_episodes=8,
            ckpt_every=800,
            record=False,
            env=SwarmConfig(n_per_team=2, max_steps=40, x_min=-700.0, x_max=700.0).replace(**env),
            learner=DDPGConfig(
                **{"learning_starts": 200, "update_every": 10, "batch_size": 16, "buffer_size": 1200, **learner}
            ),
        )
        return dataclasses.replace(base, **changes)

    return make


@pytest.fixture
def random_batch():
    def make(learner, size: int = 8, seed: int = 0, alive=None) -> Batch:
        g = torch.Generator().manual_seed(seed)
        n, a = learner.n, learner.n_actions
        alive = (
            torch.ones(size, n, dtype=torch.bool) if alive is None else torch.as_tensor(alive).expand(size, n).clone()
        )
        mask = torch.rand(size, n, a, generator=g) < 0.6
        mask[..., 0] = True  # no-op is always available
        action = torch.stack([torch.multinomial(m.float(), 1, generator=g)[:, 0] for m in mask])
        state = (lambda: torch.randn(size, n, learner.state_dim, generator=g)) if learner.uses_state else (lambda: None)
        return Batch(
            obs=torch.randn(size, n, learner.obs_dim, generator=g),
            state=state(),
            action=action,
            action_mask=mask,
            alive=alive,
            reward=torch.randn(size, n, generator=g),
            done=(torch.rand(size, generator=g) < 0.2).float(),
            next_obs=torch.randn(size, n, learner.obs_dim, generator=g),
            next_state=state(),
            next_action_mask=torch.ones(size, n, a, dtype=torch.bool),
            next_alive=alive.clone(),
        )

    return make
