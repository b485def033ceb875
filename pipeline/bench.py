"""`make bench`: throughput measured side by side in one run, printed as ratios.

The machines are noisy, so every figure here is the best of a few timed repeats, and each
ratio compares numbers taken seconds apart in the same process.
"""

from __future__ import annotations

import argparse
import time
from typing import Callable

import numpy as np

from pipeline.env import SwarmBatch, SwarmConfig

SCALES = (3, 5, 10)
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
    from pipeline.env import parallel_env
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
            rows.append({"scale": f"{n}v{n}", "num_envs": e, "env_steps_per_s": sim,
                         "agent_steps_per_s": sim * cfg.n_agents, "bare_kernel_env_steps_per_s": bare,
                         "ratio_to_bare": sim / bare})
    return rows


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--seconds", type=float, default=1.0, help="length of each timed window")
    p.add_argument("--only", choices=["sim", "pettingzoo", "train"], nargs="+",
                   default=["sim", "pettingzoo", "train"])


def run(args: argparse.Namespace) -> int:
    import math

    import pandas as pd

    from pipeline.errors import UserError

    if not (math.isfinite(args.seconds) and args.seconds > 0):
        raise UserError(f"--seconds must be a positive number of seconds, got {args.seconds}")
    print(f"numpy {np.__version__}; best of 3 windows of {args.seconds:.1f} s each\n")
    if "sim" in args.only:
        table = pd.DataFrame(run_simulator(args.seconds))
        print("simulator (random non-firing actions, autoreset on):")
        print(table.to_string(index=False, float_format=lambda v: f"{v:,.2f}" if v < 10 else f"{v:,.0f}"))
        big = table[(table.scale == "10v10") & (table.num_envs == 1024)].iloc[0]
        print(f"\n10v10 at E=1024: {big.env_steps_per_s:,.0f} env-steps/s (goal >= 20,000), "
              f"{big.ratio_to_bare:.2f}x the bare kernel (goal >= 0.4x)\n")
    if "pettingzoo" in args.only:
        for n in SCALES:
            rate = best_rate(pettingzoo_stepper(SwarmConfig(n_per_team=n)), 1, args.seconds)
            print(f"pettingzoo parallel_env {n}v{n}: {rate:,.0f} env-steps/s (single env)")
        print()
    if "train" in args.only:
        from pipeline.agents.bench import training_throughput

        print("training (collect + store + updates at the paper's rate, 64 arenas):")
        runs = [(algo, n, 1) for n in (3, 10) for algo in ("iddpg", "maddpg")] + [("maddpg", 10, 2)]
        rows = [training_throughput(algo, n, seconds=max(5.0, 5 * args.seconds), threads=t)
                for algo, n, t in runs]
        table = pd.DataFrame(rows)
        # the rate if collecting cost nothing: what the updates alone allow at this update rate
        table["update_bound"] = table.env_steps_per_s / table.update_share
        table = table[["algo", "scale", "threads", "env_steps_per_s", "env_steps_per_cpu_s",
                       "update_share", "update_bound", "load_avg_1min"]]
        print(table.to_string(index=False, float_format=lambda v: f"{v:,.2f}" if v < 10 else f"{v:,.0f}"))
        one = table[(table.scale == 10) & (table.threads == 1)]
        best = table[table.scale == 10].env_steps_per_s.max()
        print(f"\n10v10 training: {one.env_steps_per_s.min():,.0f} env-steps/s for the slower learner on "
              f"one thread, {best:,.0f} at best (goal >= 5,000); the updates alone allow "
              f"{table[table.scale == 10].update_bound.max():,.0f}")
    return 0
