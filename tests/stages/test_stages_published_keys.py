"""The guard of the published results: every run key in the committed tables is the key the
paper graph computes today, so a change to a config dict, a run function's path, a seed or a
stage's code_version cannot slip in unnoticed (no training: keys only)."""

from __future__ import annotations

from pathlib import Path

import pandas as pd
import pytest

from pipeline.analysis.finals import profile_keys
from pipeline.engine.graph import build_plan
from pipeline.engine.profiles import get_profile
from pipeline.engine.spec import load_stages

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


EXTENSIONS = ("stages", "stages.robust", "stages.scale_up", "stages.modern", "stages.champion")
"""The registries whose learner runs the published policies come from."""


def test_every_published_policy_names_a_run_key_its_stage_computes():
    """results/tables/policies.csv: each policy's source run is a run of the graph that made it
    (the paper registry or an extension's), under the key it was exported with."""
    keys: dict[str, str] = {}
    for module in EXTENSIONS:
        plan = build_plan(load_stages(module), get_profile("paper"))
        keys.update({key: f"{spec.stage}/{spec.name}" for key, spec in plan.runs.items()})
    policies = pd.read_csv(RESULTS / "tables" / "policies.csv", dtype={"run_key": str})
    assert len(policies) >= 75
    named = policies.apply(lambda r: keys.get(r.run_key), axis=1)
    missing = policies[named.isna()]
    assert missing.empty, f"{len(missing)} published policies no longer have their run's key:\n{missing.head(10)}"
    assert (named == policies.stage + "/" + policies.run).all()
