"""`python -m pipeline throughput`: the training loop's throughput for one learner and scale
(`pipeline.analysis.throughput`), printed as key=value pairs."""

from __future__ import annotations

import argparse


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--algo", default="maddpg", help="the learner (default maddpg)")
    p.add_argument("--scale", type=int, default=10, help="UAVs per team (default 10)")
    p.add_argument("--seconds", type=float, default=20.0, help="how long to measure (default 20)")
    p.add_argument("--num-envs", type=int, default=64, help="arenas stepped together (default 64)")
    p.add_argument("--threads", type=int, default=1, help="torch threads (default 1)")
    p.add_argument("--skills", default=None, help="h-MADDPG: pretrained skills.pt (default: scripted low level)")
    p.add_argument(
        "--update-every",
        type=int,
        default=None,
        help="env steps per learner update (default: DDPGConfig's update_every)",
    )


def run(args: argparse.Namespace) -> int:
    # the learners and the loop (torch, rerun) load here, not when the parser is built: --help answers at once
    from pipeline.agents.base import DDPGConfig
    from pipeline.agents.hmaddpg import HierarchyConfig
    from pipeline.analysis.throughput import training_throughput

    learner = DDPGConfig() if args.update_every is None else DDPGConfig(update_every=args.update_every)
    r = training_throughput(
        args.algo,
        args.scale,
        args.seconds,
        args.num_envs,
        args.threads,
        learner=learner,
        hierarchy=HierarchyConfig(skills=args.skills),
    )
    print(" ".join(f"{k}={v:.3g}" if isinstance(v, float) else f"{k}={v}" for k, v in r.items()))
    return 0
