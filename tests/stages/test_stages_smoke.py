"""`make reproduce PROFILE=smoke` end to end on the real learners (what CI runs): every stage,
every figure, Table 1, a recording per stage; a second reproduce is all cache hits, and
`python -m pipeline figures` regenerates the figures byte for byte from results/ alone."""

from __future__ import annotations

import hashlib
import subprocess
import sys
from pathlib import Path

import pandas as pd
import pytest

from pipeline.analysis import crashes
from pipeline.cli import crashes as cli_crashes
from pipeline.cli import main
from pipeline.training import collectors

REPO = Path(__file__).resolve().parents[2]
FIGURES = [f"fig{k}" for k in range(3, 10)]
TRAINING_STAGES = ["pretrain_skills", "train_high", "baselines", "obstacles", "ablations", "interval_sweep"]


def pipeline(*args: str, timeout: float = 600) -> subprocess.CompletedProcess:
    # the command the Makefile's `reproduce` / `figures` targets run
    return subprocess.run(
        [sys.executable, "-m", "pipeline", *args],
        cwd=REPO,
        capture_output=True,
        text=True,
        timeout=timeout,
        env={**__import__("os").environ, "MPLBACKEND": "Agg"},
    )


def digest(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


@pytest.fixture(scope="module")
def smoke(tmp_path_factory):
    results = tmp_path_factory.mktemp("smoke") / "results"
    first = pipeline("reproduce", "--profile", "smoke", "--results", str(results), "--jobs", "2")
    assert first.returncode == 0, first.stderr[-3000:]
    return results, first


def test_smoke_runs_every_stage(smoke):
    results, first = smoke
    assert "reproduce (smoke): 105 runs, 0 already done, 105 run now, 0 failed" in first.stderr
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
    # 0, 1000, 2000 env steps: the smoke budget's evaluation grid (pipeline.report.table.grid_steps)
    assert sorted(runs["env_steps"].unique()) == [0, 1000, 2000]
    refs = pd.read_parquet(results / "references.parquet")
    assert len(refs) == 2 * 3 * 2 * 2  # policies x scales x obstacles x seeds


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


def test_second_reproduce_is_all_cache_hits_and_figures_regenerate_identically(smoke):
    results, _ = smoke
    before = {p.name: digest(p) for p in sorted((results / "figures").glob("*"))}
    second = pipeline("reproduce", "--profile", "smoke", "--results", str(results), "--jobs", "2")
    assert second.returncode == 0, second.stderr[-2000:]
    assert "105 runs, 105 already done, 0 run now, 0 failed" in second.stderr
    again = pipeline("figures", "--results", str(results))
    assert again.returncode == 0, again.stderr[-2000:]
    assert {p.name: digest(p) for p in sorted((results / "figures").glob("*"))} == before
    status = pipeline("status", "--profile", "smoke", "--results", str(results))
    assert "105 runs: 105 done, 0 partial, 0 missing" in status.stdout + status.stderr


def test_figures_regenerate_from_the_published_results_alone(smoke, tmp_path):
    """What a fresh clone has: the tables and the published recordings, no cache."""
    import shutil

    results, _ = smoke
    clone = tmp_path / "results"
    clone.mkdir()
    for name in ("runs.parquet", "references.parquet"):
        shutil.copy(results / name, clone / name)
    shutil.copytree(results / "recordings" / "figures", clone / "recordings" / "figures")
    out = pipeline("figures", "--results", str(clone))
    assert out.returncode == 0 and "warning" not in out.stderr, out.stderr[-2000:]
    for path in sorted((results / "figures").glob("*")):
        assert digest(clone / "figures" / path.name) == digest(path), path.name
    for name in ("table1.csv", "table1.md", "aggregate.csv", "aggregate.md"):
        assert digest(clone / "tables" / name) == digest(results / "tables" / name), name


def test_finals_lists_every_finished_configuration(smoke):
    results, _ = smoke
    before = pd.read_parquet(results / "runs.parquet")
    out = pipeline("finals", "--results", str(results), "--tables", "--profile", "smoke")
    assert out.returncode == 0, out.stderr[-2000:]
    # with every run finished, its tables are the figures stage's
    pd.testing.assert_frame_equal(pd.read_parquet(results / "runs.parquet"), before)
    finals = pd.read_csv(results / "tables" / "finals.csv")
    # 3 scales x (no obstacles: 3 learners + 3 ablations + 4 intervals; obstacles: 3 learners)
    # and 3 scales x 2 obstacle settings x 2 references
    assert len(finals) == 3 * (3 + 3 + 4 + 3) + 3 * 2 * 2
    assert set(finals["seeds"]) == {2}
    assert set(finals.loc[finals["variant"] != "reference", "env_steps"]) == {2000}
    assert "| 10v10 | yes | hmaddpg | default | 2,000 |" in out.stdout
    # another graph's runs are not these: a changed learner value leaves only the references
    other = pipeline("finals", "--results", str(results), "--profile", "smoke", "--set", "learner.tau=0.02")
    assert other.returncode == 0, other.stderr[-2000:]
    assert "| hmaddpg |" not in other.stdout and "| expert | reference |" in other.stdout


def test_finals_check_compares_the_cache_with_the_published_tables(smoke, tmp_path):
    results, _ = smoke
    same = pipeline("finals", "--results", str(results), "--profile", "smoke", "--check")
    assert same.returncode == 0, same.stderr[-2000:]
    # every learner and reference run of the graph, once: 3 scales x 2 seeds x (13 + 4)
    assert (
        f"{3 * 2 * 17} finished runs against {results}: {3 * 2 * 17} identical, 0 differ, 0 not published"
        in same.stdout
    )
    # one evaluation changed, one reference left out: named, and the check fails
    runs = pd.read_parquet(results / "runs.parquet")
    changed = runs.index[(runs["algorithm"] == "maddpg") & (runs["env_steps"] == 1000)][0]
    runs.loc[changed, "kills"] += 0.01
    runs.to_parquet(tmp_path / "runs.parquet")
    refs = pd.read_parquet(results / "references.parquet")
    refs.iloc[1:].to_parquet(tmp_path / "references.parquet")
    other = pipeline("finals", "--results", str(results), "--profile", "smoke", "--check", "--against", str(tmp_path))
    assert other.returncode == 1, other.stderr[-2000:]
    assert "1 differ, 1 not published" in other.stdout
    assert f"({runs.loc[changed, 'run_key']}): kills at 1,000 env steps" in other.stdout
    assert not (tmp_path / "tables").exists()  # --check writes nothing
    missing = pipeline(
        "finals", "--results", str(results), "--profile", "smoke", "--check", "--against", str(tmp_path / "nowhere")
    )
    assert (
        missing.returncode == 2
        and missing.stderr.strip() == f"error: --against {tmp_path / 'nowhere'}: not a directory"
    )


def test_finals_merge_adds_finished_runs_to_the_published_tables(smoke, tmp_path):
    """A part of the graph published by an earlier session stays; the finished runs are added."""
    results, _ = smoke
    runs = pd.read_parquet(results / "runs.parquet")
    refs = pd.read_parquet(results / "references.parquet")
    part = tmp_path / "results"
    part.mkdir()
    (part / "cache").symlink_to(results / "cache")
    # published: the runs of another run key set (here the copy keeps the baselines' rows only,
    # with a fake run that no cache holds); the cache then adds everything else
    extra = runs[runs["stage"] == "baselines"].head(3).assign(run_key="0123456789abcdef", seed=7)
    runs[runs["stage"] == "baselines"].pipe(lambda df: pd.concat([df, extra])).to_parquet(part / "runs.parquet")
    refs.iloc[:2].to_parquet(part / "references.parquet")
    out = pipeline("finals", "--results", str(part), "--profile", "smoke", "--tables", "--merge")
    assert out.returncode == 0, out.stderr[-2000:]
    merged = pd.read_parquet(part / "runs.parquet")
    assert set(merged["run_key"]) == set(runs["run_key"]) | {"0123456789abcdef"}
    pd.testing.assert_frame_equal(merged[merged["run_key"] != "0123456789abcdef"].reset_index(drop=True), runs)
    pd.testing.assert_frame_equal(pd.read_parquet(part / "references.parquet"), refs)
    # a published run that its rerun contradicts: one error naming it, nothing written
    bad = runs.copy()
    bad.loc[bad.index[0], "kills"] += 0.01
    bad.to_parquet(part / "runs.parquet")
    before = (part / "runs.parquet").read_bytes(), (part / "references.parquet").read_bytes()
    refused = pipeline("finals", "--results", str(part), "--profile", "smoke", "--tables", "--merge")
    assert refused.returncode != 0 and "1 finished run(s) differ" in refused.stderr
    assert bad.loc[bad.index[0], "run_key"] in refused.stderr
    assert ((part / "runs.parquet").read_bytes(), (part / "references.parquet").read_bytes()) == before
    lonely = pipeline("finals", "--results", str(part), "--profile", "smoke", "--merge")
    assert lonely.returncode != 0 and "--merge is an option of --tables" in lonely.stderr


def test_crashes_replays_every_obstacle_run_to_its_last_evaluation(smoke, monkeypatch):
    results, _ = smoke
    out = pipeline("crashes", "--results", str(results), "--profile", "smoke")
    assert out.returncode == 0, out.stderr[-2000:]
    table = pd.read_csv(results / "tables" / "crashes.csv")
    # 3 scales x 2 seeds x (3 learners + 2 references over 2 low levels), each replayed to
    # exactly its recorded evaluation (or an error)
    assert len(table) == 3 * 2 * (3 + 2 * 2)
    assert set(table["algorithm"]) == {
        "hmaddpg",
        "maddpg",
        "iddpg",
        "expert",
        "random",
        "expert (scripted low level)",
        "random (scripted low level)",
    }
    df = table[table["algorithm"].isin(["hmaddpg", "maddpg", "iddpg"])]
    runs = pd.read_parquet(results / "runs.parquet")
    last = runs.sort_values("env_steps").groupby("run_key").last()
    assert (df["win_rate"].to_numpy() == last.loc[df["run_key"], "win_rate"].to_numpy()).all()
    refs = pd.read_parquet(results / "references.parquet")
    expert = table[table["algorithm"] == "expert"].merge(refs, on="run_key", suffixes=("", "_recorded"))
    assert len(expert) == 6 and (expert["win_rate"] == expert["win_rate_recorded"]).all()
    assert (table["red_crashed"] <= table["red_lost"]).all() and (table["blue_crashed"] <= table["blue_lost"]).all()
    assert "| 10v10 | hmaddpg | 2 |" in out.stdout
    # --merge keeps a published row of a run this cache does not hold, and replaces the others.
    # The command runs in-process with its replays answered by the table just replayed: the
    # replays are checked above, the merge is what is checked here (half a minute saved).
    published = table.iloc[:1].assign(run_key="0123456789abcdef", seed=7, win_rate=0.5)
    pd.concat([published, table.assign(win_rate=0.25)]).to_csv(results / "tables" / "crashes.csv", index=False)
    monkeypatch.setattr(cli_crashes, "crash_table", lambda *_: table)
    assert main(["crashes", "--results", str(results), "--profile", "smoke", "--merge"]) == 0
    merged = pd.read_csv(results / "tables" / "crashes.csv")
    assert len(merged) == len(table) + 1
    assert merged.loc[merged["run_key"] == "0123456789abcdef", "win_rate"].tolist() == [0.5]
    pd.testing.assert_frame_equal(merged[merged["run_key"] != "0123456789abcdef"].reset_index(drop=True), table)

    # a replay that does not reproduce the last evaluation is refused, naming the run
    run_dir = results / "cache" / df.loc[df["algorithm"] == "maddpg", "run_key"].iloc[0]
    real = collectors.play
    monkeypatch.setattr(collectors, "play", lambda *a, **k: {**real(*a, **k), "win_rate": -1.0})
    with pytest.raises(ValueError, match=f"{run_dir.name}.*last evaluation"):
        crashes.replay(run_dir)


def test_masking_counts_the_unavailable_macros_each_run_wants(smoke):
    results, _ = smoke
    out = pipeline("masking", "--results", str(results), "--profile", "smoke")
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
