"""The tidy table: schema validation, collecting run directories, loading errors."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from report_synth import synthetic_references, synthetic_runs

from pipeline.env import SwarmConfig
from pipeline.report import table
from pipeline.report.table import (
    REFERENCES_FILE,
    RUN_COLUMNS,
    RUNS_FILE,
    ReportError,
    RunLabels,
    SchemaError,
    collect,
    labels_from_spec,
    load_references,
    load_runs,
    validate,
)

DTYPES = {"str": object, "bool": bool, "int64": np.int64, "float64": np.float64}


@pytest.fixture(scope="module")
def runs():
    return synthetic_runs(seeds=2, evals=3, variants=True)


def test_validate_returns_the_schema_dtypes(runs):
    out = validate(runs.astype({"scale": np.int32, "env_steps": float}))
    assert list(out.columns)[: len(RUN_COLUMNS)] == list(RUN_COLUMNS)
    for col, dtype in RUN_COLUMNS.items():
        assert out[col].dtype == DTYPES[dtype], col
    table.validate_references(synthetic_references(seeds=2))


def test_missing_column_is_named(runs):
    with pytest.raises(SchemaError, match="missing column 'variant'"):
        validate(runs.drop(columns=["variant"]))


@pytest.mark.parametrize(
    "column, value, words",
    [
        ("algorithm", "ppo", "one of hmaddpg"),
        ("win_rate", 1.5, "rate must lie in"),
        ("env_steps", np.nan, "whole number"),
        ("env_steps", -10, "whole number"),
        ("seed", 0.5, "whole number"),
        ("scale", 0, "per team"),
        ("variant", "No Mask", "lower-case"),
        ("variant", "interval_0", "n >= 1"),
        ("obstacles", "yes", "True or False"),
        ("stage", "", "non-empty string"),
        ("kills", -1.0, "count"),
        ("mean_return", np.inf, "finite"),
    ],
)
def test_bad_values_are_named(runs, column, value, words):
    bad = runs.copy()
    if column in ("obstacles", "stage", "variant", "algorithm", "seed", "env_steps"):
        bad[column] = bad[column].astype(object)
    bad.loc[3, column] = value
    with pytest.raises(SchemaError, match=f"column '{column}', row 3") as err:
        validate(bad)
    assert words in str(err.value)


def test_rates_must_sum_to_one_and_rows_must_be_unique(runs):
    bad = runs.copy()
    bad.loc[2, "draw_rate"] += 0.1
    with pytest.raises(SchemaError, match="not 1"):
        validate(bad)
    with pytest.raises(SchemaError, match="repeats an earlier row"):
        validate(pd.concat([runs, runs.iloc[[5]]], ignore_index=True))


def _spec(key, stage, seed, algo="hmaddpg", scale=3, obstacles=False, **changes):
    learner = {"action_mask": True, "death_mask": True, "lr_actor": 4e-4}
    learner.update({k: v for k, v in changes.items() if k in learner})
    env = SwarmConfig(
        n_per_team=scale, obstacles=obstacles, state_mode=changes.get("state_mode", "agent_specific")
    ).to_dict()
    config = {"algo": algo, "seed": seed, "steps": 100, "env": env, "learner": learner}
    if "interval" in changes:
        config["interval"] = changes["interval"]
    return {
        "key": key,
        "stage": stage,
        "name": f"{algo}_{scale}_{seed}",
        "fn": "stages.x:run",
        "config": config,
        "seed": seed,
        "code_version": "1",
        "inputs": {},
        "command": "python -m pipeline reproduce",
    }


def _run_dir(root: Path, spec: dict, rows: int = 3, file: str = "eval.parquet", env_steps: bool = True) -> Path:
    d = root / spec["key"]
    d.mkdir(parents=True)
    (d / "spec.json").write_text(json.dumps(spec))
    win = np.linspace(0.2, 0.6, rows)
    df = pd.DataFrame(
        {
            "win_rate": win,
            "draw_rate": 0.1,
            "loss_rate": 0.9 - win,
            "mean_return": 0.5,
            "kills": 1.0,
            "losses": 2.0,
            "mean_length": 50.0,
            "updates": 7,
        }
    )
    if env_steps:
        df.insert(0, "env_steps", np.arange(rows) * 1000)
    df.to_parquet(d / file)
    return d


def test_labels_from_spec_derive_the_variant():
    assert labels_from_spec(_spec("k", "train_high", 2)) == RunLabels("train_high", "hmaddpg", 3, False, 2, "k")
    assert labels_from_spec(_spec("k", "ablations", 0, action_mask=False)).variant == "no_action_mask"
    assert labels_from_spec(_spec("k", "ablations", 0, death_mask=False)).variant == "no_death_mask"
    assert labels_from_spec(_spec("k", "ablations", 0, state_mode="concat")).variant == "concat_obs"
    assert labels_from_spec(_spec("k", "interval_sweep", 0, interval=7)).variant == "interval_7"
    assert labels_from_spec(_spec("k", "interval_sweep", 0, interval=5)).variant == "default"
    obst = labels_from_spec(_spec("k", "obstacles", 1, algo="iddpg", scale=10, obstacles=True))
    assert (obst.algorithm, obst.scale, obst.obstacles) == ("iddpg", 10, True)
    with pytest.raises(ValueError, match="at once"):
        labels_from_spec(_spec("k", "x", 0, action_mask=False, death_mask=False))
    with pytest.raises(ValueError, match="none of the keys algo"):
        labels_from_spec({"key": "k", "stage": "s", "seed": 0, "config": {"env": {}}})


def test_collect_writes_both_tables(tmp_path):
    runs_root = tmp_path / "cache"
    a = _run_dir(runs_root, _spec("aaa", "train_high", 0))
    b = _run_dir(runs_root, _spec("bbb", "ablations", 1, action_mask=False), file="metrics.parquet")
    c = _run_dir(runs_root, _spec("ccc", "odd", 0))
    ref = _run_dir(
        runs_root,
        {**_spec("rrr", "references", 0), "config": {"policy": "expert", "n_per_team": 5, "obstacles": True}},
        rows=1,
        env_steps=False,
    )
    explicit = RunLabels("interval_sweep", "hmaddpg", 3, False, 0, "ccc", "interval_3")
    results = tmp_path / "results"
    out = collect([a, b, a, (c, explicit), ref], results=results)  # a twice: a run shared by two stages
    assert len(out) == 9
    assert sorted(out["variant"].unique()) == ["default", "interval_3", "no_action_mask"]
    assert list(out.columns) == list(RUN_COLUMNS)
    pd.testing.assert_frame_equal(load_runs(results), out)
    refs = load_references(results)
    assert refs[["algorithm", "scale", "obstacles", "seed", "win_rate"]].to_dict("records") == [
        {"algorithm": "expert", "scale": 5, "obstacles": True, "seed": 0, "win_rate": 0.2}
    ]
    assert sorted(p.name for p in results.iterdir()) == [REFERENCES_FILE, RUNS_FILE]  # no temporary files


def test_collect_names_a_missing_metric(tmp_path):
    d = _run_dir(tmp_path, _spec("aaa", "train_high", 0))
    pd.read_parquet(d / "eval.parquet").drop(columns=["kills"]).to_parquet(d / "eval.parquet")
    with pytest.raises(SchemaError, match="no column 'kills'"):
        collect([d], results=None)
    with pytest.raises(FileNotFoundError, match="metrics.parquet"):
        collect([(tmp_path, RunLabels("s", "maddpg", 3, False, 0, "x"))], results=None)


def test_collect_of_nothing_is_an_empty_valid_table(tmp_path):
    out = collect([], results=tmp_path)
    assert out.empty and list(out.columns) == list(RUN_COLUMNS)
    assert load_runs(tmp_path).empty and load_references(tmp_path).empty


def test_load_errors_are_one_clear_message(tmp_path, runs):
    with pytest.raises(ReportError, match="runs.parquet does not exist"):
        load_runs(tmp_path)
    assert load_references(tmp_path) is None
    (tmp_path / RUNS_FILE).write_bytes(b"PAR1 this is not parquet")
    with pytest.raises(ReportError, match="runs.parquet is corrupt"):
        load_runs(tmp_path)
    runs.drop(columns=["seed"]).to_parquet(tmp_path / RUNS_FILE)
    with pytest.raises(ReportError, match="missing column 'seed'"):
        load_runs(tmp_path)


def test_evaluations_go_back_on_the_runs_grid():
    from pipeline.report.table import SchemaError, grid_steps

    steps = pd.Series([0, 1024, 2176, 3030, 4100])
    assert grid_steps(steps, {"eval_every": 1000, "steps": 4000}).tolist() == [0, 1000, 2000, 3000, 4000]
    assert grid_steps(steps, {"policy": "expert"}).tolist() == steps.tolist()  # no grid: unchanged
    with pytest.raises(SchemaError, match="one grid point"):
        grid_steps(pd.Series([1000, 1500]), {"eval_every": 1000, "steps": 4000})
