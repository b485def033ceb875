"""`make reproduce PROFILE=smoke` end to end on the real learners (what CI runs): every stage,
every figure, Table 1, a recording per stage; a second reproduce is all cache hits, and
`python -m pipeline figures` regenerates the figures byte for byte from results/ alone.

The reproduce is built once per session (tests/stages/conftest.py) and shared with
test_stages_smoke_finals.py and test_stages_smoke_crashes.py, each file on a copy of it; the
commands after it run in this process (tests/cli_helpers.py) but `figures` once as a subprocess."""

from __future__ import annotations

import hashlib
import json
import os
import shutil
from pathlib import Path

import pandas as pd
from cli_helpers import cli, pipeline

from pipeline.engine.walltime import host

FIGURES = [f"fig{k}" for k in range(3, 10)]
TRAINING_STAGES = ["pretrain_skills", "train_high", "baselines", "obstacles", "ablations", "interval_sweep"]


def digest(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def test_smoke_runs_every_stage(smoke):
    results, first = smoke
    # one pass: cross-play is planned once the policies stage has exported the smoke policies
    assert "reproduce (smoke): 225 runs, 0 already done, 225 run now, 0 failed" in first
    runs = pd.read_parquet(results / "runs.parquet")
    seen = set(map(tuple, runs[["stage", "algorithm", "obstacles", "variant"]].drop_duplicates().to_numpy()))
    assert {
        ("train_high", "hmaddpg", False, "default"),
        ("baselines", "maddpg", False, "default"),
        ("baselines", "iddpg", False, "default"),
        ("obstacles", "hmaddpg", True, "default"),
        ("ablations", "hmaddpg", False, "no_action_mask"),
        ("ablations", "hmaddpg", False, "concat_obs"),
        ("interval_sweep", "hmaddpg", False, "interval_1"),
    } <= seen
    assert sorted(runs["scale"].unique()) == [3, 5, 10] and sorted(runs["seed"].unique()) == [0, 1]
    # 0 and 1000 env steps: the smoke budget's evaluation grid (pipeline.report.table.grid_steps)
    assert sorted(runs["env_steps"].unique()) == [0, 1000]
    refs = pd.read_parquet(results / "references.parquet")
    assert len(refs) == 2 * 3 * 2 * 2  # policies x scales x obstacles x seeds
    # every learner run exported (policies), and cross-play of those (the store follows
    # --results): per scale and obstacle setting, 14 red teams (6 policies, 4 macro references
    # over the 2 seeds' skills, 2 over the scripted low level, 2 scripted) in 9 rows of seeds
    # against the 8 scripted panel members and the 6 policies flying blue
    assert len(list((results / "policies").rglob("policy.pt"))) == 36
    assert sum("start crossplay/" in line for line in first.splitlines()) == 3 * 2 * 14
    assert len(pd.read_csv(results / "tables" / "crossplay.csv")) == 3 * 2 * 9 * (8 + 6)
    # each of those pairs played once and kept in the cache's memo (pipeline.engine.memo)
    assert len(list((results / "cache" / ".memo" / "crossplay").rglob("*.json"))) == 3 * 2 * 14 * (8 + 6)
    assert (results / "profile.json").read_text() == '{"profile": "smoke"}\n'
    hosts = {json.loads(p.read_text())["host"] for p in (results / "cache").glob("*/spec.json")}
    assert hosts == {host()}  # each run names the host it ran on, outside its key


def test_smoke_writes_every_figure_table_and_recording(smoke):
    results, _ = smoke
    for name in FIGURES:
        assert (results / "figures" / f"{name}.png").stat().st_size > 10_000, name
        assert (results / "figures" / f"{name}.csv").stat().st_size > 0, name
    table1 = pd.read_csv(results / "tables" / "table1.csv")
    assert list(table1.columns) == [
        "scale",
        "obstacles",
        "algorithm",
        "win_rate_mean",
        "ci95_low",
        "ci95_high",
        "seeds",
        "paper_win_rate",
    ]
    assert len(table1) == 3 * 2 * 5 and set(table1["seeds"]) == {2}
    for name in ("table1.md", "aggregate.csv", "aggregate.md", "skill_quality.csv"):
        assert (results / "tables" / name).stat().st_size > 0, name
    for stage in TRAINING_STAGES + ["figures"]:
        assert list((results / "recordings" / stage).glob("*.rrd")), stage


def test_the_recordings_carry_the_macro_labels(smoke):
    from pipeline.hierarchy import MACRO_NAMES
    from pipeline.record import read

    results, _ = smoke
    for path, agent in (
        (results / "recordings" / "train_high" / "hmaddpg_3v3_s0.rrd", 0),
        (results / "recordings" / "obstacles" / "expert_10v10_obstacles_s1.rrd", 9),
    ):
        labels = read.column(path, f"labels/red_{agent}", "TextLog:text")
        assert labels and labels[0][0] == 0, path
        assert all(text[0] in MACRO_NAMES for _, text in labels), labels[:5]


def contents(results: Path) -> dict[str, str]:
    """sha256 of every file under `results` (a link: its target), whatever its mtime."""
    return {
        p.relative_to(results).as_posix(): f"link:{os.readlink(p)}" if p.is_symlink() else digest(p)
        for p in sorted(results.rglob("*"))
        if p.is_symlink() or p.is_file()
    }


def test_second_reproduce_is_all_cache_hits_and_figures_regenerate_identically(smoke):
    results, _ = smoke
    before = {p.name: digest(p) for p in sorted((results / "figures").glob("*"))}
    everything = contents(results)
    second = cli("reproduce", "--profile", "smoke", "--results", str(results), "--jobs", "2")
    assert second.returncode == 0, second.stderr[-2000:]
    assert "225 runs, 225 already done, 0 run now, 0 failed" in second.stderr
    # the state one pass reached: no file changes, every figure its hooks drew again byte for
    # byte (the `figures` command draws them the same: the next test)
    assert contents(results) == everything
    assert {name: digest(results / "figures" / name) for name in before} == before
    status = cli("status", "--profile", "smoke", "--results", str(results))
    assert "225 runs: 225 done, 0 partial, 0 missing" in status.stdout + status.stderr


def test_a_reproduce_cut_by_runs_publishes_whole_crossplay_settings_only(smoke, tmp_path):
    results, _ = smoke
    tables = sorted((results / "tables").glob("crossplay*.csv"))
    before = {p.name: digest(p) for p in tables}
    one = ("reproduce", "--profile", "smoke", "--results", str(results), "--stages", "crossplay")
    out = cli(*one, "--runs", "crossplay/heuristic_3v3")
    assert out.returncode == 0, out.stderr[-2000:]
    assert {p.name: digest(p) for p in tables} == before  # the other runs read from the cache, not left out
    # a run the cache has lost: its setting keeps its published rows rather than lose the run's,
    # the whole settings are written again from the cache (the same bytes)
    lost = (results / "runs" / "smoke" / "crossplay" / "pursuit_5v5").resolve()
    lost.rename(tmp_path / lost.name)
    try:
        out = cli(*one, "--runs", "crossplay/heuristic_3v3")
    finally:
        (tmp_path / lost.name).rename(lost)
    assert out.returncode == 0, out.stderr[-2000:]
    assert (
        "crossplay: published 3v3, 3v3_obstacles, 5v5_obstacles, 10v10, 10v10_obstacles; kept as published: 5v5 (1 of 14 runs not done (pursuit_5v5))"
        in out.stderr
    )
    assert {p.name: digest(p) for p in tables} == before


def test_figures_regenerate_from_the_published_results_alone(smoke, tmp_path):
    """What a fresh clone has: the tables and the published recordings, no cache."""

    results, _ = smoke
    clone = tmp_path / "results"
    clone.mkdir()
    for name in ("runs.parquet", "references.parquet", "tables/crossplay.csv", "tables/crossplay_seeds.csv"):
        (clone / name).parent.mkdir(exist_ok=True)
        shutil.copy(results / name, clone / name)
    shutil.copytree(results / "recordings" / "figures", clone / "recordings" / "figures")
    out = pipeline("figures", "--results", str(clone))  # the Makefile's `figures` target, as the user runs it
    assert out.returncode == 0 and "warning" not in out.stderr, out.stderr[-2000:]
    for path in sorted((results / "figures").glob("*")):
        assert digest(clone / "figures" / path.name) == digest(path), path.name
    for name in ("table1.csv", "table1.md", "aggregate.csv", "aggregate.md"):
        assert digest(clone / "tables" / name) == digest(results / "tables" / name), name


def test_masking_counts_the_unavailable_macros_each_run_wants(smoke):
    results, _ = smoke
    out = cli("masking", "--results", str(results), "--profile", "smoke")
    assert out.returncode == 0, out.stderr[-2000:]
    table = pd.read_csv(results / "tables" / "masking.csv")
    # train_high and the 3 ablations, 3 scales x 2 seeds, no interval-sweep or obstacle run
    assert len(table) == 4 * 3 * 2
    assert set(table["variant"]) == {"default", "no_action_mask", "no_death_mask", "concat_obs"}
    runs = pd.read_parquet(results / "runs.parquet")
    last = runs.sort_values("env_steps").groupby("run_key").last()
    assert (table["win_rate"].to_numpy() == last.loc[table["run_key"], "win_rate"].to_numpy()).all()
    masked = table[table["variant"] != "no_action_mask"]
    unmasked = table[table["variant"] == "no_action_mask"]
    # the mask never lets an unavailable macro through; without it the greedy pick is the argmax
    assert (masked["picks_unavailable"] == 0).all()
    assert (unmasked["picks_unavailable"] == unmasked["wants_unavailable"]).all()
    # barely trained actors want Fire, Chase or Escape where they are not available; Cruise always is
    assert (table["wants_unavailable"] > 0).any() and (table["wants_unavailable/cruise"] == 0).all()
    parts = table[[f"wants_unavailable/{m}" for m in ("chase", "escape", "fire", "support")]].sum(axis=1)
    assert (parts - table["wants_unavailable"]).abs().max() < 1e-3  # 4-decimal CSV
    assert (table["available/cruise"] == 1).all() and (table["decisions"] > 0).all()
    assert "| 10v10 | no_action_mask | 2 |" in out.stdout
