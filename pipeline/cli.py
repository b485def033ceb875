"""`python -m pipeline <command>`: one subcommand per user-facing task.

Each command lives beside what it drives and is registered here by name; the imports are
lazy so that `--help` and light commands never pay for torch or rerun.
"""

from __future__ import annotations

import argparse
import importlib
import sys

# name -> (module, help). The module defines `add_arguments(parser)` and `run(args) -> int`.
COMMANDS: dict[str, tuple[str, str]] = {
    "calibrate": ("pipeline.env.calibrate_cli", "scripted red teams vs the enemy (DESIGN.md section 3)"),
    "bench": ("pipeline.bench", "simulator and training throughput, measured side by side"),
    "pretrain": ("pipeline.agents.pretrain_cli", "pretrain the low-level skills of the hierarchy"),
    "train": ("pipeline.agents.cli", "train one learner run"),
    "record": ("pipeline.record.cli", "record one episode to a Rerun .rrd file"),
    "reproduce": ("pipeline.engine.cli", "run every stage not cached yet (profiles smoke, quick, paper)"),
    "status": ("pipeline.engine.status_cli", "done, partial and missing runs per stage"),
    "figures": ("pipeline.report.cli", "regenerate every figure and table from results/"),
    "finals": ("pipeline.report.finals", "final win rates of every finished run in the cache (mid-run too)"),
    "crashes": ("pipeline.agents.crashes", "how the trained learners' red UAVs are lost with obstacles"),
    "masking": ("pipeline.agents.masking", "how often h-MADDPG's high level wants an unavailable macro"),
}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m pipeline", description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="command", required=True)
    modules = {}
    for name, (module, help_text) in COMMANDS.items():
        p = sub.add_parser(name, help=help_text)
        if name in (argv or sys.argv[1:])[:1]:
            modules[name] = importlib.import_module(module)
            modules[name].add_arguments(p)
    args = parser.parse_args(argv)
    module = modules.get(args.command) or importlib.import_module(COMMANDS[args.command][0])
    return int(module.run(args) or 0)
