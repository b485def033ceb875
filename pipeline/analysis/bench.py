"""`make bench` (`python -m pipeline bench`, `pipeline.cli.bench`): throughput measured side
by side in one run, printed as ratios.

The machines are noisy, so every figure here is the best of a few timed repeats, and each
ratio compares numbers taken seconds apart in the same process.
"""

from __future__ import annotations

import time
from typing import Callable, Iterator

import numpy as np
import pandas as pd

from pipeline.analysis.throughput import training_throughput
from pipeline.env import SCALES, SwarmBatch, SwarmConfig, parallel_env

NUM_ENVS = (1, 64, 1024)


def best_rate(step: Callable[[], None], items_per_call: int, seconds: float, repeats: int = 3) -> float:
    """Items per second of `step`, best of `repeats` windows of about `seconds` each."""
    step()  # warm-up: first-touch allocations
    best = 0.0
    for _ in range(repeats):
        calls, t0 = 0, time.perf_counter()
        while True:
            step()
            calls += 1
            elapsed = time.perf_counter() - t0
            if elapsed >= seconds:
                break
        best = max(best, calls * items_per_call / elapsed)
    return best


def simulator_stepper(cfg: SwarmConfig, num_envs: int) -> Callable[[], None]:
    sim = SwarmBatch(cfg, num_envs=num_envs, seed=0)
    sim.reset()
    rng = np.random.default_rng(0)
    actions = rng.integers(0, 5, size=(64, num_envs, cfg.n_per_team))  # no fire: keeps UAVs alive
    counter = [0]

    def step() -> None:
        sim.step(actions[counter[0] % 64])
        counter[0] += 1

    return step


def bare_kernel_stepper(cfg: SwarmConfig, num_envs: int) -> Callable[[], None]:
    """The same kinematics (eq. 1) and pairwise geometry (eq. 2-3), nothing else: no shots,
    enemy policy, observations or bookkeeping. The reference the simulator is held to."""
    m = cfg.n_agents
    rng = np.random.default_rng(0)
    pos = rng.uniform(-1500, 1500, (num_envs, m, 2))
    heading = rng.uniform(-np.pi, np.pi, (num_envs, m))
    speed = np.full((num_envs, m), 30.0)
    turn = rng.integers(-1, 2, (64, num_envs, m)).astype(np.float64)
    acc = rng.integers(-1, 2, (64, num_envs, m)) * cfg.accel
    counter = [0]

    def step() -> None:
        nonlocal pos, heading, speed
        k = counter[0] % 64
        counter[0] += 1
        pos = pos + np.stack([speed * np.cos(heading), speed * np.sin(heading)], -1) * cfg.dt
        np.clip(pos, -cfg.arena_half, cfg.arena_half, out=pos)
        heading = np.mod(heading + turn[k] * cfg.phi_max + np.pi, 2 * np.pi) - np.pi
        speed = np.clip(speed + acc[k] * cfg.dt, cfg.speed_min, cfg.speed_max)
        dx = pos[:, None, :, 0] - pos[:, :, None, 0]
        dy = pos[:, None, :, 1] - pos[:, :, None, 1]
        dist = np.sqrt(dx * dx + dy * dy)
        bearing = np.mod(np.arctan2(dy, dx) - heading[:, :, None] + np.pi, 2 * np.pi) - np.pi
        _ = (dist < cfg.attack_range) & (np.abs(bearing) < cfg.half_beta)

    return step


def pettingzoo_stepper(cfg: SwarmConfig) -> Callable[[], None]:
    env = parallel_env(cfg)
    env.reset(seed=0)
    rng = np.random.default_rng(0)

    def step() -> None:
        if not env.agents:
            env.reset()
        env.step({a: int(rng.integers(0, 5)) for a in env.agents})

    return step


def run_simulator(seconds: float) -> list[dict]:
    rows = []
    for n in SCALES:
        cfg = SwarmConfig(n_per_team=n)
        for e in NUM_ENVS:
            sim = best_rate(simulator_stepper(cfg, e), e, seconds)
            bare = best_rate(bare_kernel_stepper(cfg, e), e, seconds)
            rows.append(
                {
                    "scale": f"{n}v{n}",
                    "num_envs": e,
                    "env_steps_per_s": sim,
                    "agent_steps_per_s": sim * cfg.n_agents,
                    "bare_kernel_env_steps_per_s": bare,
                    "ratio_to_bare": sim / bare,
                }
            )
    return rows


def run_pettingzoo(seconds: float) -> Iterator[tuple[int, float]]:
    """(n per team, env-steps per second) of the PettingZoo adapter, one env, as measured."""
    for n in SCALES:
        yield n, best_rate(pettingzoo_stepper(SwarmConfig(n_per_team=n)), 1, seconds)


TRAINING_RUNS = [(algo, n, 1) for n in (3, 10) for algo in ("iddpg", "maddpg")] + [("maddpg", 10, 2)]
"""(learner, n per team, threads) of the training part."""


def run_training(seconds: float) -> pd.DataFrame:
    """`training_throughput` of each of TRAINING_RUNS, timed for `seconds` each."""
    table = pd.DataFrame([training_throughput(algo, n, seconds=seconds, threads=t) for algo, n, t in TRAINING_RUNS])
    # the rate if collecting cost nothing: what the updates alone allow at this update rate
    table["update_bound"] = table.env_steps_per_s / table.update_share
    return table[
        [
            "algo",
            "scale",
            "threads",
            "env_steps_per_s",
            "env_steps_per_cpu_s",
            "update_share",
            "update_bound",
            "load_avg_1min",
        ]
    ]
