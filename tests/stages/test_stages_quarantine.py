"""Trustworthy runs on the real learners (smoke budgets, a handful of runs): a done run whose
files were changed is moved to results/quarantine/ and rebuilt from nothing, never blessed
again; its consumers rerun only when the rebuild differs in what they read (the digests of
stages/runs.py).

The graph: skills_s0, maddpg_3v3_s0, hmaddpg_3v3_s0 (flies skills_s0),
expert_3v3_obstacles_s0 (over skills_s0) and a collect run over all four (the figures
stage's run function, as a stage of its own here so the graph stays small). Its four training
runs are taken from the session's smoke reproduce (tests/stages/conftest.py), the collect run
is built once here; each test works on a copy."""

from __future__ import annotations

import io
import json
import shutil
from pathlib import Path

import pandas as pd
import pytest
from cli_helpers import cli

from pipeline.engine import Stage, build_plan, check_configs, execute, get_profile, load_stages, plan_status
from pipeline.engine.cache import DONE, QUARANTINE_DIR, inspect, run_dir
from stages import baselines, obstacles, pretrain_skills, train_high
from stages import runs as run_fns
from stages._common import COLLECT

TIMING = ["wall_time_s", "update_time_s"]  # the learner table's timing columns


def mini_stages() -> list[Stage]:
    def collect_runs(profile):
        inputs = {
            "skills": pretrain_skills.skills_run(profile, 0),
            "maddpg": baselines.baseline_run(baselines.STAGE, profile, "maddpg", 3, 0, obstacles=False),
            "hmaddpg": train_high.hmaddpg_run(profile, 3, 0),
            "expert": train_high.reference_run(obstacles.STAGE, profile, "expert", 3, 0, obstacles=True),
        }
        return [
            mini.run(
                "collect", COLLECT, profile.apply({"tables": ["runs.parquet", "references.parquet"]}), 0, inputs=inputs
            )
        ]

    mini = Stage("mini", "1", collect_runs)
    return [*load_stages("stages"), mini]


def go(results: Path):
    plan = build_plan(mini_stages(), get_profile("smoke"), only=["mini/collect"])
    check_configs(plan)
    err = io.StringIO()
    summary = execute(plan, results, "local", 2, stream=err, tty=False)
    return summary, plan, err.getvalue()


def keys_of(plan) -> dict[str, str]:
    return {spec.name: key for key, spec in plan.runs.items()}


def ran(summary) -> list[str]:
    return sorted(r.label for r in summary.ran)


LEARNERS = ["baselines/maddpg_3v3_s0", "train_high/hmaddpg_3v3_s0", "obstacles/expert_3v3_obstacles_s0"]


def status(results: Path) -> str:
    """`python -m pipeline status --verbose` of the graph's four training runs (the registry has no mini stage)."""
    out = cli("status", "--profile", "smoke", "--results", str(results), "--runs", *LEARNERS, "--verbose")
    assert out.returncode == 0, out.stderr[-2000:]
    return out.stdout


def line_of(out: str, name: str) -> str:
    return next(line for line in out.splitlines() if f" {name} " in line)


@pytest.fixture(scope="module")
def built(tmp_path_factory, smoke_build):
    """The graph's four training runs are the session's smoke reproduce's (same profile, same
    keys): copied from it, the collect run runs here."""
    results = tmp_path_factory.mktemp("mini") / "results"
    plan = build_plan(mini_stages(), get_profile("smoke"), only=["mini/collect"])
    smoke_cache = smoke_build[0] / "cache"
    shared = [key for key in plan.runs if (smoke_cache / key).is_dir()]
    for key in shared:
        shutil.copytree(smoke_cache / key, run_dir(results, key), symlinks=True)
    summary, plan, err = go(results)
    assert summary.ok and len(summary.ran) + len(shared) == 5, err[-3000:]
    assert len(shared) == 4 and ran(summary) == ["mini/collect"]
    return results, plan


@pytest.fixture
def results(built, tmp_path):
    src, plan = built
    dst = tmp_path / "results"
    shutil.copytree(src, dst, symlinks=True)
    return dst, plan


def test_a_tampered_eval_table_is_rebuilt_and_its_value_comes_back(results):
    results, plan = results
    keys = keys_of(plan)
    key = keys["maddpg_3v3_s0"]
    rdir = run_dir(results, key)
    original = pd.read_parquet(rdir / "eval.parquet")
    collected = pd.read_parquet(run_dir(results, keys["collect"]) / "runs.parquet")
    # the user's edit: a win rate of 1.0, the rates still summing to 1
    table = original.copy()
    table[["win_rate", "draw_rate", "loss_rate"]] = [1.0, 0.0, 0.0]
    table.to_parquet(rdir / "eval.parquet", index=False)

    shown = status(results)
    line = line_of(shown, "maddpg_3v3_s0")
    assert line.split()[0] == "partial" and key in line and "corrupt: output 'eval.parquet'" in line
    assert "4 runs: 3 done, 1 partial, 0 missing" in shown
    assert plan_status(plan, results)[key].reason in line  # what reproduce acts on

    summary, _, err = go(results)
    assert summary.ok and ran(summary) == ["baselines/maddpg_3v3_s0"], err[-3000:]
    aside = results.resolve() / QUARANTINE_DIR / f"{key}-1"
    assert f"baselines/maddpg_3v3_s0 ({key}) is corrupt: output 'eval.parquet'" in err
    assert f"moved it to {aside}; running it again from nothing" in err
    # rebuilt from nothing: the original evaluations are back, bit for bit (timings aside)
    rebuilt = pd.read_parquet(rdir / "eval.parquet")
    pd.testing.assert_frame_equal(rebuilt.drop(columns=TIMING), original.drop(columns=TIMING))
    assert (rebuilt["win_rate"] != 1.0).any()
    # the tampered folder, intact; the collect run read the same content and is not rerun
    assert (pd.read_parquet(aside / "eval.parquet")["win_rate"] == 1.0).all()
    assert (aside / DONE).exists() and (aside / "final.pt").exists()
    pd.testing.assert_frame_equal(pd.read_parquet(run_dir(results, keys["collect"]) / "runs.parquet"), collected)
    assert "4 runs: 4 done, 0 partial, 0 missing" in status(results)


def test_a_deleted_recording_is_rebuilt_not_reblessed(results):
    results, plan = results
    key = keys_of(plan)["maddpg_3v3_s0"]
    rdir = run_dir(results, key)
    (rdir / "eval_episode.rrd").unlink()
    assert "listed in DONE is missing" in inspect(rdir).reason
    summary, _, err = go(results)
    assert ran(summary) == ["baselines/maddpg_3v3_s0"] and "is corrupt" in err
    assert (rdir / "eval_episode.rrd").stat().st_size > 0
    assert "eval_episode.rrd" in json.loads((rdir / DONE).read_text())["files"]
    assert inspect(rdir).state == "done"
    aside = results / QUARANTINE_DIR / f"{key}-1"
    assert (aside / "eval.parquet").exists() and not (aside / "eval_episode.rrd").exists()


def test_a_tampered_skills_file_is_rebuilt_and_its_consumers_are_not_rerun(results):
    results, plan = results
    keys = keys_of(plan)
    key = keys["skills_s0"]
    path = run_dir(results, key) / run_fns.SKILLS_FILE
    data = bytearray(path.read_bytes())
    data[len(data) // 2] ^= 0xFF
    path.write_bytes(bytes(data))
    consumers = {
        name: (run_dir(results, keys[name]) / DONE).read_bytes()
        for name in ("hmaddpg_3v3_s0", "expert_3v3_obstacles_s0", "collect")
    }

    summary, _, err = go(results)
    assert summary.ok and ran(summary) == ["pretrain_skills/skills_s0"], err[-3000:]
    assert f"({key}) is corrupt: output 'skills.pt' does not match its checksum" in err
    assert (results / QUARANTINE_DIR / f"{key}-1" / run_fns.SKILLS_FILE).read_bytes() == bytes(data)
    # a fresh pretraining: skills.pt's bytes differ (its wall time), the skills do not
    assert path.read_bytes() != bytes(data)
    assert all((run_dir(results, keys[name]) / DONE).read_bytes() == done for name, done in consumers.items())
    assert all(s.state == "done" for s in plan_status(plan, results).values())
    summary, _, _ = go(results)
    assert summary.ran == []


def test_a_consumer_of_a_learner_rebuilt_differently_reruns(results):
    """A learner run done again with other numbers (here: its table changed and DONE written
    anew by the engine, as a rebuild on another machine would leave it): collect is stale in
    status and in reproduce, and is rebuilt from the learner's new table."""
    from pipeline.engine import cache

    results, plan = results
    keys = keys_of(plan)
    key = keys["maddpg_3v3_s0"]
    rdir = run_dir(results, key)
    done = json.loads((rdir / DONE).read_text())
    assert done["digest"].startswith("train_learner/1:")
    recorded = json.loads((run_dir(results, keys["collect"]) / DONE).read_text())["inputs"]["maddpg"]
    assert recorded["key"] == key and recorded["digest"] == done["digest"]
    table = pd.read_parquet(rdir / "eval.parquet")
    table.loc[table.index[-1], ["win_rate", "draw_rate", "loss_rate"]] = [0.75, 0.25, 0.0]
    table.to_parquet(rdir / "eval.parquet", index=False)
    assert cache.finish(rdir, key, 1.0)["digest"] != done["digest"]
    state = plan_status(plan, results)[keys["collect"]]
    assert state.state == "partial" and state.reason.startswith(
        f"stale: its input 'maddpg' (baselines/maddpg_3v3_s0, {key})"
    )

    summary, _, err = go(results)
    assert ran(summary) == ["mini/collect"] and f"mini/collect ({keys['collect']}) is {state.reason}" in err
    collected = pd.read_parquet(run_dir(results, keys["collect"]) / "runs.parquet")
    last = collected[(collected["run_key"] == key)].sort_values("env_steps").iloc[-1]
    assert last["win_rate"] == 0.75
    assert all(s.state == "done" for s in plan_status(plan, results).values())


def test_timing_columns_are_not_part_of_a_learners_digest(results):
    results, plan = results
    key = keys_of(plan)["maddpg_3v3_s0"]
    rdir = run_dir(results, key)
    before = run_fns.train_learner.digest(rdir)
    table = pd.read_parquet(rdir / "eval.parquet")
    table[TIMING] = table[TIMING] * 2 + 1
    table.to_parquet(rdir / "eval.parquet", index=False)
    assert run_fns.train_learner.digest(rdir) == before
    table.loc[0, "kills"] += 1
    table.to_parquet(rdir / "eval.parquet", index=False)
    assert run_fns.train_learner.digest(rdir) != before
