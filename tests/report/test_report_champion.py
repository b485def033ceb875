"""The champion's tables, figure and report blocks (pipeline.report.champion), on synthetic runs
with known net scores; and the ratings reading the champion's rows beside cross-play's."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from pipeline.report import champion, ratings
from pipeline.report.blocks import Tables
from pipeline.report.markdown import writer_of


def _exploiter(tmp_path, name: str, wins: list[float], losses: list[float]):
    d = tmp_path / name
    d.mkdir()
    steps = [i * 100 for i in range(len(wins))]
    draws = [1 - w - v for w, v in zip(wins, losses)]
    pd.DataFrame({"env_steps": steps, "win_rate": wins, "draw_rate": draws, "loss_rate": losses}).to_parquet(
        d / "eval.parquet"
    )
    return name, d


def _crossplay(tmp_path, seed: int, rates: dict[str, tuple[float, float]], scale: int = 3):
    d = tmp_path / f"champion_{scale}v{scale}_s{seed}"
    d.mkdir()
    rows = [
        {
            "policy": champion.CHAMPION_LABEL,
            "seed": seed,
            "opponent": opponent,
            "scale": scale,
            "obstacles": False,
            "win_rate": w,
            "draw_rate": 1 - w - v,
            "loss_rate": v,
            "kills": 1.0,
            "losses": 1.0,
            "episodes": 200,
            "episode_seed": 1,
        }
        for opponent, (w, v) in rates.items()
    ]
    pd.DataFrame(rows).to_parquet(d / "crossplay.parquet")
    return d


def test_exploit_table_is_the_net_score_of_the_last_three_evaluations_over_seeds(tmp_path):
    runs = [
        _exploiter(tmp_path, "hmappo_3v3_exploit_champion_s0", [0.1, 0.5, 0.5, 0.6], [0.5, 0.3, 0.3, 0.3]),
        _exploiter(tmp_path, "hmappo_3v3_exploit_champion_s1", [0.1, 0.3, 0.4, 0.5], [0.5, 0.4, 0.4, 0.4]),
        _exploiter(tmp_path, "mappo_nodeath_3v3_exploit_hmaddpg_s0", [0.2, 0.8, 0.8, 0.8], [0.5, 0.1, 0.1, 0.1]),
    ]
    table = champion.exploit_table(champion.exploit_rows(runs))
    assert list(table.columns) == champion.EXPLOIT_COLUMNS
    row = table[(table.policy == "champion") & (table.exploiter == "hmappo")].iloc[0]
    # seed 0: mean(0.2, 0.2, 0.3) = 0.2333; seed 1: mean(-0.1, 0.0, 0.1) = 0.0
    assert row.seeds == 2 and row.net_mean == pytest.approx((0.7 / 3 + 0.0) / 2)
    half = 12.706 * np.std([0.7 / 3, 0.0], ddof=1) / np.sqrt(2)
    assert row.ci95_low == pytest.approx(max(-1.0, row.net_mean - half), abs=1e-3)
    control = table[table.policy == "hmaddpg"].iloc[0]
    assert control.exploiter == "mappo_nodeath" and control.net_mean == pytest.approx(0.7)
    with pytest.raises(ValueError, match="not an exploiter run"):
        champion.exploit_rows([("hmappo_3v3_s0", tmp_path)])


def test_a_scale_published_in_a_later_session_keeps_the_earlier_scales_rows(tmp_path):
    results = tmp_path / "results"
    first, later, rerun = (tmp_path / k for k in ("first", "later", "rerun"))
    for d in (first, later, rerun):
        d.mkdir()
    # the first session's cache: the 3v3 exploiter and two 3v3 champion seeds
    champion.write_tables(
        [_exploiter(first, "hmappo_3v3_exploit_champion_s0", [0.5] * 3, [0.3] * 3)],
        [_crossplay(first, s, {"heuristic": (0.6, 0.3), "pursuit": (0.4, 0.5)}) for s in (0, 1)],
        results,
    )
    published = {t: (results / t).read_text() for t in (champion.EXPLOIT_TABLE, champion.CHAMPION_SEEDS)}
    # a later session's cache holds only its 5v5 runs
    champion.write_tables(
        [_exploiter(later, "hmappo_5v5_exploit_champion_s0", [0.4] * 3, [0.4] * 3)],
        [_crossplay(later, 0, {"heuristic": (0.8, 0.1)}, scale=5)],
        results,
    )
    exploit = pd.read_csv(results / champion.EXPLOIT_TABLE)
    assert list(exploit.scale) == [3, 5] and exploit.net_mean.tolist() == pytest.approx([0.2, 0.0])
    seeds = pd.read_csv(results / champion.CHAMPION_SEEDS)
    assert list(zip(seeds.scale, seeds.seed)) == [(3, 0), (3, 0), (3, 1), (3, 1), (5, 0)]
    for table, text in published.items():  # the earlier rows, byte for byte, ahead of the new
        assert (results / table).read_text().startswith(text.rsplit("\n", 1)[0])
    table = pd.read_csv(results / champion.CHAMPION_TABLE).set_index(["scale", "opponent"])
    assert table.loc[(3, "pursuit"), "seeds"] == 2 and table.loc[(5, "heuristic"), "net_mean"] == pytest.approx(0.7)
    # a run the cache holds replaces its own published rows, and only those
    champion.write_tables([], [_crossplay(rerun, 0, {"heuristic": (0.2, 0.7)})], results)
    seeds = pd.read_csv(results / champion.CHAMPION_SEEDS)
    assert len(seeds) == 4 and set(seeds[(seeds.scale == 3) & (seeds.seed == 0)].opponent) == {"heuristic"}
    assert seeds[(seeds.scale == 3) & (seeds.seed == 0)].win_rate.tolist() == [0.2]
    assert len(pd.read_csv(results / champion.EXPLOIT_TABLE)) == 2  # no exploiter in this cache: both kept


def test_champion_tables_goals_and_blocks(tmp_path):
    results = tmp_path / "results"
    rates = {
        "heuristic": (0.9, 0.05),
        "pursuit": (0.5, 0.45),  # net +0.05: below the goal
        "hmaddpg_3v3_s0": (0.7, 0.2),
        "hmappo_3v3_selfplay_s1": (0.3, 0.3),  # its own seed: not a goal
        "hmappo_3v3_exploit_champion_s0": (0.1, 0.8),  # an exploiter: not a goal either
    }
    folders = [_crossplay(tmp_path, s, rates) for s in (0, 1)]
    exploiters = [
        _exploiter(tmp_path, "hmappo_3v3_exploit_champion_s0", [0.6, 0.6, 0.6], [0.3, 0.3, 0.3]),
        _exploiter(tmp_path, "hmaddpg_3v3_exploit_champion_s0", [0.3, 0.3, 0.3], [0.3, 0.3, 0.3]),
        _exploiter(tmp_path, "hmappo_3v3_exploit_hmaddpg_s0", [0.5, 0.5, 0.5], [0.3, 0.3, 0.3]),  # net +0.2
    ]
    champion.write_tables(exploiters, folders, results)
    table = pd.read_csv(results / champion.CHAMPION_TABLE).set_index("opponent")
    assert table.loc["pursuit", "net_mean"] == pytest.approx(0.05) and table.loc["pursuit", "seeds"] == 2
    assert table.kind.to_dict() == {
        "heuristic": "scripted",
        "hmaddpg_3v3_s0": "published",
        "hmappo_3v3_exploit_champion_s0": "exploiter",
        "hmappo_3v3_selfplay_s1": "own",
        "pursuit": "scripted",
    }
    goals = champion.goals(
        pd.read_csv(results / champion.CHAMPION_TABLE), pd.read_csv(results / champion.EXPLOIT_TABLE), None
    )
    g = goals.iloc[0]
    assert (g.worst, g.below_goal, g.opponents) == ("pursuit", 1, 3)
    assert g.heuristic_win == pytest.approx(0.9)
    assert (g.exploiter, g.exploitability) == ("hmappo", pytest.approx(0.3))

    pd.DataFrame(
        [
            {"team": champion.CHAMPION_LABEL, "scale": 3, "obstacles": False, "rating": 120.0},
            {"team": "pursuit", "scale": 3, "obstacles": False, "rating": 80.0},
        ]
    ).to_csv(results / "tables" / "ratings.csv", index=False)
    # the bar: what pursuit and hold get flying blue against the paper's h-MADDPG (net +0.3, +0.1)
    bar = [
        {"policy": "hmaddpg", "seed": s, "opponent": o, "scale": 3, "obstacles": False, "win_rate": w, "loss_rate": v}
        for s in (0, 1)
        for o, w, v in [("pursuit", 0.3, 0.6), ("hold", 0.4, 0.5), ("heuristic", 0.9, 0.0)]
    ]
    pd.DataFrame(bar).to_csv(results / champion.CROSSPLAY_SEEDS, index=False)
    assert champion.control_bar(pd.DataFrame(bar)).set_index("opponent").net.to_dict() == pytest.approx(
        {"hold": 0.1, "pursuit": 0.3}
    )
    tables = Tables(results, writer_of)
    text = champion.CHAMPION_BLOCKS["champion_goals"].render(tables)
    assert "| 3v3 | 2 | pursuit: +0.05 [" in text and "1 of 3" in text and "+120 vs +80" in text
    assert "passed: +0.20 against the bar +0.10" in text  # the weaker scripted bar
    # a scale whose champion has played but no exploiter has trained yet
    rows = pd.read_csv(results / champion.CHAMPION_TABLE)
    later = rows[rows.opponent == "heuristic"].assign(scale=5)
    pd.concat([rows, later]).to_csv(results / champion.CHAMPION_TABLE, index=False)
    text = champion.CHAMPION_BLOCKS["champion_goals"].render(Tables(results, writer_of))
    fifth = next(line for line in text.splitlines() if line.startswith("| 5v5 |"))
    assert "| no exploiter done | no control done |" in fifth
    exploit = champion.CHAMPION_BLOCKS["exploiters"].render(tables)
    assert (
        "+0.30 [" in exploit and "| 3v3 | hmaddpg (the bar) | pursuit, scripted, flying blue | - | +0.30 |" in exploit
    )
    assert champion.draw_figure(results) == [results / champion.FIGURE]
    assert writer_of("tables/exploit.csv") and writer_of("figures/exploit.png") and writer_of("tables/champion.csv")


def test_the_ratings_read_the_champions_rows_beside_cross_plays(tmp_path):
    results = tmp_path / "results"
    (results / "tables").mkdir(parents=True)
    base = {"scale": 3, "obstacles": False, "kills": 1.0, "losses": 1.0, "episodes": 200, "episode_seed": 1}
    crossplay = pd.DataFrame(
        [
            {
                "policy": "pursuit",
                "seed": 0,
                "opponent": "heuristic",
                "win_rate": 0.6,
                "draw_rate": 0.2,
                "loss_rate": 0.2,
                **base,
            },
            {
                "policy": "heuristic",
                "seed": 0,
                "opponent": "pursuit",
                "win_rate": 0.3,
                "draw_rate": 0.2,
                "loss_rate": 0.5,
                **base,
            },
        ]
    )
    crossplay.to_csv(results / "tables" / ratings.SEEDS_TABLE, index=False)
    mine = pd.DataFrame(
        [
            {
                "policy": champion.CHAMPION_LABEL,
                "seed": 0,
                "opponent": o,
                "win_rate": 0.8,
                "draw_rate": 0.1,
                "loss_rate": 0.1,
                **base,
            }
            for o in ("heuristic", "pursuit")
        ]
    )
    pd.concat([mine, crossplay.iloc[:1]]).to_csv(results / "tables" / ratings.CHAMPION_SEEDS, index=False)
    rows = ratings.rating_rows(results)
    assert rows is not None and len(rows) == 4  # the row both tables hold counted once
    ratings.write_ratings(results)
    table = pd.read_csv(results / ratings.TABLE).set_index("team")
    assert table.rating[champion.CHAMPION_LABEL] > table.rating["pursuit"] > table.rating["heuristic"]
