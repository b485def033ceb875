"""The content-addressed cache: hit, miss, invalidation, dedup, and partial directories that
never count as done."""

from __future__ import annotations

import json
import time

import pytest

from pipeline.engine import build_plan, get_profile, plan_status
from pipeline.engine.cache import DONE, LOG, SPEC, RunContext, inspect, output_files, run_dir
from pipeline.engine.toy import toy_stages


def labels_ran(summary) -> list[str]:
    return sorted(r.label for r in summary.ran)


def test_miss_then_hit_runs_nothing(tmp_path, toy_reproduce, snapshot):
    results = tmp_path / "results"
    first, plan, _ = toy_reproduce(results)
    assert first.ok and len(first.ran) == len(plan.runs) == 11
    assert all(plan_status(plan, results)[k].state == "done" for k in plan.runs)
    assert json.loads((results / "toy" / "report.json").read_text())["runs"]["total"] > 0  # after hook
    before = {k: v for k, v in snapshot(results / "cache").items() if k.endswith(DONE)}

    made = []
    t0 = time.perf_counter()
    second, _, err = toy_reproduce(results, executor=lambda: made.append(1))
    assert second.ok and second.ran == [] and second.cached == 11
    assert made == []  # no worker pool is even started
    assert time.perf_counter() - t0 < 2.0
    assert {k: v for k, v in snapshot(results / "cache").items() if k.endswith(DONE)} == before
    assert "11 already done, 0 run now" in err


def test_runs_selection_leaves_unselected_stages_published_outputs_alone(tmp_path, toy_reproduce):
    results = tmp_path / "results"
    assert toy_reproduce(results)[0].ok
    report = (results / "toy" / "report.json").read_bytes()
    # a --runs cut that excludes the report stage: its after hook has no runs and must not
    # run (it would publish an empty report, or fail, as the figures stage's did)
    summary, plan, err = toy_reproduce(results, only=["consumers/sum_x1_s0"])
    assert summary.ok and summary.after_errors == [] and "error" not in err
    assert "report" not in plan.declared and len(plan.runs) == 2
    assert (results / "toy" / "report.json").read_bytes() == report


def test_a_run_two_stages_declare_runs_once(tmp_path, toy_reproduce):
    summary, plan, _ = toy_reproduce(tmp_path / "r")
    keys = [r.key for r in summary.ran]
    assert len(keys) == len(set(keys))
    shared = [k for k in plan.declared["roots"] if k in plan.declared["sweep"]]
    assert len(shared) == 2 and all(keys.count(k) == 1 for k in shared)
    link = tmp_path / "r" / "runs" / "smoke"
    assert (link / "roots" / "count_x1_s0").resolve() == (link / "sweep" / "count_x1_s0").resolve()


def test_changing_one_value_reruns_exactly_the_runs_it_reaches(tmp_path, toy_reproduce, outputs):
    results = tmp_path / "results"
    _, plan, _ = toy_reproduce(results)
    old = outputs(results, plan)

    summary, plan2, _ = toy_reproduce(results, stages=toy_stages(tweak={"count_x2_s0": {"tag": "changed"}}))
    assert labels_ran(summary) == ["consumers/sum_x2_s0", "report/total", "roots/count_x2_s0"]
    new = outputs(results, plan2)
    assert new["roots/count_x2_s0"] == old["roots/count_x2_s0"]  # same numbers, new key: the tag is config
    assert summary.cached == 8

    summary, _, _ = toy_reproduce(results, overrides={"weight": 2.0})  # every sum run has a weight
    assert labels_ran(summary) == [
        "consumers/sum_x1_s0",
        "consumers/sum_x1_s1",
        "consumers/sum_x2_s0",
        "consumers/sum_x2_s1",
        "report/total",
    ]

    summary, _, _ = toy_reproduce(results, stages=toy_stages(roots_version="2"))  # code version
    assert len(summary.ran) == 11  # every count run, so everything downstream

    summary, _, _ = toy_reproduce(results)  # the first configuration is still cached
    assert summary.ran == []


@pytest.mark.parametrize(
    "damage, reason",
    [
        ("no_done", "no DONE marker"),
        ("tamper", "does not match its checksum"),
        ("resize", "changed size"),
        ("extra", "is not in DONE's manifest"),
        ("missing", "listed in DONE is missing"),
        ("truncated_done", "DONE is unreadable"),
        ("wrong_key", "DONE names key"),
    ],
)
def test_partial_run_directory_is_never_done(tmp_path, toy_reproduce, damage, reason):
    results = tmp_path / "results"
    _, plan, _ = toy_reproduce(results, select=["roots"])
    key = next(k for k, s in plan.runs.items() if s.name == "count_x2_s1")
    rdir = run_dir(results, key)
    result = rdir / "result.json"
    text = result.read_text()
    if damage == "no_done":
        (rdir / DONE).unlink()
    elif damage == "tamper":
        result.write_text(text.replace("1", "2", 1) if "1" in text else text.replace("0", "9", 1))
    elif damage == "resize":
        result.write_text(text + " ")
    elif damage == "extra":
        (rdir / "stray.txt").write_text("x")
    elif damage == "missing":
        (rdir / "curve.csv").unlink()
    elif damage == "truncated_done":
        (rdir / DONE).write_text((rdir / DONE).read_text()[:20])
    elif damage == "wrong_key":
        done = json.loads((rdir / DONE).read_text())
        (rdir / DONE).write_text(json.dumps({**done, "key": "0" * 16}))
    state = inspect(rdir)
    assert state.state == "partial" and reason in state.reason
    assert plan_status(plan, results)[key].state == "partial"

    summary, _, err = toy_reproduce(results, select=["roots"])
    assert [r.label for r in summary.ran] == ["roots/count_x2_s1"]  # only the damaged run reruns
    if damage != "no_done":
        assert "corrupt" in err and "count_x2_s1" in err
    assert inspect(rdir).state == "done" and result.read_text() == text


def test_fast_status_still_sees_missing_and_extra_files(tmp_path, toy_reproduce):
    results = tmp_path / "results"
    _, plan, _ = toy_reproduce(results, select=["roots"])
    rdir = run_dir(results, next(iter(plan.runs)))
    (rdir / "stray.txt").write_text("x")
    assert inspect(rdir, verify=False).state == "partial"


def test_run_directory_layout(tmp_path, toy_reproduce):
    results = tmp_path / "results"
    _, plan, _ = toy_reproduce(results, select=["consumers"])
    key, spec = next((k, s) for k, s in plan.runs.items() if s.inputs)
    rdir = run_dir(results, key)
    written = json.loads((rdir / SPEC).read_text())
    assert written["key"] == key and written["config"] == spec.config
    assert written["inputs"] == {"root": spec.inputs["root"].key()} and "command" in written
    assert output_files(rdir) == ["result.json"]  # spec, progress, log, DONE are not outputs
    assert not (rdir / "ckpt").exists()  # checkpoints go once the run is done
    assert "started" in (rdir / LOG).read_text()
    # no temporary files left behind; .lock stays (removing a flock file after use races)
    assert [p.name for p in rdir.glob(".*")] == [".lock"]


def test_report_progress_is_throttled_and_flushed(tmp_path):
    ctx = RunContext(tmp_path, {}, tmp_path / "ckpt", "k", min_interval=60)
    ctx.report_progress(10, total=100)
    ctx.report_progress(20, total=100)  # throttled
    assert json.loads((tmp_path / "progress.json").read_text())["env_steps"] == 10
    ctx.flush()
    assert json.loads((tmp_path / "progress.json").read_text())["env_steps"] == 20


def test_a_failing_run_is_named_with_its_log_and_others_go_on(tmp_path, toy_reproduce, monkeypatch):
    results = tmp_path / "results"
    plan = build_plan(toy_stages(), get_profile("smoke"))
    bad = next(k for k, s in plan.runs.items() if s.name == "count_x2_s0")
    monkeypatch.setenv("PIPELINE_TOY_FAIL", bad)
    summary, _, err = toy_reproduce(results, jobs=1)
    assert summary.exit_code == 1
    assert [r.label for r in summary.failed] == ["roots/count_x2_s0"]
    assert sorted(b[1] for b in summary.blocked) == ["consumers/sum_x2_s0", "report/total"]
    assert len([r for r in summary.ran if r.ok]) == 8
    assert f"error: run roots/count_x2_s0 ({bad}) failed: RuntimeError: toy failure requested" in err
    assert str(run_dir(results.resolve(), bad) / LOG) in err
    assert "toy failure requested" in (run_dir(results, bad) / LOG).read_text()  # the traceback
    assert inspect(run_dir(results, bad)).state == "partial"
    assert not (results / "toy" / "report.json").exists()  # the after hook waits for its runs

    monkeypatch.delenv("PIPELINE_TOY_FAIL")
    summary, _, _ = toy_reproduce(results)
    assert summary.ok and labels_ran(summary) == ["consumers/sum_x2_s0", "report/total", "roots/count_x2_s0"]


def test_a_worker_that_dies_fails_its_run_only(tmp_path, toy_reproduce, monkeypatch):
    results = tmp_path / "results"
    plan = build_plan(toy_stages(), get_profile("smoke"))
    bad = next(k for k, s in plan.runs.items() if s.name == "count_x1_s1")
    monkeypatch.setenv("PIPELINE_TOY_CRASH", bad)
    summary, _, err = toy_reproduce(results, jobs=1)
    assert [r.label for r in summary.failed] == ["roots/count_x1_s1"]
    assert "worker process died" in summary.failed[0].error
    assert len([r for r in summary.ran if r.ok]) == 11 - 1 - 2  # its consumer and the report wait


def test_status_lists_done_partial_and_missing_per_stage(tmp_path, toy_reproduce, capsys):
    from pipeline.cli import main

    results = tmp_path / "results"
    _, plan, _ = toy_reproduce(results, select=["roots"])
    (run_dir(results, next(iter(plan.runs))) / DONE).unlink()
    argv = ["status", "--profile", "smoke", "--stages-module", "pipeline.engine.toy", "--results", str(results)]
    assert main([*argv, "--verbose"]) == 0
    out = capsys.readouterr().out
    assert "11 runs: 3 done, 1 partial, 7 missing" in out
    assert "roots: 4 runs: 3 done, 1 partial, 0 missing" in out
    assert "sweep: 4 runs: 1 done, 1 partial, 2 missing" in out  # the shared runs count in both
    assert "partial  count_x1_s0" in out and "no DONE marker" in out and "missing  sum_x1_s0" in out
    assert main(argv) == 0  # without --verbose: the counts, no run list, even of the partial run
    out = capsys.readouterr().out
    assert "roots: 4 runs: 3 done, 1 partial, 0 missing" in out and "count_x1_s0" not in out
    assert "1 partial run(s): --verbose lists every run, and why each partial one is" in out


def test_one_reproduce_at_a_time(tmp_path, capsys):
    from pipeline.cli import main
    from pipeline.engine.graph import ResultsLock

    with ResultsLock(tmp_path):
        code = main(
            ["reproduce", "--profile", "smoke", "--stages-module", "pipeline.engine.toy", "--results", str(tmp_path)]
        )
    assert code == 2 and "another reproduce is running" in capsys.readouterr().err


def test_a_run_whose_inputs_finish_starts_before_later_stages_runs(tmp_path, toy_reproduce):
    import re

    from pipeline.engine import Stage
    from pipeline.engine.toy import COUNT, SUM

    def count(stage, name, profile):
        return stage.run(name, COUNT, profile.apply({"steps": 1, "scale": 1, "env_steps": 0, "tag": name}), 0)

    first = Stage("first", "1", lambda p: [count(first, "a", p)])
    second = Stage(
        "second", "1", lambda p: [second.run("b", SUM, p.apply({"weight": 1.0}), 0, inputs={"a": count(first, "a", p)})]
    )
    third = Stage("third", "1", lambda p: [count(third, "c", p), count(third, "d", p)])
    summary, plan, err = toy_reproduce(tmp_path, jobs=1, stages=[first, second, third])
    assert summary.exit_code == 0
    # b waits for a, then goes before the third stage's runs, which were ready all along
    assert re.findall(r"start (\S+) ", err) == ["first/a", "second/b", "third/c", "third/d"]
