"""Rounds of one `execute`: a stage whose runs are read from what another stage of the same
command publishes (`Stage.plans_after`, as cross-play reads the exported policies) is planned
after that stage finished, so one command reaches the state a second leaves unchanged; an
after hook that cannot publish (`NotPublished`) fails an uncut command and is a note of a cut
one."""

from __future__ import annotations

import io
import json
from pathlib import Path

from pipeline.engine import Stage, build_plan, check_configs, execute, get_profile
from pipeline.engine.cache import write_atomic
from pipeline.engine.spec import NotPublished
from pipeline.engine.toy import COUNT, toy_stages


def checkpoint_graph(results: Path, fail_publish: bool = False) -> list[Stage]:
    """roots (toy) -> `publish`, whose after hook lists the roots' finals in
    <results>/published.json -> `reader`, one count run per listed final."""
    roots = toy_stages(steps=2)[0]
    listing = results / "published.json"

    def publish_after(ctx) -> None:
        if fail_publish:
            raise RuntimeError("cannot publish")
        finals = sorted(json.loads((rdir / "result.json").read_text())["final"] for _, rdir in ctx.runs)
        write_atomic(listing, json.dumps(finals))

    def reader_runs(profile) -> list:
        finals = json.loads(listing.read_text()) if listing.exists() else []
        return [
            reader.run(f"read_{i}", COUNT, {"steps": 1, "scale": v, "env_steps": 0, "tag": "read"}, 0)
            for i, v in enumerate(finals)
        ]

    publish = Stage("publish", "1", roots.runs, after=publish_after)
    reader = Stage("reader", "1", reader_runs, plans_after=("publish",))
    return [publish, reader]


def go(stages, results, only=None):
    plan = build_plan(stages, get_profile("smoke"), only=only)
    check_configs(plan)
    err = io.StringIO()
    summary = execute(plan, results, "local", 2, stream=err, tty=False)
    return summary, plan, err.getvalue()


def test_one_command_plans_a_stage_after_the_stage_it_reads(tmp_path, snapshot):
    results = tmp_path / "results"
    stages = checkpoint_graph(results)
    summary, plan, err = go(stages, results)
    assert summary.ok, err
    # planned before publish ran: no reader runs yet; planned again after it: one per root run
    assert len(plan.declared.get("reader", [])) == 0 and len(plan.runs) == 4
    assert summary.planned == 8 and len(summary.ran) == 8, err
    assert "reproduce (smoke): 8 runs, 0 already done, 8 run now, 0 failed" in err
    assert len(json.loads((results / "published.json").read_text())) == 4
    assert sorted(r.label for r in summary.ran if r.label.startswith("reader/")) == [
        f"reader/read_{i}" for i in range(4)
    ]

    def content() -> dict:
        return {rel: (size, digest) for rel, (size, _, digest) in snapshot(results).items() if digest != "dir"}

    before = content()
    again, plan2, err2 = go(stages, results)
    assert again.ok and again.ran == [] and again.planned == 8 and again.cached == 8, err2
    assert len(plan2.declared["reader"]) == 4  # the published listing is there now
    assert content() == before


def test_a_plan_cut_by_runs_is_one_round(tmp_path):
    results = tmp_path / "results"
    summary, _, err = go(checkpoint_graph(results), results, only=["publish/*"])
    assert summary.ok and summary.planned == 4, err
    assert "reader" not in err  # not planned again: a cut command runs what it planned


def test_a_stage_is_not_planned_after_a_stage_that_did_not_finish(tmp_path):
    results = tmp_path / "results"
    summary, _, err = go(checkpoint_graph(results, fail_publish=True), results)
    assert summary.exit_code == 1 and summary.planned == 4
    assert "error: stage publish: after() failed: RuntimeError: cannot publish" in err
    assert "error: stage reader: not planned: stage publish did not finish" in err


def test_not_published_fails_an_uncut_command_and_is_a_note_of_a_cut_one(tmp_path):
    roots = toy_stages(steps=2)[0]

    def refuse(ctx) -> None:
        raise NotPublished("tables not written: 1 of the stage's 4 runs are not done")

    stages = [Stage("roots", roots.code_version, roots.runs, after=refuse)]
    results = tmp_path / "results"
    summary, _, err = go(stages, results)
    assert summary.exit_code == 1
    assert "error: stage roots: tables not written: 1 of the stage's 4 runs are not done" in err
    cut, _, err = go(stages, results, only=["roots/count_x1_s0"])
    assert cut.exit_code == 0, err
    assert "roots: tables not written: 1 of the stage's 4 runs are not done" in err and "error:" not in err
