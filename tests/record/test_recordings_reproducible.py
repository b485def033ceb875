"""Every .rrd a training run writes is reproducible: two identical runs give recordings that
`rerun rrd compare` accepts, and no recording holds a timing or wall-clock value (those stay
in eval.parquet)."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from pipeline.record import read
from pipeline.record.episode import timing_columns, write_curves

ROOT = Path(__file__).resolve().parents[2]
RERUN = Path(sys.executable).parent / "rerun"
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
]
TIME_WORDS = ("time", "wall", "second", "clock", "duration", "elapsed")


def rerun_cli(*args: str) -> subprocess.CompletedProcess:
    if not RERUN.exists():
        pytest.skip(f"no rerun CLI at {RERUN}")
    return subprocess.run([str(RERUN), *args], capture_output=True, text=True, timeout=60)


@pytest.fixture(scope="module")
def two_runs(tmp_path_factory) -> tuple[Path, Path]:
    """The same tiny training command, run twice into two folders."""
    base = tmp_path_factory.mktemp("runs")
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    for name in ("a", "b"):
        result = subprocess.run(
            [sys.executable, "-m", "pipeline", *TRAIN, "--out", str(base / name)],
            capture_output=True,
            text=True,
            timeout=300,
            cwd=ROOT,
            env=env,
        )
        assert result.returncode == 0, result.stderr
    return base / "a", base / "b"


@pytest.mark.parametrize("recording", ["curves.rrd", "eval_episode.rrd"])
def test_two_identical_runs_give_equal_recordings(two_runs, recording):
    a, b = (run / recording for run in two_runs)
    assert read.recording_ids(a) == read.recording_ids(b)
    result = rerun_cli("rrd", "compare", str(a), str(b))
    assert result.returncode == 0, result.stdout + result.stderr


def test_no_recording_holds_a_timing(two_runs):
    run = two_runs[0]
    table = pd.read_parquet(run / "eval.parquet")
    assert {"update_time_s", "wall_time_s"} <= set(table.columns)  # the timings stay in the table
    curves = read.entity_paths(run / "curves.rrd")
    assert "curves/win_rate" in curves and "curves/updates" in curves
    for path in (run / "curves.rrd", run / "eval_episode.rrd"):
        names = {e.lower() for e in read.entity_paths(path)}
        assert not [e for e in names if any(w in e for w in TIME_WORDS)], names
        timelines = {t for c in read.chunks(path) for t in c.timeline_names}
        assert timelines <= {"env_steps", "step"}, timelines  # no log_time / log_tick


def test_curves_leave_out_every_timing_column_and_ignore_it_in_the_id(tmp_path):
    table = pd.DataFrame(
        {
            "env_steps": [0, 100, 200],
            "win_rate": [0.1, 0.2, 0.3],
            "updates": [0, 5, 10],
            "update_time_s": [0.0, 0.5, 1.1],
            "wall_time_s": [0.0, 2.0, 4.1],
            "env_steps_per_s": [0.0, 50.0, 48.0],
            "seconds": [1.0, 2.0, 3.0],
            "eval_time": [0.1, 0.1, 0.2],
            "loss/critic": [np.nan, 0.5, 0.4],
        }
    )
    assert set(timing_columns(table.columns)) == {
        "update_time_s",
        "wall_time_s",
        "env_steps_per_s",
        "seconds",
        "eval_time",
    }
    a = write_curves(table, tmp_path / "a.rrd")
    assert read.entity_paths(a) == {"curves/win_rate", "curves/updates", "curves/loss/critic"}
    slower = table.assign(update_time_s=table.update_time_s * 3, wall_time_s=table.wall_time_s + 7)
    b = write_curves(slower, tmp_path / "b.rrd")
    assert read.recording_ids(a) == read.recording_ids(b)
    assert rerun_cli("rrd", "compare", str(a), str(b)).returncode == 0
    other = write_curves(table.assign(win_rate=[0.1, 0.2, 0.4]), tmp_path / "c.rrd")
    assert read.recording_ids(other) != read.recording_ids(a)  # the metrics still make the id
