"""`python -m pipeline train` as a newcomer meets it: extending a finished run, budgets too
small to learn anything, and a league of published policies (issue 35)."""

from __future__ import annotations

import hashlib

from cli_helpers import REPO, cli, pipeline
from test_cli_errors import TRAIN, one_error_line


def test_extending_a_run_whose_checkpoint_was_not_kept_is_one_error_line(tmp_path):
    out = str(tmp_path / "run")
    assert cli(*TRAIN, "--out", out).returncode == 0
    line = one_error_line(cli(*[a if a != "600" else "1200" for a in TRAIN], "--out", out))
    assert "cannot be extended to 1200" in line and "--keep-checkpoint" in line
    assert (tmp_path / "run" / "final.pt").is_file()  # the finished run is kept


def test_a_budget_that_never_learns_says_so_before_training(tmp_path):
    argv = [a for a in TRAIN if a not in ("--set", "learning_starts=599")]
    result = cli(*argv, "--out", str(tmp_path / "run"))
    assert result.returncode == 0
    lines = result.stderr.splitlines()
    assert lines[0] == (
        "warning: --steps 600 ends before learning starts at 5000 env steps "
        "(--set learning_starts=N): the run makes no update"
    )


def test_a_budget_under_one_evaluation_says_so(tmp_path):
    argv = [*TRAIN, "--eval-every", "5000", "--out", str(tmp_path / "run")]
    result = cli(*argv)
    assert result.returncode == 0
    assert "warning: --steps 600 is under one --eval-every (5000)" in result.stderr


def test_a_budget_that_learns_warns_nothing(tmp_path):
    result = cli(*TRAIN, "--out", str(tmp_path / "run"))
    assert result.returncode == 0 and "warning" not in result.stderr


def test_a_league_of_published_policies_trains_from_the_command_line(tmp_path):
    """`train` itself registers the zoo's loader of `policy:<sha256>` teams, which the league's
    published members fly through: a fresh process, where no other import has done it."""
    sha = hashlib.sha256((REPO / "results/policies/modern/hmappo_3v3_s0/policy.pt").read_bytes()).hexdigest()
    argv = ["train", "--algo", "maddpg", "--scale", "3", "--steps", "8", "--num-envs", "2", "--eval-every", "8"]
    published = ["--league", "--set", f"league.published=policy:{sha}", "--set", "league.published_share=0.5"]
    result = pipeline(*argv, "--eval-episodes", "1", "--no-progress", "--no-record", *published, "--out", str(tmp_path))
    assert result.returncode == 0, result.stderr
    assert "maddpg 3v3 seed 0: 8 env steps" in result.stdout
