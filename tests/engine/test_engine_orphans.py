"""Nothing outlives a killed `reproduce`, and no two processes ever run one run folder.

What a user hit: `kill -9` of the `python -m pipeline reproduce` driver left its workers, the
fork server and multiprocessing's resource tracker running for minutes, still training; a
second `reproduce` then ran the same runs in the same folders at the same time (two
"started" and two "done" lines in one run.log).
"""

from __future__ import annotations

import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from pipeline.engine import build_plan, get_profile, plan_status
from pipeline.engine.cache import LOG, run_dir
from pipeline.engine.executors import process_table
from pipeline.engine.toy import SLEEP_ENV, checkpoint_steps, toy_stages

REPO = Path(__file__).resolve().parents[2]
STEPS = 6  # toy_stages() default
GONE_WITHIN = 10.0  # seconds after the kill


def driver(results: Path, *extra: str, env: dict | None = None) -> subprocess.Popen:
    """`python -m pipeline reproduce` on the toy graph, in a session of its own."""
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
        *extra,
    ]
    environ = {k: v for k, v in os.environ.items() if k != "RAY_ADDRESS"}
    return subprocess.Popen(
        cmd,
        cwd=REPO,
        env={**environ, **(env or {})},
        start_new_session=True,
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
    )


def descendants(root: int) -> dict[int, int]:
    """{pid: start time} of every live descendant of `root` (ppid chains in /proc)."""
    table = process_table()
    out: dict[int, int] = {}
    stack = [root]
    while stack:
        parent = stack.pop()
        for pid, (ppid, start) in table.items():
            if ppid == parent and pid not in out:
                out[pid] = start
                stack.append(pid)
    return out


def cmdline(pid: int) -> str:
    try:
        return Path(f"/proc/{pid}/cmdline").read_bytes().replace(b"\0", b" ").decode(errors="replace")
    except OSError:
        return ""


def alive(procs: dict[int, int]) -> dict[int, int]:
    table = process_table()
    return {pid: start for pid, start in procs.items() if pid in table and table[pid][1] == start}


def kill_all(procs: dict[int, int]) -> None:
    for pid in alive(procs):
        try:
            os.kill(pid, signal.SIGKILL)
        except OSError:
            pass


def wait_gone(procs: dict[int, int], within: float) -> tuple[float | None, dict[int, str]]:
    """Seconds until none of `procs` is alive (None if some still are after `within`), and
    the ones left then, with their command lines."""
    t0 = time.monotonic()
    while time.monotonic() - t0 < within:
        if not alive(procs):
            return time.monotonic() - t0, {}
        time.sleep(0.05)
    return None, {pid: cmdline(pid)[:120] for pid in alive(procs)}


def started_runs(results: Path) -> int:
    n = 0
    for log in (results / "cache").glob(f"*/{LOG}"):
        try:
            n += "started" in log.read_text()
        except OSError:
            pass
    return n


def kill_driver_and_wait(proc: subprocess.Popen, procs: dict[int, int]) -> None:
    """kill -9 the driver alone; every process it started must be gone within GONE_WITHIN s."""
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait(timeout=10)
    gone_after, left = wait_gone(procs, GONE_WITHIN)
    assert gone_after is not None, f"still running {GONE_WITHIN}s after kill -9 of the driver: {left}"
    print(f"{len(procs)} processes under the driver; the last one gone {gone_after:.2f}s after kill -9")


def clean_up(proc: subprocess.Popen, procs: dict[int, int]) -> None:
    kill_all(procs)
    if proc.poll() is None:
        proc.kill()
        proc.wait()
    proc.stdout.close()


def attempts(log: Path) -> list[str]:
    """The '====' lines of a run.log: one 'started' per attempt, then how it ended."""
    return [line for line in log.read_text().splitlines() if line.startswith("==== ")]


def test_kill_9_of_the_driver_leaves_no_process_and_resumes(tmp_path, toy_reproduce, outputs):
    reference = tmp_path / "reference"
    summary, plan, _ = toy_reproduce(reference)
    assert summary.ok

    killed = tmp_path / "killed"
    proc = driver(killed, env={SLEEP_ENV: "0.15"})
    procs: dict[int, int] = {}
    try:
        deadline = time.monotonic() + 30
        while not (started_runs(killed) >= 2 and any(1 < s < STEPS for s in checkpoint_steps(killed).values())):
            assert proc.poll() is None, proc.stdout.read()
            assert time.monotonic() < deadline, "no run got going"
            time.sleep(0.02)
        procs = descendants(proc.pid)
        lines = [cmdline(p) for p in procs]
        forkservers = [p for p in procs if "multiprocessing.forkserver" in cmdline(p)]
        assert any("resource_tracker" in c for c in lines), lines
        assert len(forkservers) >= 3, lines  # the fork server and two workers

        kill_driver_and_wait(proc, procs)  # the driver only, as a user would
    finally:
        clean_up(proc, procs)

    mid = {k: s for k, s in checkpoint_steps(killed).items() if 0 < s < STEPS}
    assert mid  # killed mid-run: partial
    assert {k for k, s in plan_status(plan, killed).items() if s.state == "partial"} >= set(mid)
    again = driver(killed)
    out, _ = again.communicate(timeout=60)
    assert again.returncode == 0, out
    assert all(s.state == "done" for s in plan_status(plan, killed).values())
    assert outputs(killed, plan) == outputs(reference, plan)  # the same files, the same checksums
    assert (killed / "toy" / "report.json").read_text() == (reference / "toy" / "report.json").read_text()
    for key in plan.runs:
        marks = attempts(run_dir(killed, key) / LOG)
        starts = [i for i, m in enumerate(marks) if re.search(r" pid=\d+ started ", m)]
        done = [m for m in marks if " done in " in m]
        assert len(done) == 1 and marks[-1] == done[0], marks  # one attempt finished, the last one
        assert len(starts) <= 2 and (key not in mid or len(starts) == 2), marks  # one kill, one resume
        # attempts one after another: each earlier one ended (abandoned) before the next started
        for a, b in zip(starts, starts[1:]):
            assert any(" abandoned " in m for m in marks[a + 1 : b]), marks
    for key, step in mid.items():  # resumed, not restarted
        assert f"resumed at step {step}" in (run_dir(killed, key) / LOG).read_text()


def test_a_run_folder_held_by_another_process_is_not_touched(tmp_path, toy_reproduce, outputs, snapshot):
    reference = tmp_path / "reference"
    summary, plan, _ = toy_reproduce(reference)
    assert summary.ok

    results = tmp_path / "results"
    key = next(k for k, s in plan.runs.items() if s.label == "roots/count_x1_s0")
    rdir = run_dir(results, key)
    holder_code = (
        "import sys, pathlib\n"
        "from pipeline.core.io import folder_lock\n"
        "rdir = pathlib.Path(sys.argv[1])\n"
        "rdir.mkdir(parents=True)\n"
        "with folder_lock(rdir):\n"
        "    (rdir / 'run.log').write_text('==== roots/count_x1_s0 key=%s pid=1 started (an orphan)\\n' % rdir.name)\n"
        "    print('held', flush=True)\n"
        "    sys.stdin.read()\n"
    )
    holder = subprocess.Popen(
        [sys.executable, "-c", holder_code, str(rdir)],
        cwd=REPO,
        stdin=subprocess.PIPE,
        stdout=subprocess.PIPE,
        text=True,
    )
    try:
        assert holder.stdout.readline().strip() == "held"
        before = snapshot(rdir)
        proc = driver(results)
        out, _ = proc.communicate(timeout=60)
        assert proc.returncode == 1, out
        assert re.search(
            rf"run roots/count_x1_s0 \({key}\) failed: another process is running this run's "
            rf"folder: .*is in use",
            out,
        ), out
        assert "run consumers/sum_x1_s0 not started" in out
        assert snapshot(rdir) == before  # not a byte, not an mtime
        states = plan_status(plan, results)
        assert states[key].state == "partial"
        assert sum(s.state == "done" for s in states.values()) == len(plan.runs) - 3  # it, its sum, the report
    finally:
        holder.stdin.close()
        holder.wait(timeout=10)

    proc = driver(results)  # the holder is gone: it runs now
    out, _ = proc.communicate(timeout=60)
    assert proc.returncode == 0, out
    assert outputs(results, plan) == outputs(reference, plan)


def test_kill_9_of_a_ray_driver_takes_its_local_ray_along(tmp_path):
    pytest.importorskip("ray")
    plan = build_plan(toy_stages(), get_profile("smoke"))
    results = tmp_path / "ray"
    proc = driver(results, "--executor", "ray", env={SLEEP_ENV: "0.5"})
    procs: dict[int, int] = {}
    try:
        deadline = time.monotonic() + 60
        while started_runs(results) < 2:
            assert proc.poll() is None, proc.stdout.read()
            assert time.monotonic() < deadline, "no run got going"
            time.sleep(0.05)
        time.sleep(0.5)  # let the agents settle in
        procs = descendants(proc.pid)
        lines = [cmdline(p) for p in procs]
        assert any("raylet" in c for c in lines) and any("gcs_server" in c for c in lines), lines

        kill_driver_and_wait(proc, procs)  # the driver only, as a user would
    finally:
        clean_up(proc, procs)

    again = driver(results)  # resumable, here with the local pool
    out, _ = again.communicate(timeout=60)
    assert again.returncode == 0, out
    assert all(s.state == "done" for s in plan_status(plan, results).values())
