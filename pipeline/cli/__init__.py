"""`python -m pipeline <command>`: one subcommand per user-facing task.

Each command is a module of this package (its options, checks and printing; the work is done
by the library functions it calls) registered here by name; the imports are lazy, only the
named command's module is imported, so that `--help` and light commands never pay for torch
or rerun.

Errors are handled here, once for every command: a `pipeline.core.errors.UserError` (a bad flag
value, a missing or unusable path, a corrupt input file) is one `error: ...` line on stderr
and exit status 2; anything else is a bug and keeps its traceback. `--debug` (before the
command) re-raises user errors too, with their traceback. A closed stdout (`... | head -1`)
ends the command quietly.
"""

from __future__ import annotations

import argparse
import importlib
import os
import sys

from pipeline.core.errors import UserError

# name -> (module, help). The module defines `add_arguments(parser)` and `run(args) -> int`.
COMMANDS: dict[str, tuple[str, str]] = {
    "calibrate": ("pipeline.cli.calibrate", "scripted red teams (--macro: macro references) vs the enemy"),
    "bench": ("pipeline.cli.bench", "simulator and training throughput, measured side by side"),
    "throughput": ("pipeline.cli.throughput", "the training loop's throughput for one learner and scale"),
    "pretrain": ("pipeline.cli.pretrain", "pretrain the low-level skills of the hierarchy"),
    "train": ("pipeline.cli.train", "train one learner run"),
    "record": ("pipeline.cli.record", "record one episode to a Rerun .rrd file"),
    "view": ("pipeline.cli.view", "a recording in Rerun's web viewer on 127.0.0.1 (--screenshot: headless)"),
    "export": ("pipeline.cli.export", "a finished run of yours as a policy file (to play, record, share)"),
    "play": ("pipeline.cli.play", "a policy (yours or published) against a blue team: win, draw and loss rates"),
    "reproduce": ("pipeline.cli.reproduce", "run every stage not cached yet (profiles smoke, quick, paper)"),
    "status": ("pipeline.cli.status", "done, partial and missing runs per stage"),
    "push": ("pipeline.cli.push", "upload the done runs and policy files of a results folder to a remote cache"),
    "pull": ("pipeline.cli.pull", "download a profile's runs that a remote cache holds, checked"),
    "figures": ("pipeline.cli.figures", "regenerate every figure and table from results/"),
    "plot": ("pipeline.cli.plot", "win, draw and loss rates against env steps of runs of yours (a PNG)"),
    "finals": ("pipeline.cli.finals", "final win rates of every finished run in the cache (mid-run too)"),
    "crashes": ("pipeline.cli.crashes", "how the trained learners' red UAVs are lost with obstacles"),
    "masking": ("pipeline.cli.masking", "how often h-MADDPG's high level wants an unavailable macro"),
}


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else list(argv)
    parser = argparse.ArgumentParser(prog="python -m pipeline", description=__doc__.splitlines()[0])
    parser.add_argument(
        "--debug", action="store_true", help="show the traceback of a user error too (bugs always show theirs)"
    )
    sub = parser.add_subparsers(dest="command", required=True)
    # the command is the first word that is not a global option (only --debug, which takes no value)
    named = next((a for a in argv if not a.startswith("-")), None)
    modules = {}
    for name, (path, help_text) in COMMANDS.items():
        p = sub.add_parser(name, help=help_text)
        if name == named:
            modules[name] = importlib.import_module(path)
            modules[name].add_arguments(p)
    args = parser.parse_args(argv)
    module = modules.get(args.command) or importlib.import_module(COMMANDS[args.command][0])
    try:
        code = int(module.run(args) or 0)
        sys.stdout.flush()  # a closed pipe shows here, not at interpreter exit
        return code
    except BrokenPipeError:
        return _closed_stdout()
    except UserError as err:
        if args.debug:
            raise
        return _user_error(str(err))


def _user_error(message: str) -> int:
    print(f"error: {message}", file=sys.stderr)
    return 2


def _closed_stdout() -> int:
    """The reader of stdout went away (`status | head -1`): stop quietly. Python's recipe
    (docs of `signal`, "Note on SIGPIPE"): point stdout at devnull, so that the flush at exit
    does not raise again, and exit with status 1."""
    try:
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
    except (OSError, ValueError):  # stdout without a file descriptor (captured in a test)
        pass
    return 1
