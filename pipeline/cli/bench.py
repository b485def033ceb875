"""`python -m pipeline bench` (`make bench`): simulator and training throughput, measured side
by side (`pipeline.analysis.bench`), printed with the goals they are held to; then the torch
devices: the learner's update on each, and where there is a GPU, training on it beside the CPU
(one run alone, and runs sharing the machine) with the paper profile's projected wall time;
and our MAPPO beside its TorchRL peer (`pipeline.analysis.peer`)."""

from __future__ import annotations

import argparse
import importlib.util
import math
import os

from pipeline.core.errors import UserError

# The measurements (numpy, pandas, torch, the simulator and the learners) load in the functions
# run calls, not when the parser is built: --help answers at once.

PARTS = ["sim", "pettingzoo", "train", "modern", "large", "device", "peer"]
PEER_SCALES = (3, 10)


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--seconds", type=float, default=1.0, help="length of each timed window")
    p.add_argument("--only", choices=PARTS, nargs="+", default=PARTS, help="measure only these parts (default: all)")


def run(args: argparse.Namespace) -> int:
    if not (math.isfinite(args.seconds) and args.seconds > 0):
        raise UserError(f"--seconds must be a positive number of seconds, got {args.seconds}")
    import numpy as np

    from pipeline.analysis.bench import describe_devices, run_pettingzoo

    print(f"numpy {np.__version__}; best of 3 windows of {args.seconds:.1f} s each")
    print(describe_devices() + "\n")
    if "sim" in args.only:
        print_simulator(args.seconds)
    if "pettingzoo" in args.only:
        for n, rate in run_pettingzoo(args.seconds):
            print(f"pettingzoo parallel_env {n}v{n}: {rate:,.0f} env-steps/s (single env)")
        print()
    if "train" in args.only:
        print_training(args.seconds)
    if "modern" in args.only:
        print_modern(args.seconds)
    if "large" in args.only:
        print_large(args.seconds)
    if "device" in args.only:
        print_devices(args.seconds)
    if "peer" in args.only:
        print_peer(args.seconds)
    return 0


def _number(v: float) -> str:
    return f"{v:,.2f}" if v < 10 else f"{v:,.0f}"


def print_simulator(seconds: float) -> None:
    import pandas as pd

    from pipeline.analysis.bench import run_simulator

    table = pd.DataFrame(run_simulator(seconds))
    print("simulator (random non-firing actions, autoreset on):")
    print(table.to_string(index=False, float_format=_number))
    big = table[(table.scale == "10v10") & (table.num_envs == 1024)].iloc[0]
    print(
        f"\n10v10 at E=1024: {big.env_steps_per_s:,.0f} env-steps/s (goal >= 20,000), "
        f"{big.ratio_to_bare:.2f}x the bare kernel (goal >= 0.4x)\n"
    )


def print_training(seconds: float) -> None:
    from pipeline.analysis.bench import run_training

    print("training (collect + store + updates at the paper's rate, 64 arenas):")
    table = run_training(max(5.0, 5 * seconds))
    print(table.to_string(index=False, float_format=_number))
    one = table[(table.scale == 10) & (table.threads == 1)]
    best = table[table.scale == 10].env_steps_per_s.max()
    print(
        f"\n10v10 training: {one.env_steps_per_s.min():,.0f} env-steps/s for the slower learner on "
        f"one thread, {best:,.0f} at best (goal >= 5,000); the updates alone allow "
        f"{table[table.scale == 10].update_bound.max():,.0f}"
    )


def print_modern(seconds: float) -> None:
    from pipeline.analysis.bench import long_budget, run_modern

    print("\nthe modern baseline (issue 36; one thread, 64 arenas, the high levels over the scripted low level):")
    table = run_modern(max(5.0, 5 * seconds))
    print(table.to_string(index=False, float_format=_number))
    print(
        f"second budget (one 10v10 run of the slowest learner in at most 2 h of one core, "
        f"by its CPU-time rate): {long_budget(table) / 1e6:.0f}M env steps"
    )


def print_large(seconds: float) -> None:
    import pandas as pd

    from pipeline.analysis.bench import run_large

    sim, training = run_large(seconds)
    print("\nswarms past 10 vs 10 (the nearest 19 others observed; memory: numpy's peak while stepping):")
    print(pd.DataFrame(sim).to_string(index=False, float_format=_number))
    print("\ntraining at 20v20 (64 arenas; replay_gb: the paper's 500,000-row ring as allocated, lazily):")
    print(training.to_string(index=False, float_format=_number))


def print_devices(seconds: float) -> None:
    from pipeline.analysis.bench import (
        DEVICE_SCALES,
        SHARED_RUNS,
        UPDATE_ALGO,
        paper_projection,
        run_device_training,
        run_shared,
        run_updates,
    )
    from pipeline.core.device import choose_jobs, cuda_available, this_machine

    print(f"\nlearner update ({UPDATE_ALGO}, batch 256: sample, transfer, update, metrics read back):")
    print(run_updates(seconds).to_string(index=False, float_format=_number))
    if not cuda_available():
        print("\nno CUDA device: the GPU rows (training per run on cuda, runs sharing the GPU) need one (docs/gpu.md)")
        return
    window = max(5.0, 5 * seconds)
    print("\ntraining, one run alone (64 arenas, updates at the paper's rate):")
    print(run_device_training(window).to_string(index=False, float_format=_number))
    shared = run_shared(window)
    print(f"\ntraining, {SHARED_RUNS} runs at once (separate processes):")
    print(shared.to_string(index=False, float_format=_number))
    jobs = choose_jobs(this_machine(), "cuda")
    for device in ("cpu", "cuda"):
        rows = shared[shared.device == device]
        rate = dict(zip(rows.scale, rows.per_run_env_steps_per_s))
        p = paper_projection(rate, jobs.jobs if device == "cuda" else SHARED_RUNS)
        print(
            f"paper profile on {device} ({p['runs']} learner runs, {p['env_steps'] / 1e6:,.0f}M env steps) at "
            f"{p['jobs']} runs at once and the per-run rates of {SHARED_RUNS} sharing "
            f"({', '.join(f'{n}v{n}' for n in DEVICE_SCALES)}): {p['hours']:.1f} h of training"
        )


def print_peer(seconds: float) -> None:
    import pandas as pd

    from pipeline.analysis.throughput import training_throughput

    print(
        "\nMAPPO beside its TorchRL peer (pipeline.analysis.peer: the multi-agent PPO tutorial's pipeline, "
        "64 PettingZoo copies in a SerialEnv; both 4,096 arena-steps per update, 5 epochs, 2 x 64 hidden), "
        "one torch thread:"
    )
    if importlib.util.find_spec("torchrl") is None:
        print("torchrl is not installed: the peer needs the clients extra (make install)")
        return
    # torchrl costs ~1.6 s to import: only this part pays it
    from pipeline.analysis.peer import peer_throughput

    rows = []
    for n in PEER_SCALES:
        ours = training_throughput("mappo", n, max(5.0, 5 * seconds))
        theirs = peer_throughput(n, seconds)
        rows.append(
            {
                "scale": f"{n}v{n}",
                "ours": ours["env_steps_per_s"],
                "torchrl": theirs["env_steps_per_s"],
                "ratio": ours["env_steps_per_s"] / theirs["env_steps_per_s"],
                "ours_cpu": ours["env_steps_per_cpu_s"],
                "torchrl_cpu": theirs["env_steps_per_cpu_s"],
                "ratio_cpu": ours["env_steps_per_cpu_s"] / theirs["env_steps_per_cpu_s"],
                "ours_update_share": ours["update_share"],
                "torchrl_update_share": theirs["update_share"],
            }
        )
    table = pd.DataFrame(rows)
    print("env-steps per second of wall time, and per second of the process's CPU time (_cpu):")
    print(table.to_string(index=False, float_format=_number))
    print(
        f"\nours / TorchRL's: {table.ratio.min():.1f}x at worst in wall time, {table.ratio_cpu.min():.1f}x in CPU "
        f"time (goal >= 3x; load average {theirs['load_avg_1min']:.1f} on {os.cpu_count()} cores)"
    )
