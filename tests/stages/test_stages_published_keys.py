"""The guard of the published results: every run key in the committed tables is the key the
paper graph computes today, so a change to a config dict, a run function's path, a seed or a
stage's code_version cannot slip in unnoticed (no training: keys only)."""

from __future__ import annotations

from pathlib import Path

import pandas as pd
import pytest

from pipeline.analysis.finals import profile_keys

RESULTS = Path(__file__).resolve().parents[2] / "results"


@pytest.fixture(scope="module")
def paper_keys() -> set[str]:
    return set(profile_keys("paper"))


@pytest.mark.parametrize("table", ["runs.parquet", "references.parquet"])
def test_every_published_run_key_is_recomputed_by_the_paper_graph(table, paper_keys):
    published = pd.read_parquet(RESULTS / table, columns=["run_key", "stage", "algorithm", "seed"])
    keys = published.drop_duplicates("run_key")
    assert len(keys) >= (195 if table == "runs.parquet" else 60)
    missing = keys[~keys["run_key"].isin(paper_keys)]
    assert missing.empty, f"{len(missing)} published run(s) no longer have their key:\n{missing.head(10)}"


def test_the_key_guard_can_fail(paper_keys):
    """A changed config gives a key the published tables do not hold."""
    changed = set(profile_keys("paper", ["learner.tau=0.02"]))
    published = set(pd.read_parquet(RESULTS / "runs.parquet", columns=["run_key"])["run_key"])
    assert published <= paper_keys and not (published & changed - paper_keys)
    assert len(published - changed) > 0
