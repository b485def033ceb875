"""`python -m pipeline bench` (`make bench`): simulator and training throughput, measured side
by side (`pipeline.analysis.bench`), printed with the goals they are held to; then the torch
devices: the learner's update on each, and where there is a GPU, training on it beside the CPU
(one run alone, and runs sharing the machine) with the paper profile's projected wall time."""

from __future__ import annotations

import argparse
import math

import numpy as np
import pandas as pd

from pipeline.analysis.bench import (
    DEVICE_SCALES,
    SHARED_RUNS,
    UPDATE_ALGO,
    describe_devices,
    paper_projection,
    run_device_training,
    run_large,
    run_pettingzoo,
    run_shared,
    run_simulator,
    run_training,
    run_updates,
)
from pipeline.core.device import choose_jobs, cuda_available, this_machine
from pipeline.core.errors import UserError

PARTS = ["sim", "pettingzoo", "train", "large", "device"]


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--seconds", type=float, default=1.0, help="length of each timed window")
    p.add_argument("--only", choices=PARTS, nargs="+", default=PARTS)


def run(args: argparse.Namespace) -> int:
    if not (math.isfinite(args.seconds) and args.seconds > 0):
        raise UserError(f"--seconds must be a positive number of seconds, got {args.seconds}")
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
    if "large" in args.only:
        print_large(args.seconds)
    if "device" in args.only:
        print_devices(args.seconds)
    return 0


def _number(v: float) -> str:
    return f"{v:,.2f}" if v < 10 else f"{v:,.0f}"


def print_simulator(seconds: float) -> None:
    table = pd.DataFrame(run_simulator(seconds))
    print("simulator (random non-firing actions, autoreset on):")
    print(table.to_string(index=False, float_format=_number))
    big = table[(table.scale == "10v10") & (table.num_envs == 1024)].iloc[0]
    print(
        f"\n10v10 at E=1024: {big.env_steps_per_s:,.0f} env-steps/s (goal >= 20,000), "
        f"{big.ratio_to_bare:.2f}x the bare kernel (goal >= 0.4x)\n"
    )


def print_training(seconds: float) -> None:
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


def print_large(seconds: float) -> None:
    sim, training = run_large(seconds)
    print("\nswarms past 10 vs 10 (the nearest 19 others observed; memory: numpy's peak while stepping):")
    print(pd.DataFrame(sim).to_string(index=False, float_format=_number))
    print("\ntraining at 20v20 (64 arenas; replay_gb: the paper's 500,000-row ring as allocated, lazily):")
    print(training.to_string(index=False, float_format=_number))


def print_devices(seconds: float) -> None:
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
