"""The zoo's fixtures: a store with a tiny MADDPG and a tiny h-MADDPG policy (seconds)."""

from __future__ import annotations

import pytest

from pipeline import zoo
from pipeline.agents.base import DDPGConfig
from pipeline.agents.hmaddpg import HierarchyConfig
from pipeline.env import SwarmConfig
from pipeline.training.config import TrainConfig
from pipeline.training.pretrain import PretrainConfig, pretrain
from pipeline.training.train import train

ENV = SwarmConfig(n_per_team=2, max_steps=40, x_min=-700.0, x_max=700.0)


@pytest.fixture(scope="session")
def store(tmp_path_factory):
    """A store with a tiny MADDPG and a tiny h-MADDPG policy (pretrained skills), and their runs."""
    root = tmp_path_factory.mktemp("zoo")
    skills, _ = pretrain(
        PretrainConfig(steps=800, num_envs=8, learning_starts=300, hidden=(16,), quality_episodes=1, env=ENV),
        root / "skills_run",
        progress=False,
        quality=False,
    )
    learner = DDPGConfig(learning_starts=200, update_every=10, batch_size=16, buffer_size=1200, hidden=(32, 32))
    runs = {}
    for algo in ("maddpg", "hmaddpg"):
        cfg = TrainConfig(
            algo=algo,
            seed=3,
            steps=1200,
            num_envs=8,
            eval_every=600,
            eval_episodes=6,
            record=False,
            env=ENV,
            learner=learner,
            hierarchy=HierarchyConfig(skills=str(skills)) if algo == "hmaddpg" else None,
        )
        table = train(cfg, root / "runs" / algo, progress=False)
        zoo.export_policy(
            root / "runs" / algo,
            root / "store" / "train" / algo,
            {"profile": "smoke", "stage": "train", "run": f"{algo}_2v2_s3"},
        )
        runs[algo] = table
    # skills stored once under the store's skills/ (as the policies stage publishes them)
    (root / "store" / "skills").mkdir()
    for f in (root / "store" / "train" / "hmaddpg" / "skills").glob("*.pt"):
        f.rename(root / "store" / "skills" / f.name)
    (root / "store" / "train" / "hmaddpg" / "skills").rmdir()
    return root, runs


@pytest.fixture
def published(store, monkeypatch):
    root, runs = store
    monkeypatch.setenv(zoo.policy.STORE_ENV, str(root / "store"))
    return {algo: zoo.load_policy(root / "store" / "train" / algo) for algo in runs}, runs
