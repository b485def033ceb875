"""Helpers of the run tests (tests/training, tests/agents, tests/zoo): a run stopped on
purpose and resumed, and learner states compared tensor by tensor."""

from __future__ import annotations

from pathlib import Path

import pandas as pd
import pytest
import torch

from pipeline.core import checkpoint as ckpt
from pipeline.training.config import TrainConfig
from pipeline.training.train import train


class Stop(Exception):
    pass


def weights(run_dir: Path) -> dict:
    return ckpt.load(run_dir / "final.pt")["learner"]


def assert_same_learner(a: dict, b: dict) -> None:
    for net in ("actor", "critic", "actor_target", "critic_target"):
        for name, tensor in a[net].items():
            assert torch.equal(tensor, b[net][name]), f"{net}.{name} differs"
    assert a["actor_opt"]["state"][0]["exp_avg"].equal(b["actor_opt"]["state"][0]["exp_avg"])
    assert torch.equal(a["generator"], b["generator"]) and a["rng"] == b["rng"]


def crash_and_resume(cfg: TrainConfig, tmp_path: Path, at: int) -> tuple[pd.DataFrame, pd.DataFrame, dict]:
    """(the uninterrupted run's table, the resumed run's, the checkpoint it resumed from): the
    run trained whole in tmp_path/full, and in tmp_path/cut stopped at its first checkpoint past
    `at` env steps, then resumed; the resumed learner is checked against the whole run's."""

    def crash(env_steps: int) -> None:
        if env_steps >= at:
            raise Stop

    full = train(cfg, tmp_path / "full", progress=False)
    with pytest.raises(Stop):
        train(cfg, tmp_path / "cut", progress=False, on_checkpoint=crash)
    saved = ckpt.load(tmp_path / "cut" / "ckpt" / "checkpoint.pt")
    resumed = train(cfg, tmp_path / "cut", progress=False)
    assert_same_learner(weights(tmp_path / "full"), weights(tmp_path / "cut"))
    return full, resumed, saved
