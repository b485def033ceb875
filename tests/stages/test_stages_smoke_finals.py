"""`python -m pipeline finals` over the session's smoke reproduce (tests/stages/conftest.py):
the table of every finished configuration, --check against published tables, --merge into
them. The commands run in this process (tests/cli_helpers.py)."""

from __future__ import annotations

import pandas as pd
from cli_helpers import cli

from pipeline.engine.walltime import host


def test_finals_lists_every_finished_configuration(smoke):
    results, _ = smoke
    before = pd.read_parquet(results / "runs.parquet")
    out = cli("finals", "--results", str(results), "--tables", "--profile", "smoke")
    assert out.returncode == 0, out.stderr[-2000:]
    # with every run finished, its tables are the figures stage's
    pd.testing.assert_frame_equal(pd.read_parquet(results / "runs.parquet"), before)
    finals = pd.read_csv(results / "tables" / "finals.csv")
    # 3 scales x (no obstacles: 3 learners + 3 ablations + 4 intervals; obstacles: 3 learners)
    # and 3 scales x 2 obstacle settings x 2 references
    assert len(finals) == 3 * (3 + 3 + 4 + 3) + 3 * 2 * 2
    assert set(finals["seeds"]) == {2}
    assert set(finals.loc[finals["variant"] != "reference", "env_steps"]) == {1000}
    assert "| 10v10 | yes | hmaddpg | default | 1,000 |" in out.stdout
    # another graph's runs are not these: a changed learner value leaves only the references
    other = cli("finals", "--results", str(results), "--profile", "smoke", "--set", "learner.tau=0.02")
    assert other.returncode == 0, other.stderr[-2000:]
    assert "| hmaddpg |" not in other.stdout and "| expert | reference |" in other.stdout


def test_finals_check_compares_the_cache_with_the_published_tables(smoke, tmp_path):
    results, _ = smoke
    same = cli("finals", "--results", str(results), "--profile", "smoke", "--check")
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
    other = cli("finals", "--results", str(results), "--profile", "smoke", "--check", "--against", str(tmp_path))
    assert other.returncode == 1, other.stderr[-2000:]
    assert "1 differ, 1 not published" in other.stdout
    assert f"({runs.loc[changed, 'run_key']}): kills at 1,000 env steps" in other.stdout
    # bit for bit fails in one cell: its verdict over seeds, with the test's margin and level,
    # and the host every rerun ran on (its spec.json)
    assert f"rerun on: {host()} ({3 * 2 * 17} runs)" in other.stdout
    assert "TOST: margin 0.10, alpha 0.05" in other.stdout
    r = runs.loc[changed]
    cell = [line for line in other.stdout.splitlines() if line.startswith(f"  maddpg {r.scale}v{r.scale} ")]
    assert len(cell) == 1 and "rerun 2 seeds" in cell[0] and "published 2 seeds" in cell[0], other.stdout
    assert cell[0].endswith(("agrees within 0.10", "too few seeds to tell")), cell  # equal win rates
    assert "difference +0.000" in cell[0]
    assert not (tmp_path / "tables").exists()  # --check writes nothing
    missing = cli(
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
    baselines = runs[runs["stage"] == "baselines"]
    one_run = baselines[baselines["run_key"] == baselines["run_key"].iloc[0]]
    extra = one_run.assign(run_key="0123456789abcdef", seed=7)
    runs[runs["stage"] == "baselines"].pipe(lambda df: pd.concat([df, extra])).to_parquet(part / "runs.parquet")
    refs.iloc[:2].to_parquet(part / "references.parquet")
    out = cli("finals", "--results", str(part), "--profile", "smoke", "--tables", "--merge")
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
    refused = cli("finals", "--results", str(part), "--profile", "smoke", "--tables", "--merge")
    assert refused.returncode != 0 and "1 finished run(s) differ" in refused.stderr
    assert bad.loc[bad.index[0], "run_key"] in refused.stderr
    assert ((part / "runs.parquet").read_bytes(), (part / "references.parquet").read_bytes()) == before
    lonely = cli("finals", "--results", str(part), "--profile", "smoke", "--merge")
    assert lonely.returncode != 0 and "--merge is an option of --tables" in lonely.stderr
