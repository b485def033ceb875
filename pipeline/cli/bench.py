"""`python -m pipeline bench` (`make bench`): simulator and training throughput, measured side
by side (`pipeline.analysis.bench`), printed with the goals they are held to."""

from __future__ import annotations

import argparse
import math

import numpy as np
import pandas as pd

from pipeline.analysis.bench import run_pettingzoo, run_simulator, run_training
from pipeline.core.errors import UserError


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--seconds", type=float, default=1.0, help="length of each timed window")
    p.add_argument("--only", choices=["sim", "pettingzoo", "train"], nargs="+", default=["sim", "pettingzoo", "train"])


def run(args: argparse.Namespace) -> int:
    if not (math.isfinite(args.seconds) and args.seconds > 0):
        raise UserError(f"--seconds must be a positive number of seconds, got {args.seconds}")
    print(f"numpy {np.__version__}; best of 3 windows of {args.seconds:.1f} s each\n")
    if "sim" in args.only:
        print_simulator(args.seconds)
    if "pettingzoo" in args.only:
        for n, rate in run_pettingzoo(args.seconds):
            print(f"pettingzoo parallel_env {n}v{n}: {rate:,.0f} env-steps/s (single env)")
        print()
    if "train" in args.only:
        print_training(args.seconds)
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
