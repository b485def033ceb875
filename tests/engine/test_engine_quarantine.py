"""A done run whose DONE fails its check (corrupt, or stale: an input it consumed was rebuilt
with different content) is moved whole to results/quarantine/<key>-<n>/ and rebuilt from
nothing; an interrupted run still resumes in place; a consumer reruns only when an input's
digest changed; `status` and `reproduce` agree on all of it.

`varying_run` below is a toy run whose output depends on the environment variable
QUARANTINE_TEST_VALUE, not on its config: the test changes it to make an input's rebuild
differ. ALL is a registry for `--stages-module test_engine_quarantine`.
"""

from __future__ import annotations

import json
import os

import pytest

from pipeline.engine import Stage, build_plan, get_profile, plan_status
from pipeline.engine.cache import DONE, QUARANTINE_DIR, RunContext, inspect, run_dir, write_atomic
from pipeline.engine.toy import SUM
from pipeline.engine.walltime import log_files

VALUE_ENV = "QUARANTINE_TEST_VALUE"
VARYING = "test_engine_quarantine:varying_run"
REGISTRY = ["--stages-module", "test_engine_quarantine"]


def varying_run(config: dict, seed: int, ctx: RunContext) -> None:
    value = float(os.environ.get(VALUE_ENV, "1"))
    write_atomic(ctx.run_dir / "result.json", json.dumps({"final": value}))
    # differs on every run (a timing, a recording's id): not part of the digest below
    write_atomic(ctx.run_dir / "timing.txt", f"{os.getpid()} {os.times().elapsed}\n")


def _varying_digest(rdir) -> str:
    return "varying:" + json.dumps(json.loads((rdir / "result.json").read_text()), sort_keys=True)


varying_run.digest = _varying_digest  # type: ignore[attr-defined]


def chain_stages() -> list[Stage]:
    """a (varying) -> b (sum of a) -> c (sum of b); d, a sum of a second varying run e."""

    def a_spec(p, name="a"):
        return first.run(name, VARYING, p.apply({"tag": name}), 0)

    def b_spec(p):
        return middle.run("b", SUM, p.apply({"weight": 2.0}), 0, inputs={"a": a_spec(p)})

    first = Stage("first", "1", lambda p: [a_spec(p), a_spec(p, "e")])
    middle = Stage(
        "middle",
        "1",
        lambda p: [b_spec(p), middle.run("d", SUM, p.apply({"weight": 1.0}), 0, inputs={"e": a_spec(p, "e")})],
    )
    last = Stage("last", "1", lambda p: [last.run("c", SUM, p.apply({"weight": 3.0}), 0, inputs={"b": b_spec(p)})])
    return [first, middle, last]


ALL = chain_stages()


def keys_of(plan) -> dict[str, str]:
    return {spec.name: key for key, spec in plan.runs.items()}


def final(results, key) -> float:
    return json.loads((run_dir(results, key) / "result.json").read_text())["final"]


def ran(summary) -> list[str]:
    return sorted(r.label for r in summary.ran)


def test_a_tampered_done_run_is_quarantined_and_rebuilt_from_nothing(tmp_path, toy_reproduce, snapshot):
    results = tmp_path / "results"
    summary, plan, _ = toy_reproduce(results, select=["roots"])
    assert summary.ok
    key = keys_of(plan)["count_x2_s1"]
    rdir = run_dir(results, key)
    good = (rdir / "result.json").read_text()
    tampered = json.dumps({**json.loads(good), "final": 1.0})
    (rdir / "result.json").write_text(tampered)
    before = snapshot(rdir)

    summary, _, err = toy_reproduce(results, select=["roots"])
    assert summary.ok and ran(summary) == ["roots/count_x2_s1"]
    # the original value is back, in a fresh directory: no file from before was blessed
    assert inspect(rdir).state == "done" and (rdir / "result.json").read_text() == good
    assert "resumed" not in (rdir / "run.log").read_text()
    # the tampered directory is intact, DONE and all, where the log says
    aside = results.resolve() / QUARANTINE_DIR / f"{key}-1"
    assert snapshot(aside) == before and json.loads((aside / "result.json").read_text())["final"] == 1.0
    line = f"roots/count_x2_s1 ({key}) is corrupt: output 'result.json'"
    assert line in err and f"moved it to {aside}; running it again from nothing" in err
    assert f"moved it to {aside}" in log_files(results, "smoke")[-1].read_text()
    # what reads runs globs results/cache only
    assert sorted(p.parent.name for p in (results / "cache").glob("*/DONE")).count(key) == 1

    (rdir / "curve.csv").unlink()  # a second time: the next free n
    summary, _, err = toy_reproduce(results, select=["roots"])
    assert ran(summary) == ["roots/count_x2_s1"] and (rdir / "curve.csv").exists()
    assert "listed in DONE is missing" in err and (aside.parent / f"{key}-2" / "result.json").exists()
    assert not (aside.parent / f"{key}-2" / "curve.csv").exists()
    assert snapshot(aside) == before


def test_an_interrupted_run_resumes_in_place_and_is_not_quarantined(tmp_path, toy_reproduce):
    results = tmp_path / "results"
    _, plan, _ = toy_reproduce(results, select=["roots"])
    key = keys_of(plan)["count_x1_s0"]
    rdir = run_dir(results, key)
    (rdir / DONE).unlink()
    (rdir / "ckpt").mkdir()
    state = {"step": 3, "values": json.loads((rdir / "result.json").read_text())["values"][:3]}
    (rdir / "ckpt" / "state.json").write_text(json.dumps(state))
    summary, _, err = toy_reproduce(results, select=["roots"])
    assert ran(summary) == ["roots/count_x1_s0"] and "moved it to" not in err
    assert "resumed at step 3" in (rdir / "run.log").read_text()
    assert not (results / QUARANTINE_DIR).exists()


def test_an_input_rebuilt_to_the_same_content_reruns_no_consumer(tmp_path, toy_reproduce):
    results = tmp_path / "results"
    summary, plan, _ = toy_reproduce(results)
    assert summary.ok
    keys = keys_of(plan)
    consumer_done = (run_dir(results, keys["sum_x1_s0"]) / DONE).read_bytes()
    report_done = (run_dir(results, keys["total"]) / DONE).read_bytes()
    (run_dir(results, keys["count_x1_s0"]) / "curve.csv").write_text("step,value\n")

    summary, _, err = toy_reproduce(results)
    assert summary.ok and ran(summary) == ["roots/count_x1_s0"]
    assert "stale" not in err and "11 runs, 10 already done, 1 run now" in err
    assert (run_dir(results, keys["sum_x1_s0"]) / DONE).read_bytes() == consumer_done
    assert (run_dir(results, keys["total"]) / DONE).read_bytes() == report_done
    assert sorted(p.name for p in (results / QUARANTINE_DIR).iterdir()) == [f"{keys['count_x1_s0']}-1"]


def test_an_input_rebuilt_with_different_content_reruns_its_consumers(tmp_path, toy_reproduce, monkeypatch):
    results = tmp_path / "results"
    summary, plan, _ = toy_reproduce(results, stages=chain_stages())
    assert summary.ok
    keys = keys_of(plan)
    assert (final(results, keys["b"]), final(results, keys["c"])) == (2.0, 6.0)
    d_done = (run_dir(results, keys["d"]) / DONE).read_bytes()

    # an identical rebuild of a (its timing file differs): nothing downstream reruns
    (run_dir(results, keys["a"]) / "result.json").write_text('{"final": 1.0} ')
    summary, _, err = toy_reproduce(results, stages=chain_stages())
    assert ran(summary) == ["first/a"] and "stale" not in err

    # a rebuilt to a different value: b, then c, are found stale as their inputs finish
    (run_dir(results, keys["a"]) / "result.json").write_text('{"final": 1.0} ')
    (run_dir(results, keys["e"]) / "result.json").write_text('{"final": 1.0} ')
    monkeypatch.setenv(VALUE_ENV, "5")
    summary, _, err = toy_reproduce(results, stages=chain_stages(), jobs=1)
    assert summary.ok and ran(summary) == ["first/a", "first/e", "last/c", "middle/b", "middle/d"]
    assert (final(results, keys["a"]), final(results, keys["b"]), final(results, keys["c"])) == (5.0, 10.0, 30.0)
    assert (
        f"middle/b ({keys['b']}) is stale: its input 'a' (first/a, {keys['a']}): it was rebuilt with "
        f"different content since this run used it; moved it to" in err
    )
    assert f"last/c ({keys['c']}) is stale: its input 'b'" in err
    q = results.resolve() / QUARANTINE_DIR
    assert json.loads((q / f"{keys['b']}-1" / "result.json").read_text())["final"] == 2.0
    assert json.loads((q / f"{keys['c']}-1" / "result.json").read_text())["final"] == 6.0
    assert (run_dir(results, keys["d"]) / DONE).read_bytes() != d_done
    assert "11 runs" not in err and "5 runs, 0 already done, 5 run now, 0 failed" in err
    assert all(s.state == "done" for s in plan_status(plan, results).values())


def test_status_and_reproduce_agree_on_a_stale_consumer(tmp_path, monkeypatch, capsys):
    from pipeline.cli import main

    results = tmp_path / "results"
    args = ["--profile", "smoke", *REGISTRY, "--results", str(results)]
    assert main(["reproduce", *args]) == 0
    plan = build_plan(ALL, get_profile("smoke"))
    keys = keys_of(plan)
    # a rebuilt on its own (--runs), to a different value: b and c are not in that plan
    (run_dir(results, keys["a"]) / DONE).unlink()
    monkeypatch.setenv(VALUE_ENV, "4")
    assert main(["reproduce", *args, "--runs", "first/a"]) == 0
    capsys.readouterr()

    quarantine = results / QUARANTINE_DIR
    assert main(["status", *args, "--verbose"]) == 0
    out = capsys.readouterr().out
    assert "5 runs: 4 done, 1 partial, 0 missing" in out
    stale = f"stale: its input 'a' (first/a, {keys['a']}): it was rebuilt with different content"
    assert f"partial  b  {keys['b']}" in out and stale in out
    assert f"1 corrupt or stale run(s): the next reproduce moves each to {results}/quarantine/" in out
    assert not quarantine.exists()  # status moves nothing
    assert plan_status(plan, results)[keys["b"]].reason.startswith(stale)

    assert main(["reproduce", *args]) == 0
    err = capsys.readouterr().err
    assert f"middle/b ({keys['b']}) is {stale}" in err and f"last/c ({keys['c']}) is stale" in err
    assert "5 runs, 3 already done, 2 run now" in err
    assert (final(results, keys["b"]), final(results, keys["c"])) == (8.0, 24.0)
    assert main(["status", *args]) == 0
    assert "5 runs: 5 done, 0 partial, 0 missing" in capsys.readouterr().out


def test_a_done_without_digests_is_read_and_not_stale(tmp_path, toy_reproduce):
    """A DONE written before digests (format 1): no run is quarantined for it; a consumer that
    runs now records its input's digest, computed on demand."""
    results = tmp_path / "results"
    _, plan, _ = toy_reproduce(results)
    keys = keys_of(plan)
    for key in plan.runs:
        done_path = run_dir(results, key) / DONE
        done = json.loads(done_path.read_text())
        done.pop("digest"), done.pop("inputs", None)
        done_path.write_text(json.dumps({**done, "format": 1}))
    assert all(s.state == "done" for s in plan_status(plan, results).values())
    summary, _, err = toy_reproduce(results)
    assert summary.ran == [] and "moved" not in err

    (run_dir(results, keys["sum_x1_s0"]) / DONE).unlink()
    summary, _, _ = toy_reproduce(results)
    assert ran(summary) == ["consumers/sum_x1_s0"]
    recorded = json.loads((run_dir(results, keys["sum_x1_s0"]) / DONE).read_text())["inputs"]
    assert recorded["root"]["key"] == keys["count_x1_s0"] and recorded["root"]["digest"].startswith("files:")
    assert all(s.state == "done" for s in plan_status(plan, results).values())


def test_a_failed_rebuild_blocks_what_reads_through_its_done_consumers(tmp_path, toy_reproduce, monkeypatch):
    results = tmp_path / "results"
    _, plan, _ = toy_reproduce(results, stages=chain_stages())
    keys = keys_of(plan)
    (run_dir(results, keys["a"]) / "result.json").write_text("{}")
    (run_dir(results, keys["c"]) / DONE).unlink()  # c to run; b done, but a is rebuilt first
    monkeypatch.setenv(VALUE_ENV, "not a number")  # a's rebuild fails
    summary, _, err = toy_reproduce(results, stages=chain_stages())
    assert [r.label for r in summary.failed] == ["first/a"]
    assert summary.blocked == [(keys["c"], "last/c", "first/a, upstream of it, failed")]
    assert "middle/b" not in " ".join(r.label for r in summary.ran)


@pytest.mark.parametrize("damage", ["unreadable_done", "extra"])
def test_status_says_why_and_reproduce_acts_on_the_same_reason(tmp_path, toy_reproduce, damage):
    results = tmp_path / "results"
    _, plan, _ = toy_reproduce(results, select=["roots"])
    key = keys_of(plan)["count_x1_s1"]
    rdir = run_dir(results, key)
    if damage == "extra":
        (rdir / "stray.txt").write_text("x")
    else:
        (rdir / DONE).write_text("{")
    reason = plan_status(plan, results)[key].reason
    assert reason.startswith("corrupt")
    _, _, err = toy_reproduce(results, select=["roots"])
    assert f"({key}) is {reason}; moved it to" in err
    assert (results / QUARANTINE_DIR / f"{key}-1" / DONE).exists()
