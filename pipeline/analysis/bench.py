"""`make bench` (`python -m pipeline bench`, `pipeline.cli.bench`): throughput measured side
by side in one run, printed as ratios.

The machines are noisy, so every figure here is the best of a few timed repeats, and each
ratio compares numbers taken seconds apart in the same process.

The device part times the learner's update on every torch device here (and in bfloat16), and
where there is a GPU, training on it beside the CPU: one run alone, and SHARED_RUNS runs at
once as separate processes (time-sliced on the GPU unless CUDA MPS runs; docs/gpu.md).
`paper_projection` turns per-run rates into the paper profile's wall time.
"""

from __future__ import annotations

import concurrent.futures as cf
import dataclasses
import multiprocessing
import tempfile
import time
import tracemalloc
from pathlib import Path
from typing import Any, Callable, Iterator, Mapping

import numpy as np
import pandas as pd
import torch

from pipeline.agents import make_learner
from pipeline.agents.base import DDPGConfig, DDPGLearner
from pipeline.agents.buffer import ReplayBuffer
from pipeline.analysis.throughput import training_throughput
from pipeline.core.device import PRECISIONS, available_cores, cuda_available, this_machine
from pipeline.training.config import train_config
from pipeline.engine.graph import build_plan
from pipeline.engine.profiles import get_profile
from pipeline.engine.spec import load_stages
from pipeline.env import NUM_ACTIONS, SCALES, SwarmBatch, SwarmConfig, obs_dim, parallel_env
from pipeline.training.config import TrainConfig
from pipeline.training.train import make_run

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


LARGE_SCALES = (20, 50, 100)


def simulator_memory(cfg: SwarmConfig, num_envs: int) -> float:
    """Bytes per arena numpy holds at its peak while a SwarmBatch steps (state, geometry,
    observations, masks), traced on a stepper of its own so that the timed one runs untraced."""
    tracemalloc.start()
    try:
        step = simulator_stepper(cfg, num_envs)
        for _ in range(3):
            step()
        return tracemalloc.get_traced_memory()[1] / num_envs
    finally:
        tracemalloc.stop()


def run_large(seconds: float, num_envs: int = 64) -> tuple[list[dict], pd.DataFrame]:
    """Past 10 vs 10: the simulator at `num_envs` arenas with its memory, and training at 20v20
    (h-MADDPG over the scripted low level, MADDPG) with the paper's replay (allocated lazily:
    its pages cost memory once written)."""
    rows = []
    for n in LARGE_SCALES:
        cfg = SwarmConfig(n_per_team=n)
        rate = best_rate(simulator_stepper(cfg, num_envs), num_envs, seconds)
        rows.append(
            {
                "scale": f"{n}v{n}",
                "num_envs": num_envs,
                "env_steps_per_s": rate,
                "agent_steps_per_s": rate * cfg.n_agents,
                "obs_dim": obs_dim(cfg),
                "mb_per_arena": simulator_memory(cfg, num_envs) / 1e6,
            }
        )
    training = pd.DataFrame([training_throughput(algo, 20, seconds=seconds) for algo in ("hmaddpg", "maddpg")])
    return rows, training[["algo", "scale", "env_steps_per_s", "env_steps_per_cpu_s", "update_share", "replay_gb"]]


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


MODERN_RUNS = [(algo, n, False) for n in (3, 10) for algo in ("ippo", "mappo", "hmappo", "hmaddpg")]
MODERN_RUNS += [(algo, n, True) for n in (3, 10) for algo in ("mappo", "hmappo")]
"""(learner, n per team, recurrent) of the modern baseline's rows (issue 36): the PPO family
beside h-MADDPG, the high levels over the scripted low level, one thread each; MAPPO and
h-MAPPO also with the recurrent option (`ppo.recurrent`, a GRU actor and value)."""
LONG_RUN_HOURS = 2.0
"""The second budget of issue 36: the longest at which one 10v10 run takes at most this long
on one core."""


def run_modern(seconds: float) -> pd.DataFrame:
    """`training_throughput` of each of MODERN_RUNS, with one 1M-step run's projected hours."""
    rows = []
    for algo, n, recurrent in MODERN_RUNS:
        ppo = train_config(algo).ppo if recurrent else None
        learner = dataclasses.replace(ppo, recurrent=True) if ppo is not None else None
        rows.append({**training_throughput(algo, n, seconds=seconds, learner=learner), "recurrent": recurrent})
    table = pd.DataFrame(rows)
    table["hours_per_1m"] = 1e6 / table.env_steps_per_s / 3600
    columns = ["algo", "recurrent", "scale", "env_steps_per_s", "env_steps_per_cpu_s", "update_share", "hours_per_1m"]
    return table[columns]


def long_budget(table: pd.DataFrame, hours: float = LONG_RUN_HOURS) -> int:
    """The second budget: whole millions of env steps the slowest learner of `table` takes
    at 10v10 in `hours` on one core, by its CPU-time rate (less sensitive to other load); the
    published learners' (feed-forward) rows only."""
    slowest = table[(table.scale == 10) & ~table.recurrent.astype(bool)].env_steps_per_cpu_s.min()
    return int(hours * 3600 * slowest // 1_000_000) * 1_000_000


# ---- devices: the learner's update, and training on a GPU beside the CPU -------------------

UPDATE_ALGO = "maddpg"
"""The learner whose update is timed (the largest critic input of the primitive learners)."""
DEVICE_SCALES = (3, 10)
DEVICE_ALGOS = ("maddpg", "hmaddpg")
"""Learners of the per-run training rows on each device (h-MADDPG with the scripted low level)."""
SHARED_RUNS = 8
"""Runs (processes) that share the machine in the shared rows."""


def devices() -> list[str]:
    """The torch devices a learner can use here: cpu, and cuda where torch sees a GPU."""
    return ["cpu", "cuda"] if cuda_available() else ["cpu"]


def describe_devices() -> str:
    """One line: torch, the CPU's vector extension and cores, the GPU (or that there is none)."""
    cpu = f"cpu ({torch.backends.cpu.get_cpu_capability()}, {available_cores()} cores)"
    if not cuda_available():
        return f"torch {torch.__version__}; devices: {cpu}; no CUDA device"
    m = this_machine()
    gpu = f"cuda ({m.gpu}, {m.gpu_free / 2**30:.1f} GiB free, MPS {'on' if m.mps else 'off'})"
    return f"torch {torch.__version__}; devices: {cpu}, {gpu}"


def update_stepper(
    algo: str, scale: int, device: str, precision: str = "fp32", batch_size: int = 256
) -> Callable[[], None]:
    """One sampled batch and one update of a fresh learner, as `train.Run.update` takes them,
    from a buffer of 64 arenas x 24 steps of the learner's own play."""
    env = SwarmConfig(n_per_team=scale)
    learner = make_learner(algo, DDPGConfig(device=device, precision=precision), env, seed=0)
    assert isinstance(learner, DDPGLearner)  # the replayed batch below is the DDPG family's
    sim = SwarmBatch(env, num_envs=64, seed=0)
    view = sim.reset()
    state = "store" if learner.uses_state else "none"
    buffer = ReplayBuffer(64 * 32, 64, scale, learner.obs_dim, learner.state_dim, NUM_ACTIONS, state=state)
    for _ in range(24):
        action = learner.act(view, explore=True)
        out = sim.step(action)
        buffer.add(view, action, out.reward, out.done)
        assert out.view is not None  # the step observed (its default)
        view = out.view
    rng = np.random.default_rng(0)

    def step() -> None:
        learner.update(buffer.sample(batch_size, rng))  # its metrics are read back: synchronised

    return step


def run_updates(seconds: float, threads: int = 1) -> pd.DataFrame:
    """Milliseconds per update of UPDATE_ALGO at each scale, device and precision, on `threads`
    torch threads (a run's default: one)."""
    torch.set_num_threads(threads)
    rows = []
    for device in devices():
        for precision in PRECISIONS:
            for n in DEVICE_SCALES:
                rate = best_rate(update_stepper(UPDATE_ALGO, n, device, precision), 1, seconds)
                rows.append({"device": device, "precision": precision, "scale": f"{n}v{n}", "update_ms": 1e3 / rate})
    return pd.DataFrame(rows)


def run_device_training(seconds: float) -> pd.DataFrame:
    """Training env-steps/s of one run alone, each of DEVICE_ALGOS x DEVICE_SCALES on each device."""
    rows = []
    for device in devices():  # cpu first: a cuda learner turns on deterministic algorithms process-wide
        for algo in DEVICE_ALGOS:
            for n in DEVICE_SCALES:
                r = training_throughput(algo, n, seconds=seconds, learner=DDPGConfig(device=device))
                rows.append({"algo": algo, "scale": n, "device": device, **_rates(r)})
    return pd.DataFrame(rows)


def _rates(r: dict) -> dict:
    return {
        "env_steps_per_s": r["env_steps_per_s"],
        "update_share": r["update_share"],
        "update_bound": r["env_steps_per_s"] / r["update_share"],
    }


_barrier: Any = None  # the shared rows' start line, one per worker process


def _init_shared(barrier: Any) -> None:
    global _barrier
    _barrier = barrier


def _shared_run(algo: str, scale: int, device: str, seconds: float) -> float:
    """One worker's training env-steps/s, timed from the moment every worker is warm."""
    cfg = TrainConfig(
        algo=algo,
        env=SwarmConfig(n_per_team=scale),
        learner=DDPGConfig(device=device, learning_starts=0),
        record=False,
    )
    torch.set_num_threads(1)
    with tempfile.TemporaryDirectory() as tmp:
        run = make_run(cfg, Path(tmp))
        while len(run.buffer) < 4 * cfg.learner.batch_size:
            run.collect_and_learn()
        _barrier.wait(timeout=600)
        steps0, t0 = run.env_steps, time.perf_counter()
        while time.perf_counter() - t0 < seconds:
            run.collect_and_learn()
        return (run.env_steps - steps0) / (time.perf_counter() - t0)


def run_shared(seconds: float, runs: int = SHARED_RUNS, algo: str = UPDATE_ALGO) -> pd.DataFrame:
    """`runs` training processes at once per scale and device, started together: the rate of
    each and of all of them, and the share of a run's rate alone that each keeps."""
    ctx = multiprocessing.get_context("spawn")  # CUDA cannot be forked
    rows = []
    with cf.ProcessPoolExecutor(runs, mp_context=ctx, initializer=_init_shared, initargs=(ctx.Barrier(runs),)) as pool:
        for device in devices():  # cpu first, as in run_device_training
            for n in DEVICE_SCALES:
                rates = list(pool.map(_shared_run, *zip(*[(algo, n, device, seconds)] * runs)))
                rows.append(
                    {
                        "algo": algo,
                        "scale": n,
                        "device": device,
                        "runs": runs,
                        "per_run_env_steps_per_s": float(np.mean(rates)),
                        "slowest_run": min(rates),
                        "total_env_steps_per_s": sum(rates),
                    }
                )
    return pd.DataFrame(rows)


def paper_projection(rate: Mapping[int, float], jobs: int, profile: str = "paper") -> dict:
    """Wall time of `profile`'s learner runs at `jobs` at once, each at `rate[n]` env-steps/s
    per run (n = UAVs per team; a scale without a rate takes the geometric mean of the two
    nearest measured), ignoring the skills' pretraining and the stages after training."""
    plan = build_plan(load_stages(), get_profile(profile))
    learners = [s for s in plan.runs.values() if s.fn == "stages.runs:train_learner"]
    seconds = sum(s.config["steps"] / _rate_at(rate, s.config["env"]["n_per_team"]) for s in learners)
    steps = sum(s.config["steps"] for s in learners)
    return {"runs": len(learners), "env_steps": steps, "jobs": jobs, "hours": seconds / jobs / 3600}


def _rate_at(rate: Mapping[int, float], n: int) -> float:
    if n in rate:
        return rate[n]
    lo = max((k for k in rate if k < n), default=min(rate))
    hi = min((k for k in rate if k > n), default=max(rate))
    return float(np.sqrt(rate[lo] * rate[hi]))


# ---- the GPU check's slice (scripts/gpu_check.sh) -------------------------------------------

TIMING_COLUMNS = ("wall_time_s", "update_time_s")
"""Columns of an evaluation table that time the run rather than describe what it learned."""


def same_tables(a: Path, b: Path) -> bool:
    """Whether two run folders' evaluation tables agree in everything but their timings."""
    ta, tb = (pd.read_parquet(Path(d) / "eval.parquet").drop(columns=list(TIMING_COLUMNS)) for d in (a, b))
    return ta.equals(tb)


def slice_summary(runs: Mapping[str, Path]) -> pd.DataFrame:
    """One row per finished run folder: where it ended, its final and best win rates, its
    wall time and env-steps/s (evaluations included) and the time its updates took."""
    rows = []
    for name, folder in runs.items():
        table = pd.read_parquet(Path(folder) / "eval.parquet")
        last = table.iloc[-1]
        rows.append(
            {
                "run": name,
                "env_steps": int(last.env_steps),
                "final_win_rate": float(last.win_rate),
                "best_win_rate": float(table.win_rate.max()),
                "wall_s": float(last.wall_time_s),
                "env_steps_per_s": float(last.env_steps / last.wall_time_s),
                "update_s": float(table.update_time_s.sum()),
            }
        )
    return pd.DataFrame(rows)
