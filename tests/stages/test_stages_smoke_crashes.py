"""`python -m pipeline crashes` over the session's smoke reproduce (tests/stages/conftest.py):
every obstacle run replayed to its last evaluation. The command runs in this process
(tests/cli_helpers.py)."""

from __future__ import annotations

import pandas as pd
import pytest
from cli_helpers import cli

from pipeline.analysis import crashes
from pipeline.cli import main
from pipeline.training import collectors


def test_crashes_replays_every_obstacle_run_to_its_last_evaluation(smoke, monkeypatch):
    results, _ = smoke
    out = cli("crashes", "--results", str(results), "--profile", "smoke")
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
    monkeypatch.setattr(crashes, "crash_table", lambda *_: table)  # `crashes` imports it as it runs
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
