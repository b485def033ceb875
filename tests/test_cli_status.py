"""`python -m pipeline status` on a fresh clone (issue 35): the first lines say what the results
folder publishes and that its cache is not committed; runs are listed only with --verbose (a
partial one too: tests/engine/test_engine_cache.py); the folder's own profile is taken when
--profile is not given."""

from __future__ import annotations

import json

from cli_helpers import cli
from test_cli_errors import one_error_line

TOY = ("status", "--stages-module", "pipeline.engine.toy")


def clone_results(root):
    """A results folder as a clone has it: tables, figures, policies, logs; no cache."""
    results = root / "results"
    for path in ("tables/table1.csv", "tables/table1.md", "figures/fig1.png", "policies/train/x_s0/policy.pt"):
        (results / path).parent.mkdir(parents=True, exist_ok=True)
        (results / path).write_text("published\n")
    (results / "profile.json").write_text(json.dumps({"profile": "smoke"}) + "\n")
    return results


def test_status_on_a_clean_clone_states_what_is_published(tmp_path):
    results = clone_results(tmp_path)
    result = cli(*TOY, "--results", str(results))  # no --profile: the folder's own (smoke)
    assert result.returncode == 0, result.stderr
    first, second, third = result.stdout.splitlines()[:3]
    assert first.startswith(f"status (profile smoke, {results}/cache): ") and "missing" in first
    assert second == (
        f"published in {results}/: 2 tables ({results}/tables/), 1 figures ({results}/figures/), "
        f"1 policies ({results}/policies/)"
    )
    assert third.startswith(f"{results}/cache/ does not exist: the runs themselves are not committed")
    assert "python -m pipeline figures" in third
    assert "  missing " not in result.stdout  # no run list
    assert result.stdout.splitlines()[-1].endswith("of run time in the 0 done runs of its cache")
    verbose = cli(*TOY, "--results", str(results), "--verbose").stdout
    assert "  missing " in verbose
    assert sorted(p.name for p in results.iterdir()) == ["figures", "policies", "profile.json", "tables"]


def test_status_of_a_folder_that_does_not_exist(tmp_path):
    line = one_error_line(cli(*TOY, "--results", str(tmp_path / "nope")))
    assert line == f"error: --results {tmp_path / 'nope'}: no such folder"
