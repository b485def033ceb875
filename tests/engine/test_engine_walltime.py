"""The wall-time logs of `reproduce` (pipeline/engine/walltime.py) and their sum in `status`."""

from __future__ import annotations

import io

from pipeline.engine.progress import Progress
from pipeline.engine.walltime import invocations, log_dir, log_files, open_log


def test_each_reproduce_with_work_leaves_one_log(tmp_path, toy_reproduce):
    results = tmp_path / "results"
    summary, plan, _ = toy_reproduce(results)
    assert summary.ok
    logs = sorted(log_dir(results, "smoke").glob("reproduce-*.log"))
    assert len(logs) == 1
    lines = logs[0].read_text().splitlines()
    assert lines[0].startswith("# ")
    assert lines[1].startswith("# host: ") and "numpy " in lines[1]  # the kind of CPU decides the last bits
    assert sum(" start " in line for line in lines) == len(plan.runs)
    assert sum(" done  " in line for line in lines) == len(plan.runs)
    assert " finished  [runs: %d done" % len(plan.runs) in lines[-1]
    toy_reproduce(results)  # all cached: nothing to log
    assert sorted(log_dir(results, "smoke").glob("reproduce-*.log")) == logs
    [inv] = invocations(results, "smoke")
    assert inv.done_at_end == len(plan.runs) and inv.seconds >= 0


def test_heartbeat_names_the_running_runs(tmp_path):
    log = io.StringIO()
    p = Progress(total=3, stream=io.StringIO(), tty=False, log=log, heartbeat=0.0)
    p.started("k1", "stage/run_a", tmp_path)
    p.tick()
    assert "running: stage/run_a" in log.getvalue().splitlines()[-1]
    p.finished("k1", True, 1.0)
    p.close()
    last = log.getvalue().splitlines()[-1]
    assert "finished" in last and "runs: 1 done, 0 running, 2 left" in last


def test_wall_time_sums_invocations_including_a_killed_one(tmp_path):
    folder = log_dir(tmp_path, "paper")
    folder.mkdir(parents=True)
    (folder / "reproduce-20261214-224431.log").write_text(  # killed: no "finished" line
        "# python -m pipeline reproduce --profile paper\n"
        "[2026-12-14 22:44:31] start a (k)  [runs: 0 done, 1 running, 9 left  (0 failed)  elapsed 0:00:00]\n"
        "[2026-12-14 23:44:31] done  a in 3600.0s  [runs: 1 done, 0 running, 9 left  (0 failed)  elapsed 1:00:00]\n"
        "[2026-12-14 23:49:30] running: b  [runs: 1 done, 1 running, 8 left  (0 failed)  elapsed 1:04:59]\n"
    )
    (folder / "reproduce-20261215-003525.log").write_text(
        "# python -m pipeline reproduce --profile paper\n"
        "[2026-12-15 00:45:25] done  b in 600.0s  [runs: 10 done, 0 running, 0 left  (0 failed)  elapsed 0:10:00]\n"
        "[2026-12-15 00:45:25] finished  [runs: 10 done, 0 running, 0 left  (0 failed)  elapsed 0:10:00]\n"
    )
    found = invocations(tmp_path, "paper")
    assert [inv.seconds for inv in found] == [3899, 600]
    assert [inv.done_at_end for inv in found] == [1, 10]
    assert invocations(tmp_path, "quick") == []


def test_status_ends_with_the_time_so_far(tmp_path, toy_reproduce, capsys):
    from pipeline.cli import main

    results = tmp_path / "results"
    _, plan, _ = toy_reproduce(results)
    assert (
        main(["status", "--profile", "smoke", "--stages-module", "pipeline.engine.toy", "--results", str(results)]) == 0
    )
    last = capsys.readouterr().out.strip().splitlines()[-1]
    assert last.startswith("time: 0:00:") and "1 reproduce invocation(s) logged" in last
    assert f"in the {len(plan.runs)} done runs" in last


def test_two_invocations_in_one_second_keep_their_order(tmp_path, monkeypatch):
    import time

    frozen = time.gmtime()
    monkeypatch.setattr(time, "gmtime", lambda *a: frozen)  # every invocation starts in this second
    for k in range(1, 12):
        with open_log(tmp_path, "smoke", f"invocation {k}") as f:
            f.write(f"[00:00:00] finished  [runs: {k} done, 0 running, 0 left  elapsed 0:00:0{k % 10}]\n")
    names = [p.name for p in log_files(tmp_path, "smoke")]
    assert len(names) == 11 and names[0].endswith(time.strftime("%H%M%S.log", frozen))
    assert names[1].endswith("-2.log") and names[-1].endswith("-11.log")  # not name order: -11 < -2 < .log
    assert [inv.done_at_end for inv in invocations(tmp_path, "smoke")] == list(range(1, 12))
