"""Learners past 10 vs 10: the nearest-19 observations keep a fixed width, and a run trains."""

from __future__ import annotations

import dataclasses

import numpy as np

from pipeline.env import obs_dim
from pipeline.training.train import train


def test_hmaddpg_trains_at_12v12_over_the_fixed_width_observation(tmp_path, tiny_run):
    cfg = tiny_run(
        algo="hmaddpg", steps=1200, eval_every=600, env={"n_per_team": 12, "x_min": -1500.0, "x_max": 1500.0}
    )
    cfg = dataclasses.replace(cfg, env=dataclasses.replace(cfg.env, max_steps=30))
    assert obs_dim(cfg.env) == obs_dim(dataclasses.replace(cfg.env, n_per_team=10))
    table = train(cfg, tmp_path, progress=False)
    assert table["env_steps"].iloc[-1] >= 1200 and np.isfinite(table["loss/critic"].iloc[-1])
