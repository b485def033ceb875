"""Table 1 beside the paper's numbers, and the aggregate across tasks."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest
from report_synth import synthetic_references, synthetic_runs

from pipeline.report import stats
from pipeline.report.table1 import (
    AGGREGATE_COLUMNS,
    RATE_COLUMNS,
    TABLE1_COLUMNS,
    aggregate,
    build_tables,
    learner_rates,
    reference_rates,
    table1,
    table1_markdown,
)

PAPER = {
    (3, "hmaddpg"): 0.87,
    (3, "iddpg"): 0.82,
    (3, "maddpg"): 0.66,
    (5, "hmaddpg"): 0.88,
    (5, "iddpg"): 0.70,
    (5, "maddpg"): 0.50,
    (10, "hmaddpg"): 0.91,
    (10, "iddpg"): 0.57,
    (10, "maddpg"): 0.59,
}


@pytest.fixture(scope="module")
def data():
    return synthetic_runs(), synthetic_references()


def test_table1_has_exactly_the_columns_and_the_paper_numbers(data):
    t1 = table1(*data)
    assert list(t1.columns) == TABLE1_COLUMNS
    assert len(t1) == 3 * 2 * 5
    assert set(t1["algorithm"]) == {"hmaddpg", "maddpg", "iddpg", "expert", "random"}
    for r in t1.itertuples(index=False):
        paper = PAPER.get((r.scale, r.algorithm)) if not r.obstacles else None
        if paper is None:
            assert np.isnan(r.paper_win_rate), r
        else:
            assert r.paper_win_rate == paper, r
    rates = t1[["win_rate_mean", "ci95_low", "ci95_high"]].to_numpy()
    assert ((rates >= 0) & (rates <= 1)).all()
    assert (t1["ci95_low"] <= t1["win_rate_mean"]).all() and (t1["win_rate_mean"] <= t1["ci95_high"]).all()
    assert (t1["seeds"] == 5).all()


def test_table1_rates_are_the_final_rates(data):
    runs, refs = data
    t1 = table1(runs, refs).set_index(["scale", "obstacles", "algorithm"])
    part = runs[
        (runs["algorithm"] == "maddpg") & (runs["scale"] == 5) & runs["obstacles"] & (runs["variant"] == "default")
    ]
    f = stats.final_rates(part, ["algorithm"])
    assert t1.loc[(5, True, "maddpg"), "win_rate_mean"] == pytest.approx(f["mean"].iloc[0])
    r = refs[(refs["algorithm"] == "expert") & (refs["scale"] == 10) & ~refs["obstacles"]]
    assert t1.loc[(10, False, "expert"), "win_rate_mean"] == pytest.approx(r["win_rate"].mean())


def test_rates_per_configuration_list_each_seed(data):
    runs, refs = data
    part = runs[(runs["variant"] == "default") & (runs["algorithm"] == "iddpg")]
    rates = learner_rates(part, ["scale", "obstacles"])
    assert list(rates.columns) == ["scale", "obstacles", *RATE_COLUMNS] and len(rates) == 6
    scores = stats.final_scores(part[(part["scale"] == 3) & ~part["obstacles"]], ["algorithm"])
    first = rates.iloc[0]
    assert (first["scale"], first["obstacles"], first["seeds"]) == (3, False, 5)
    assert first["per_seed"] == " / ".join(f"{s}:{v:.2f}" for s, v in zip(scores["seed"], scores["score"]))
    assert first["mean"] == pytest.approx(scores["score"].mean())
    references = reference_rates(refs, ["algorithm", "scale", "obstacles"])
    assert len(references) == 2 * 3 * 2 and (references["seeds"] == 5).all()


def test_csv_leaves_missing_numbers_empty(tmp_path, data):
    runs, _ = data
    only = runs[(runs["scale"] == 3) & ~runs["obstacles"]]
    build_tables(only, None, tmp_path)
    csv = (tmp_path / "table1.csv").read_text().splitlines()
    assert csv[0] == ",".join(TABLE1_COLUMNS)
    assert "3,False,expert,,,,0," in csv
    assert "10,False,hmaddpg,,,,0,0.91" in csv
    assert "5,True,random,,,,0," in csv
    back = pd.read_csv(tmp_path / "table1.csv")
    assert list(back.columns) == TABLE1_COLUMNS and len(back) == 30


def test_markdown_puts_the_paper_beside_ours(data):
    md = table1_markdown(table1(*data))
    row = next(line for line in md.splitlines() if line.startswith("| 3v3 | h-MADDPG |") and "87%" in line)
    assert row.count("[") == 1 and "| 87% | " in row
    assert "| 10v10 | MADDPG | 59% |" in md


def test_aggregate_iqm_and_probability_of_improvement(data):
    runs, _ = data
    agg = aggregate(runs)
    assert list(agg.columns) == AGGREGATE_COLUMNS
    assert agg.equals(aggregate(runs))  # the bootstrap is seeded
    poi = agg[(agg["metric"] == "prob_improvement") & (agg["setting"] == "all")]
    assert set(poi["baseline"]) == {"maddpg", "iddpg"} and (poi["tasks"] == 6).all()
    assert (poi["value"] > 0.9).all()  # h-MADDPG is better by construction
    iqm = agg[(agg["metric"] == "iqm") & (agg["setting"] == "no_obstacles")].set_index("algorithm")
    scores = stats.final_scores(runs[(runs["variant"] == "default") & ~runs["obstacles"]], ["algorithm", "scale"])
    assert iqm.loc["hmaddpg", "value"] == pytest.approx(stats.iqm(scores[scores["algorithm"] == "hmaddpg"]["score"]))
    assert (iqm["tasks"] == 3).all() and (iqm["runs"] == 15).all()
    empty = aggregate(runs.iloc[:0])
    assert empty["value"].isna().all() and (empty["tasks"] == 0).all()
