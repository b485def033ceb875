"""Throughput of the training loop (collect + store + updates at the configured rate).

`training_throughput` times `Run.collect_and_learn` after the learning-start phase, without
evaluations or checkpoints, and reports environment steps (arena-steps) per second of wall
time and per second of this process's CPU time (less sensitive to other load on the
machine), with the share of the time spent in updates. `pipeline bench` calls it; one learner
alone is `pipeline.cli.throughput`:

    python -m pipeline throughput --algo maddpg --scale 10 --seconds 20
    python -m pipeline throughput --algo hmaddpg --scale 10 --skills DIR/skills.pt

The PPO family (IPPO, MAPPO, h-MAPPO) is timed the same way, one update per rollout; for
h-MADDPG and h-MAPPO an environment step is still one primitive arena-step (a macro interval of E
arenas is up to E * interval of them); without --skills the scripted low level flies.
"""

from __future__ import annotations

import dataclasses
import os
import tempfile
import time
from pathlib import Path

import numpy as np
import torch

from pipeline.agents import HIERARCHICAL, ON_POLICY
from pipeline.agents.base import DDPGConfig
from pipeline.agents.hmaddpg import HierarchyConfig
from pipeline.agents.ppo import PPOConfig
from pipeline.env import SwarmConfig
from pipeline.training.config import TrainConfig, train_config
from pipeline.training.train import make_run


def training_throughput(
    algo: str = "maddpg",
    scale: int = 10,
    seconds: float = 20.0,
    num_envs: int = 64,
    threads: int = 1,
    learner: DDPGConfig | PPOConfig | None = None,
    hierarchy: HierarchyConfig | None = None,
) -> dict:
    """`algo`'s training loop at `scale`, timed for `seconds` after a warm-up (the DDPG family:
    enough replay rows to sample; the PPO family: its first update), with `learner` its
    family's settings (default the defaults; h-MAPPO's its high level's, HIGH_LEVEL_PPO)."""
    on_policy = algo in ON_POLICY
    if on_policy:
        ppo = learner if isinstance(learner, PPOConfig) else train_config(algo).ppo
        assert ppo is not None
        family: dict = {"ppo": ppo}
    else:
        ddpg = learner if isinstance(learner, DDPGConfig) else DDPGConfig()
        family = {"learner": dataclasses.replace(ddpg, learning_starts=0)}
    cfg = TrainConfig(
        algo=algo,
        num_envs=num_envs,
        threads=threads,
        env=SwarmConfig(n_per_team=scale),
        record=False,
        hierarchy=hierarchy if algo in HIERARCHICAL else None,
        **family,
    )
    torch.set_num_threads(threads)
    with tempfile.TemporaryDirectory() as tmp:
        run = make_run(cfg, Path(tmp))
        if on_policy:
            while run.updates == 0:  # one whole rollout and its update
                run.collect_and_learn()
        else:
            while len(run.buffer) < 4 * cfg.learner.batch_size:  # enough rows to sample
                run.collect_and_learn()
        steps0, upd0, ut0 = run.env_steps, run.updates, run.update_time
        cpu0, t0 = time.process_time(), time.perf_counter()
        while time.perf_counter() - t0 < seconds:
            run.collect_and_learn()
        wall, cpu = time.perf_counter() - t0, time.process_time() - cpu0
        memory = sum(
            a.nbytes if isinstance(a, np.ndarray) else a.numel() * a.element_size() for a in run.buffer.arrays.values()
        )
    steps = run.env_steps - steps0
    return {
        "algo": algo,
        "scale": scale,
        "num_envs": num_envs,
        "threads": threads,
        "env_steps_per_s": steps / wall,
        "updates_per_s": (run.updates - upd0) / wall,
        "env_steps_per_cpu_s": steps / cpu,
        "update_share": (run.update_time - ut0) / wall,
        "cpu_share": cpu / wall,
        "load_avg_1min": os.getloadavg()[0],
        "batch_size": cfg.ppo.rollout * num_envs if cfg.ppo is not None else cfg.learner.batch_size,
        "update_every": cfg.ppo.rollout * num_envs if cfg.ppo is not None else cfg.learner.update_every,
        "replay_gb": memory / 1e9,  # the replay ring as allocated (buffer_size rows), or the rollout
    }
