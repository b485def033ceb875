"""`finals --check`'s verdict per cell where a rerun differs bit for bit (another CPU): planted
published and rerun tables, one cell drawn from the same distribution ("agrees"), one shifted
by 0.3 ("differs"), one with a single rerun seed ("too few seeds to tell")."""

from __future__ import annotations

import numpy as np
import pandas as pd

from pipeline.analysis.finals import compare_tables, verdict_summary, verdicts
from pipeline.report.io import write_parquet
from pipeline.report.table import empty_references, validate

STEPS = [0, 1000, 2000, 3000]


def planted(rng: np.random.Generator, shift: dict[str, float], seeds: dict[str, int]) -> pd.DataFrame:
    """Learner rows of three 3v3 cells, 5 seeds each (or `seeds`), win rates around 0.6
    (plus `shift` per algorithm): the run key names (algorithm, seed), as a rerun shares it."""
    rows = []
    for algo in ("hmaddpg", "maddpg", "iddpg"):
        for seed in range(seeds.get(algo, 5)):
            level = float(np.clip(0.6 + shift.get(algo, 0.0) + rng.normal(0, 0.04), 0, 1))
            for steps in STEPS:
                win = float(np.clip(level + rng.normal(0, 0.01), 0, 1))
                rows.append(
                    {
                        "stage": "train_high",
                        "algorithm": algo,
                        "scale": 3,
                        "obstacles": False,
                        "variant": "default",
                        "seed": seed,
                        "env_steps": steps,
                        "win_rate": win,
                        "draw_rate": 0.0,
                        "loss_rate": 1 - win,
                        "mean_return": 0.0,
                        "kills": 1.0,
                        "losses": 1.0,
                        "run_key": f"{algo[:6]:0<6}{seed:010d}",
                    }
                )
    return validate(pd.DataFrame(rows))


def test_each_cell_that_differs_gets_a_verdict_with_margin_level_and_power(tmp_path):
    published = planted(np.random.default_rng(1), {}, {})
    write_parquet(tmp_path / "runs.parquet", published)
    rerun = planted(np.random.default_rng(2), {"maddpg": 0.3}, {"iddpg": 1})
    refs = empty_references()
    report = compare_tables(rerun, refs, tmp_path)
    assert set(report["status"]) == {"differs"} and len(report) == 11
    # each run's first difference in plain numbers, as the user reads them
    detail = report.set_index("run_key").loc["hmaddp0000000000", "detail"]
    assert detail.startswith("win_rate at 0 env steps: 0.") and "np." not in detail
    table = verdicts(rerun, refs, tmp_path, report).set_index("algorithm")
    assert table.loc["hmaddpg", "verdict"] == "agrees within 0.10"
    assert table.loc["maddpg", "verdict"] == "differs"
    assert table.loc["iddpg", "verdict"] == "too few seeds to tell"
    assert dict(table["rerun_seeds"]) == {"hmaddpg": 5, "maddpg": 5, "iddpg": 1}
    assert set(table["published_seeds"]) == {5} and set(table["env_steps"]) == {3000}
    assert abs(table.loc["maddpg", "difference"] - 0.3) < 0.1 and table.loc["hmaddpg", "power"] > 0.8
    text = verdict_summary(table.reset_index(), 0.10, 0.05)
    assert "TOST: margin 0.10, alpha 0.05" in text and "90% interval" in text
    assert "maddpg 3v3 default 3,000 env steps: rerun 5 seeds" in text and ": differs\n" in text
    assert "iddpg 3v3 default 3,000 env steps: rerun 1 seed 0." in text and "power 0.00: too few seeds to tell" in text


def test_no_verdict_where_every_run_is_identical(tmp_path):
    published = planted(np.random.default_rng(1), {}, {})
    write_parquet(tmp_path / "runs.parquet", published)
    report = compare_tables(published, empty_references(), tmp_path)
    assert set(report["status"]) == {"identical"}
    table = verdicts(published, empty_references(), tmp_path, report)
    assert table.empty and verdict_summary(table, 0.10, 0.05) == ""


def test_margin_and_level_are_options_of_check_in_range(tmp_path):
    from cli_helpers import cli

    (tmp_path / "cache").mkdir()
    out = cli("finals", "--results", str(tmp_path), "--margin", "0.2")
    assert out.returncode == 2 and out.stderr.strip() == "error: --margin is an option of --check"
    out = cli("finals", "--results", str(tmp_path), "--check", "--alpha", "0.7")
    assert out.returncode == 2 and "expected a number between 0 and 0.5, got '0.7'" in out.stderr
