"""A reproduce killed with SIGKILL mid-stage resumes, and ends with the same results as an
uninterrupted one; the workers get one thread each."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

from pipeline.engine import build_plan, get_profile, plan_status
from pipeline.engine.cache import DONE, LOG, run_dir
from pipeline.engine.toy import SLEEP_ENV, checkpoint_steps
from pipeline.engine.walltime import log_files

REPO = Path(__file__).resolve().parents[2]
STEPS = 6  # toy_stages() default


def driver(results: Path, env: dict | None = None) -> subprocess.Popen:
    """`python -m pipeline reproduce` on the toy graph, in its own process group."""
    cmd = [
        sys.executable,
        "-m",
        "pipeline",
        "reproduce",
        "--profile",
        "smoke",
        "--jobs",
        "2",
        "--stages-module",
        "pipeline.engine.toy",
        "--results",
        str(results),
    ]
    return subprocess.Popen(
        cmd,
        cwd=REPO,
        env={**os.environ, **(env or {})},
        start_new_session=True,
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
    )


def test_sigkill_mid_stage_resumes_to_the_same_results(tmp_path, toy_reproduce, outputs):
    reference = tmp_path / "reference"
    summary, plan, _ = toy_reproduce(reference)
    assert summary.ok

    killed = tmp_path / "killed"
    proc = driver(killed, {SLEEP_ENV: "0.15"})
    deadline = time.monotonic() + 30
    while not any(1 < s < STEPS for s in checkpoint_steps(killed).values()):
        assert proc.poll() is None, proc.stdout.read()
        assert time.monotonic() < deadline, "no run got going"
        time.sleep(0.02)
    os.killpg(proc.pid, signal.SIGKILL)  # the driver, its fork server and its workers
    proc.wait(timeout=10)
    proc.stdout.close()

    states = plan_status(plan, killed)
    partial = [k for k, s in states.items() if s.state == "partial"]
    mid = {k: s for k, s in checkpoint_steps(killed).items() if 0 < s < STEPS}
    assert mid and set(mid) <= set(partial)  # killed mid-run: partial, not done
    assert not any((run_dir(killed, k) / DONE).exists() for k in partial)
    done_before = {k: (run_dir(killed, k) / DONE).stat().st_mtime_ns for k, s in states.items() if s.state == "done"}

    proc = driver(killed)  # the same command again
    out, _ = proc.communicate(timeout=60)
    assert proc.returncode == 0, out
    assert all(s.state == "done" for s in plan_status(plan, killed).values())
    assert outputs(killed, plan) == outputs(reference, plan)  # same files, same checksums
    assert (killed / "toy" / "report.json").read_text() == (reference / "toy" / "report.json").read_text()
    for key in done_before:  # finished runs were not redone
        assert (run_dir(killed, key) / DONE).stat().st_mtime_ns == done_before[key]
    for key, step in mid.items():  # resumed, not restarted
        assert f"resumed at step {step}" in (run_dir(killed, key) / LOG).read_text()
    assert f"{len(done_before)} already done, {len(plan.runs) - len(done_before)} run now" in out
    killed_log, resumed_log = log_files(killed, "smoke")
    assert "finished" not in killed_log.read_text() and " start " in killed_log.read_text()
    assert "finished" in resumed_log.read_text().splitlines()[-1]


def test_workers_run_one_thread(tmp_path):
    import io

    from pipeline.engine import RunSpec, Stage, execute

    stage = Stage("threads", "1", lambda p: [RunSpec("threads", "t", "pipeline.engine.toy:threads_run", {})])
    plan = build_plan([stage], get_profile("smoke"))
    assert execute(plan, tmp_path, "local", 1, stream=io.StringIO()).ok
    got = json.loads((run_dir(tmp_path, next(iter(plan.runs))) / "threads.json").read_text())
    assert got == {"OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1", "torch": 1}
