"""User errors of `python -m pipeline <command>`: one `error: ...` line on stderr naming the
flag, field or path, exit status 2, no traceback (`pipeline/cli.py main`); `--debug` shows the
traceback; a closed stdout ends the command quietly. The commands run in this process
(tests/cli_helpers.py: status and stderr as the interpreter would give them); a bad value, the
traceback of --debug and the closed pipes are also run as the user runs them, a subprocess.
"""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest
from cli_helpers import Result, cli, pipeline

ROOT = Path(__file__).resolve().parents[1]
TRAIN = [
    "train",
    "--algo",
    "maddpg",
    "--scale",
    "3",
    "--seed",
    "0",
    "--steps",
    "600",
    "--num-envs",
    "8",
    "--eval-every",
    "300",
    "--eval-episodes",
    "2",
    "--no-progress",
    "--set",
    "learning_starts=599",  # learns at all: no small-budget warning line beside the error
]


def one_error_line(result: Result | subprocess.CompletedProcess) -> str:
    """The one `error:` line of a refused command (asserting exit status 2, nothing else on
    stderr and no traceback)."""
    assert "Traceback" not in result.stderr, result.stderr
    lines = result.stderr.splitlines()
    assert result.returncode == 2, (result.returncode, result.stderr)
    assert len(lines) == 1 and lines[0].startswith("error: "), result.stderr
    return lines[0]


# ---- bad values -------------------------------------------------------------------------


@pytest.mark.parametrize("run", [cli, pipeline], ids=["in_process", "subprocess"])
def test_bad_set_value_names_the_flag_and_the_field(tmp_path, run):
    line = one_error_line(run(*TRAIN, "--set", "lr_actor=abc", "--out", str(tmp_path / "run")))
    assert line == "error: --set lr_actor=abc: DDPGConfig.lr_actor must be a float, got 'abc'"
    assert not (tmp_path / "run").exists()  # refused before anything is written


@pytest.mark.parametrize(
    "item, words",
    [
        ("nope=1", ["--set nope=1", "unknown", "DDPGConfig", "lr_actor"]),  # lists the known fields
        ("lr_actor", ["--set lr_actor", "KEY=VALUE"]),
        ("action_mask=maybe", ["--set action_mask=maybe", "DDPGConfig.action_mask", "bool"]),
        ("hidden=64,x", ["--set hidden=64,x", "DDPGConfig.hidden", "integers"]),
        ("lr_actor=5", ["--set lr_actor=5", "DDPGConfig.lr_actor"]),  # out of range (the config's check)
        ("learner.lr_actor=-1", ["--set learner.lr_actor=-1: DDPGConfig.lr_actor must be in (0, 1], got -1.0"]),
        ("env.dt=abc", ["--set env.dt=abc: SwarmConfig.dt must be a float, got 'abc'"]),
        ("env.nope=1", ["--set env.nope=1: unknown key 'env.nope'", "SwarmConfig"]),
        ("hierarchy.interval=3", ["--set hierarchy.interval=3: TrainConfig.hierarchy is for"]),
    ],
)
def test_every_refused_set_item_is_one_line_naming_it(tmp_path, item, words):
    line = one_error_line(cli(*TRAIN, "--set", item, "--out", str(tmp_path / "run")))
    assert all(w in line for w in words), line


def test_a_bad_flag_value_is_said_in_the_flags_words(tmp_path):
    """A flag names its value; `--set` names the config's field, so it keeps the field's name."""
    line = one_error_line(cli(*[a if a != "600" else "0" for a in TRAIN], "--out", str(tmp_path / "run")))
    assert line == "error: --steps 0: must be >= 1"


def test_a_hierarchy_flag_is_refused_for_a_primitive_learner(tmp_path):
    line = one_error_line(cli(*TRAIN, "--interval", "3", "--out", str(tmp_path / "run")))
    assert line == "error: --interval is for --algo hmaddpg/hmappo, not maddpg"
    assert not (tmp_path / "run").exists()


def test_pretrain_bad_set_value_names_the_field(tmp_path):
    line = one_error_line(
        cli("pretrain", "--out", str(tmp_path / "p"), "--steps", "600", "--no-progress", "--set", "gamma=abc")
    )
    assert line == "error: --set gamma=abc: PretrainConfig.gamma must be a float, got 'abc'"
    line = one_error_line(cli("pretrain", "--out", str(tmp_path / "p"), "--set", "env.n_per_team=0"))
    assert line == "error: --set env.n_per_team=0: SwarmConfig.n_per_team must be in [1, 1000], got 0"
    assert not (tmp_path / "p").exists()


def test_reproduce_keeps_its_error_line():
    line = one_error_line(cli("reproduce", "--profile", "nope"))
    assert line == "error: unknown profile 'nope' (known: smoke, quick, paper)"


def test_bench_refuses_a_window_that_never_ends():
    assert "--seconds" in one_error_line(cli("bench", "--seconds", "nan"))


# ---- paths ------------------------------------------------------------------------------


# train() makes its run folder itself (pipeline/training/train.py, not the command's code): this
# test passes only once train() raises pipeline.core.errors.UserError for an --out that is a file or
# cannot be made. Until then it fails with the OSError's traceback.
@pytest.mark.parametrize("where", ["file", "proc"])
def test_train_out_that_cannot_be_a_folder(tmp_path, where):
    out = tmp_path / "a_file" if where == "file" else Path("/proc/x")
    if where == "file":
        out.write_text("keep me\n")
    line = one_error_line(cli(*TRAIN, "--out", str(out)))
    assert str(out) in line
    if where == "file":
        assert out.read_text() == "keep me\n"


def test_missing_input_files_are_named(tmp_path):
    missing = tmp_path / "missing"
    line = one_error_line(
        cli(
            "train",
            "--algo",
            "hmaddpg",
            "--scale",
            "3",
            "--skills",
            str(missing / "skills.pt"),
            "--out",
            str(tmp_path / "run"),
        )
    )
    assert line == f"error: --skills {missing / 'skills.pt'}: no such file"
    line = one_error_line(cli("figures", "--results", str(missing)))
    assert f"{missing / 'runs.parquet'} does not exist" in line
    line = one_error_line(cli("finals", "--results", str(missing)))
    assert f"{missing / 'cache'} does not exist" in line


def test_a_corrupt_table_is_one_error_line(tmp_path):
    (tmp_path / "runs.parquet").write_bytes(b"not a parquet file")
    line = one_error_line(cli("figures", "--results", str(tmp_path)))
    assert f"{tmp_path / 'runs.parquet'} is corrupt" in line
    assert not (tmp_path / "figures").exists()


def test_outputs_that_cannot_be_written_are_named_before_the_work(tmp_path):
    line = one_error_line(cli("record", "--out", str(tmp_path)))  # a folder
    assert line == f"error: --out {tmp_path}: is a directory, not an .rrd file"
    blocker = tmp_path / "a_file"
    blocker.write_text("keep me\n")
    line = one_error_line(cli("record", "--out", str(blocker / "x.rrd")))
    assert line == f"error: --out {blocker / 'x.rrd'}: {blocker} is a file, not a directory"
    line = one_error_line(cli("calibrate", "--episodes", "1", "--out", str(tmp_path)))
    assert line == f"error: --out {tmp_path}: is a directory, not a .csv file"
    line = one_error_line(
        cli("reproduce", "--profile", "smoke", "--stages-module", "pipeline.engine.toy", "--results", str(blocker))
    )
    assert line == f"error: --results {blocker}: {blocker} is a file, not a directory"
    assert blocker.read_text() == "keep me\n"


def test_a_replay_table_with_no_runs_is_one_error_line(tmp_path):
    (tmp_path / "cache").mkdir()
    line = one_error_line(cli("crashes", "--results", str(tmp_path), "--profile", "smoke"))
    assert line == "error: no finished learner run with obstacles in this profile's graph"


# ---- --debug and closed pipes -----------------------------------------------------------


@pytest.mark.parametrize("run", [cli, pipeline], ids=["in_process", "subprocess"])
def test_debug_shows_the_traceback_of_a_user_error(tmp_path, run):
    result = run("--debug", *TRAIN, "--set", "lr_actor=abc", "--out", str(tmp_path / "run"))
    assert result.returncode == 1 and "Traceback" in result.stderr
    assert result.stderr.rstrip().endswith(
        "pipeline.core.errors.ConfigError: --set lr_actor=abc: DDPGConfig.lr_actor must be a float, got 'abc'"
    )


def test_status_into_a_closed_pipe_ends_quietly(tmp_path):
    """`status | head -1`: the reader is gone before the command writes (here: at once, so the
    write fails whatever the pipe's buffer holds; with the toy graph's few lines, at the flush
    of interpreter exit: the paper graph's many fail mid-command, the test below)."""
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    toy = ["--profile", "smoke", "--stages-module", "pipeline.engine.toy", "--results", str(tmp_path)]
    proc = subprocess.Popen(
        [sys.executable, "-m", "pipeline", "status", *toy],
        cwd=ROOT,
        env=env,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
    )
    proc.stdout.close()
    _, err = proc.communicate(timeout=120)
    assert err.decode() == ""  # no BrokenPipeError traceback
    assert proc.returncode == 1  # Python's documented status for EPIPE


def test_status_piped_into_head_prints_one_line_and_no_traceback():
    result = subprocess.run(
        f"{sys.executable} -m pipeline status --profile paper | head -1",
        shell=True,
        capture_output=True,
        text=True,
        timeout=120,
        cwd=ROOT,
        env={**os.environ, "PYTHONPATH": str(ROOT)},
    )
    assert result.stdout.startswith("status (profile paper") and result.stdout.count("\n") == 1
    assert result.stderr == ""
