"""Executor selection and the progress display."""

from __future__ import annotations

import io
import json
import re
import subprocess
import sys

import pytest

import stages.runs
from pipeline.engine.executors import LocalExecutor, make_executor, preload_of
from pipeline.engine.progress import Progress
from pipeline.engine.spec import RunSpec
from pipeline.engine.worker import Job


def test_ray_missing_is_a_clear_error(monkeypatch):
    monkeypatch.setitem(sys.modules, "ray", None)  # import ray -> ImportError
    with pytest.raises(RuntimeError, match=r"needs Ray: pip install -e '\.\[ray\]'"):
        make_executor("ray")
    with pytest.raises(ValueError, match="unknown executor 'dask'"):
        make_executor("dask")
    with pytest.raises(ValueError, match="--jobs must be >= 1"):
        LocalExecutor(jobs=-1)


def test_the_fork_server_preloads_the_first_runs_module_and_what_it_names():
    def job(fn: str) -> Job:
        return Job(RunSpec("s", "r", fn, {}, 0), "/nowhere")

    # the toy graph builds no optimiser: no torch._dynamo (1.5 s) in every toy driver's fork server
    assert preload_of(job("pipeline.engine.toy:count_run")) == ["pipeline.engine.worker", "pipeline.engine.toy"]
    assert preload_of(job("stages.runs:train_learner")) == [
        "pipeline.engine.worker",
        "stages.runs",
        *stages.runs.WORKER_PRELOAD,
    ]
    assert "torch._dynamo" in stages.runs.WORKER_PRELOAD


def test_cli_ray_missing_writes_nothing(tmp_path, monkeypatch, capsys):
    from pipeline.cli import main

    monkeypatch.setitem(sys.modules, "ray", None)
    code = main(
        [
            "reproduce",
            "--profile",
            "smoke",
            "--stages-module",
            "pipeline.engine.toy",
            "--executor",
            "ray",
            "--results",
            str(tmp_path / "r"),
        ]
    )
    assert code == 2 and "needs Ray" in capsys.readouterr().err
    assert not (tmp_path / "r").exists()


def test_progress_shows_counts_and_env_steps(tmp_path):
    rdir = tmp_path / "k1"
    rdir.mkdir()
    (rdir / "progress.json").write_text(json.dumps({"env_steps": 120_000, "total": 1_000_000}))
    out = io.StringIO()
    p = Progress(total=5, done=1, stream=out, tty=True)
    p.started("k1", "train_high/hmaddpg_3v3_s0", rdir)
    p.started("k2", "baselines/maddpg_5v5_s2", tmp_path / "k2")
    text = out.getvalue()
    assert "runs: 1 done, 2 running, 2 left" in text
    assert "120,000 / 1,000,000 env steps ( 12%)" in text and "starting" in text
    p.finished("k1", True, 3.0)
    p.close()
    assert re.search(
        r"\x1b\[Jruns: 2 done, 1 running, 2 left  \(0 failed\)  elapsed \d+:\d\d:\d\d$",
        out.getvalue().rstrip().splitlines()[-1],
    )

    quiet = io.StringIO()  # not a terminal: a line per event
    p = Progress(total=2, stream=quiet, tty=False)
    p.started("k1", "a/b", rdir)
    p.tick(force=True)
    p.finished("k1", False, 1.0, "ValueError: x", "/log")
    lines = quiet.getvalue().splitlines()
    assert len(lines) == 2 and "start a/b" in lines[0] and "FAIL  a/b: ValueError: x (log: /log)" in lines[1]


def test_the_toy_graph_runs_without_torch(tmp_path):
    """A graph without learners plans, runs and reports without loading torch in the driver
    (`reproduce`, then `status`; its workers fork from a server that preloads the toy module
    alone, the test above): the engine's tests start a dozen such drivers, each of which
    loaded torch (2 s of CPU) for a policy-store constant and a config class."""
    code = (
        "import sys\n"
        "from pipeline.cli import main\n"
        "toy = ['--profile', 'smoke', '--stages-module', 'pipeline.engine.toy', '--results', sys.argv[1]]\n"
        "assert main(['reproduce', *toy, '--jobs', '2']) == 0\n"
        "assert main(['status', *toy]) == 0\n"
        "print('torch' in sys.modules)\n"
    )
    out = subprocess.run([sys.executable, "-c", code, str(tmp_path)], capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr[-2000:]
    assert out.stdout.splitlines()[-1] == "False", out.stdout[-2000:]
    workers = [json.loads(p.read_text()) for p in tmp_path.glob("cache/*/result.json")]
    assert len(workers) == 11 and all("final" in w for w in workers)
