"""Help that reads right and answers at once (issue 35): every option of every command has a
help line, a `--no-x` switch says what it turns off, and no command imports torch, pandas,
matplotlib or rerun to print its help, nor train and pretrain to refuse a flag."""

from __future__ import annotations

import argparse
import importlib
import json
import subprocess
import sys

import pytest
from cli_helpers import REPO, cli

from pipeline.cli import COMMANDS

HEAVY = ("torch", "pandas", "matplotlib", "rerun")


def parser_of(name: str) -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog=f"python -m pipeline {name}")
    importlib.import_module(COMMANDS[name][0]).add_arguments(p)
    return p


@pytest.mark.parametrize("name", sorted(COMMANDS))
def test_every_option_has_a_help_line(name):
    missing = [a.option_strings or a.dest for a in parser_of(name)._actions if not a.help]
    assert missing == []


def test_switches_say_what_they_do():
    helps = {opt: a.help for a in parser_of("train")._actions for opt in a.option_strings}
    assert helps["--no-record"].startswith("write no Rerun recordings")
    assert helps["--no-action-mask"].startswith("let the actors pick unavailable actions")
    assert helps["--no-death-mask"].startswith("keep dead agents' critic inputs")
    assert helps["--obstacles"].startswith("Place `n_obstacles` random discs")
    assert not any("turn off" in text or "turn on" in text for text in helps.values())
    record = {opt: a.help for a in parser_of("record")._actions for opt in a.option_strings}
    assert "seed" in record["--seed"]


def fresh(*argv: str) -> tuple[int, str, list[str], list[str]]:
    """(exit status, stdout, stderr lines, the HEAVY modules imported) of `python -m pipeline
    *argv` in a fresh interpreter."""
    probe = (
        "import json, sys\n"
        "from pipeline.cli import main\n"
        "try:\n"
        f"    code = main({list(argv)!r})\n"
        "except SystemExit as exit:\n"
        "    code = exit.code\n"
        f"print(json.dumps([code, [m for m in {HEAVY!r} if m in sys.modules]]), file=sys.stderr)\n"
    )
    result = subprocess.run([sys.executable, "-c", probe], cwd=REPO, capture_output=True, text=True, timeout=60)
    *lines, last = result.stderr.splitlines()
    code, heavy = json.loads(last)
    return code, result.stdout, lines, heavy


@pytest.mark.parametrize("name", sorted(COMMANDS))
def test_help_imports_nothing_heavy(name):
    code, out, err, heavy = fresh(name, "--help")
    assert code == 0 and out.startswith(f"usage: python -m pipeline {name}"), err
    assert heavy == []


@pytest.mark.parametrize(
    "argv, says",
    [
        (["train", "--algo", "nope", "--scale", "3"], "argument --algo: invalid choice: 'nope'"),
        (["train", "--algo", "maddpg", "--scale", "abc"], "argument --scale: invalid int value: 'abc'"),
        (["train", "--algo", "maddpg", "--scale", "3", "--steps", "0"], "error: --steps 0: must be >= 1"),
        (["train", "--algo", "maddpg", "--scale", "3", "--interval", "3"], "error: --interval is for --algo"),
        (["pretrain", "--scale", "abc"], "argument --scale: invalid int value: 'abc'"),
        (["pretrain", "--set", "gamma=abc"], "error: --set gamma=abc: PretrainConfig.gamma"),
    ],
    ids=["train-choice", "train-type", "train-range", "train-hierarchy-flag", "pretrain-type", "pretrain-set"],
)
def test_a_refused_flag_of_train_or_pretrain_is_one_error_line_without_torch(tmp_path, argv, says):
    """argparse's refusals (its usage above the line) and the config's (the line alone) are
    answered before the learners, the zoo or the training loop load."""
    code, out, err, heavy = fresh(*argv, "--out", str(tmp_path / "run"))
    assert code == 2 and out == ""
    assert [line for line in err if "error:" in line] == err[-1:] and says in err[-1], err
    assert "Traceback" not in "\n".join(err)
    assert heavy == [] and not (tmp_path / "run").exists()


def test_help_of_the_new_commands_names_their_forms():
    assert "a finished run folder" in cli("play", "--help").stdout
    assert "RUN" in cli("plot", "--help").stdout and "--screenshot PNG" in cli("view", "--help").stdout
