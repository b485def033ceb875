"""The modern baseline's tables, figure and report blocks (pipeline.report.modern), on
synthetic runs with known final rates; and the modern stage's plan."""

from __future__ import annotations

import json

import numpy as np
import pandas as pd
import pytest

from pipeline.engine.profiles import get_profile
from pipeline.report import modern
from pipeline.report.blocks import Tables
from pipeline.report.markdown import writer_of
from stages import modern as stage
from stages import pretrain_skills


def _run(tmp_path, algo: str, scale: int, seed: int, wins: list[float], nodeath: bool = False):
    d = tmp_path / f"{algo}_{scale}_{seed}_{nodeath}"
    d.mkdir()
    steps = [i * 100 for i in range(len(wins))]
    pd.DataFrame(
        {
            "env_steps": steps,
            "win_rate": wins,
            "draw_rate": [1 - w for w in wins],
            "loss_rate": [0.0] * len(wins),
        }
    ).to_parquet(d / "eval.parquet")
    env = {"n_per_team": scale, "obstacles": False, **({"reward_death": 0.0} if nodeath else {})}
    return {"algo": algo, "env": env, "steps": steps[-1], "eval_every": 100}, seed, d


def test_tables_give_the_final_rate_of_the_last_three_evaluations_over_seeds(tmp_path):
    results = tmp_path / "results"
    runs = [
        _run(tmp_path, "mappo", 3, 0, [0.0, 0.1, 0.5, 0.6, 0.7]),  # final 0.6
        _run(tmp_path, "mappo", 3, 1, [0.0, 0.2, 0.7, 0.8, 0.9]),  # final 0.8
        _run(tmp_path, "ippo", 3, 0, [0.0, 0.0, 0.0, 0.0, 0.0], nodeath=True),
    ]
    modern.write_tables(runs, results)
    table = pd.read_csv(results / modern.TABLE)
    assert list(table.columns) == modern.TABLE_COLUMNS
    row = table[(table.algorithm == "mappo")].iloc[0]
    assert row.seeds == 2 and row.win_rate_mean == pytest.approx(0.7) and row.env_steps == 400
    half = 12.706 * np.std([0.6, 0.8], ddof=1) / np.sqrt(2)  # t(0.975, 1)
    assert row.ci95_low == pytest.approx(max(0.0, 0.7 - half), abs=1e-3)
    assert row.draw_rate_mean == pytest.approx(0.3)
    assert table[table.algorithm == "ippo"].variant.item() == "nodeath"
    curves = pd.read_csv(results / modern.CURVES)
    assert len(curves) == 15 and set(curves.columns) == set(modern.CURVE_COLUMNS)

    (paths,) = [modern.draw_figure(results)]
    assert paths == [results / modern.FIGURE] and paths[0].stat().st_size > 10_000
    text = modern.MODERN_BLOCKS["modern"].render(Tables(results, writer_of))
    assert "| 3v3 | MAPPO | 400 | 2 | 70% [" in text and "IPPO (no death penalty)" in text


def test_a_part_published_from_a_later_cache_keeps_the_other_runs_curves(tmp_path):
    results = tmp_path / "results"
    modern.write_tables([_run(tmp_path, "mappo", 3, 0, [0.0, 0.5, 0.6, 0.7])], results)
    first = (results / modern.CURVES).read_text()
    later = tmp_path / "later"
    later.mkdir()
    modern.write_tables([_run(later, "mappo", 5, 0, [0.0, 0.9, 0.9, 0.9])], results)  # a cache of 5v5 alone
    assert (results / modern.CURVES).read_text().startswith(first)
    table = pd.read_csv(results / modern.TABLE).set_index("scale")
    assert table.loc[3, "win_rate_mean"] == pytest.approx(0.6) and table.loc[5, "win_rate_mean"] == pytest.approx(0.9)


def test_the_collapse_block_counts_the_seeds_that_end_in_draws(tmp_path):
    rows = []
    for seed, (draw, win) in enumerate([(0.98, 0.0), (0.4, 0.4), (0.9, 0.05)]):
        for k in range(4):
            rows.append(("maddpg", 5, "paper", seed, k, win, draw))
            rows.append(("maddpg", 5, "nodeath", seed, k, 0.45, 0.05))
    study = pd.DataFrame(rows, columns=["algo", "n_per_team", "variant", "seed", "env_steps", "win_rate", "draw_rate"])
    (tmp_path / "studies").mkdir()
    study.to_csv(tmp_path / modern.STUDY, index=False)
    text = modern.MODERN_BLOCKS["baseline_collapse"].render(Tables(tmp_path, writer_of))
    assert "| MADDPG | 5v5 | paper's (-1 for dying) | 3 | 15% [" in text and "| 2 of 3 |" in text
    assert "| no death penalty | 3 | 45% [45, 45] | 5% | 0 of 3 |" in text


def test_the_modern_stage_plans_new_runs_and_hmappo_flies_the_papers_skills():
    profile = get_profile("paper")
    specs = stage.runs(profile)
    names = {s.name for s in specs}
    assert {"ippo_3v3_s0", "mappo_10v10_s4", "hmappo_5v5_s2", "ippo_3v3_nodeath_s1"} <= names
    assert not any(n.startswith("hmappo") and "nodeath" in n for n in names)
    h = next(s for s in specs if s.name == "hmappo_3v3_s0")
    assert h.inputs["skills"].key() == pretrain_skills.skills_run(profile, 0).key()
    config = json.loads(json.dumps(h.config))
    assert config["ppo"]["gamma"] == 0.95 and config["hierarchy"]["smdp_discount"] is False
    assert config["learner"]["learning_starts"] == 5000  # the DDPG family's, left at its default
    flat = next(s for s in specs if s.name == "mappo_3v3_nodeath_s0")
    assert flat.config["env"]["reward_death"] == 0.0 and flat.config["steps"] == 1_000_000
