"""The ratings (pipeline.report.ratings): Davidson's model by hand, the fit recovering known
strengths from games simulated from them, a deterministic bootstrap, the grouped cross-play
grid, and Table R31 and the figures drawn from the written tables."""

from __future__ import annotations

import math

import numpy as np
import pandas as pd
import pytest

from pipeline.report import ratings
from pipeline.report.blocks import Tables
from pipeline.report.markdown import writer_of

# Elo points with the heuristic at 0; "hmaddpg" flies both sides with three seeds, "evade" only blue
TRUE = {"hmaddpg": 150.0, "pursuit": 80.0, "heuristic": 0.0, "evade": -200.0}
SIDE, NU = 30.0, 0.3  # red's advantage (Elo points) and the draw parameter
RED = ("hmaddpg", "pursuit", "heuristic")
SEEDS = {"hmaddpg": (0, 1, 2), "pursuit": (0,), "heuristic": (0,)}


def _probabilities(red: float, blue: float, side: float = SIDE, nu: float = NU) -> np.ndarray:
    """Davidson's (win, draw, loss) for red, from ratings in Elo points."""
    a, b = (red + side) / ratings.ELO, blue / ratings.ELO
    w = np.array([math.exp(a), nu * math.exp((a + b) / 2), math.exp(b)])
    return w / w.sum()


def _blue_names(team: str) -> list[str]:
    return [f"{team}_3v3_s{s}" for s in SEEDS[team]] if team == "hmaddpg" else [team]


def synthetic_rows(episodes: int = 3000, seed: int = 0, scale: int = 3) -> pd.DataFrame:
    """crossplay_seeds.csv rows of every red team (and seed) against every blue opponent,
    mirror matches included, each cell's games drawn from the known ratings."""
    rng = np.random.default_rng(seed)
    rows = []
    for red in RED:
        for red_seed in SEEDS[red]:
            for blue in TRUE:
                for name in _blue_names(blue):
                    w, d, lo = rng.multinomial(episodes, _probabilities(TRUE[red], TRUE[blue])) / episodes
                    rows.append([red, red_seed, name, scale, False, w, d, lo, 0.0, 0.0, episodes, 50003])
    columns = "policy,seed,opponent,scale,obstacles,win_rate,draw_rate,loss_rate,kills,losses,episodes,episode_seed"
    return pd.DataFrame(rows, columns=columns.split(","))


def test_davidson_probabilities_by_hand():
    # equal teams, no side term, nu = 1: win, draw and loss a third each, so -log L = N log 3
    counts = np.array([[10, 10, 10]])
    f, grad = ratings._objective(np.zeros(3), np.array([0]), np.array([0]), counts, 1.0)
    assert f == pytest.approx(30 * math.log(3))
    assert np.allclose(grad, 0.0)  # the observed counts are the expected ones
    # one unit of rating: win : draw : loss = e : e^0.5 : 1 (nu = 1)
    p = np.array([math.e, math.sqrt(math.e), 1.0]) / (math.e + math.sqrt(math.e) + 1.0)
    theta = np.array([1.0, 0.0, 0.0, 0.0])
    f, _ = ratings._objective(theta, np.array([0]), np.array([1]), np.array([[3, 2, 1]]), 1.0)
    prior = 0.5 / ratings.PRIOR_SD**2
    assert f == pytest.approx(-(3 * math.log(p[0]) + 2 * math.log(p[1]) + math.log(p[2])) + prior)


def test_the_gradient_is_the_objectives():
    rng = np.random.default_rng(1)
    red, blue = rng.integers(0, 4, 30), rng.integers(0, 4, 30)
    counts = rng.integers(0, 50, (30, 3))
    theta = rng.normal(size=6)
    _, grad = ratings._objective(theta, red, blue, counts, 7.0)
    eps = 1e-6
    numeric = [
        (
            ratings._objective(theta + eps * np.eye(6)[i], red, blue, counts, 7.0)[0]
            - ratings._objective(theta - eps * np.eye(6)[i], red, blue, counts, 7.0)[0]
        )
        / (2 * eps)
        for i in range(6)
    ]
    assert np.allclose(grad, numeric, rtol=1e-5, atol=1e-6)


def test_blue_opponents_map_to_the_red_teams_labels():
    assert ratings.blue_team("hmaddpg_3v3_s2", 3) == ("hmaddpg", 2)
    assert ratings.blue_team("hmaddpg_3v3_league_loo_evade_s0", 3) == ("hmaddpg_league_loo_evade", 0)
    assert ratings.blue_team("hmaddpg_10v10_obstacles_s4", 10) == ("hmaddpg", 4)
    assert ratings.blue_team("pursuit", 3) == ("pursuit", 0)
    exploiter = ratings.blue_team("mappo_nodeath_5v5_exploit_hmaddpg_s1", 5)
    assert exploiter == ("mappo_nodeath_exploit_hmaddpg", 1)
    assert ratings.team_name(exploiter[0]) == "MAPPO (no death penalty), exploiter of the paper's h-MADDPG"
    assert ratings.team_name("hmappo_exploit_champion") == "h-MAPPO, exploiter of the champion"


def test_the_fit_recovers_known_strengths_side_term_and_draws():
    table, model = ratings.rating_tables(synthetic_rows(), replicates=40)
    got = table.set_index("team")
    for team, truth in TRUE.items():
        assert got.loc[team, "rating"] == pytest.approx(truth, abs=15.0), team
        assert got.loc[team, "ci95_low"] <= got.loc[team, "rating"] <= got.loc[team, "ci95_high"]
    assert list(table["team"]) == sorted(TRUE, key=TRUE.get, reverse=True)  # ordered as the truth
    assert got.loc["heuristic", ["rating", "ci95_low", "ci95_high"]].tolist() == [0.0, 0.0, 0.0]  # the anchor
    assert got.loc["evade", "sides"] == "blue" and got.loc["hmaddpg", "sides"] == "both"
    assert got.loc["evade", "games"] == 5 * 3000  # five red policies against it
    m = model.iloc[0]
    assert m.side == pytest.approx(SIDE, abs=8.0) and m.side_ci95_low < SIDE < m.side_ci95_high
    assert m.draw == pytest.approx(NU, abs=0.03) and m.draw_ci95_low < m.draw < m.draw_ci95_high
    assert m.teams == 4


def test_a_team_that_never_scores_has_no_rating():
    rows = synthetic_rows(episodes=400)
    idle = rows[rows.opponent == "evade"].assign(opponent="idle", win_rate=1.0, draw_rate=0.0, loss_rate=0.0)
    table, _ = ratings.rating_tables(pd.concat([rows, idle]), replicates=5)
    row = table[table.team == "idle"].iloc[0]
    assert np.isnan(row.rating) and np.isnan(row.ci95_low) and row.games == 5 * 400
    assert table.iloc[-1].team == "idle"  # listed last
    assert table[table.team != "idle"].rating.notna().all()


def test_the_bootstrap_is_deterministic_and_resamples_seeds():
    rows = synthetic_rows(episodes=500)
    first = ratings.rating_tables(rows, replicates=10)
    second = ratings.rating_tables(rows, replicates=10)
    pd.testing.assert_frame_equal(first[0], second[0])
    pd.testing.assert_frame_equal(first[1], second[1])
    games = ratings.games_of(rows, 3)
    draws = [ratings._resample(games, np.random.default_rng(s)) for s in range(20)]
    # a cell's episodes are resampled, so replicates differ; a cell whose seed was not drawn is empty
    assert any(not np.array_equal(d, draws[0]) for d in draws[1:])
    h = games.teams.index("hmaddpg")
    assert any((d[games.red == h].sum(axis=1) == 0).any() for d in draws)
    # and a single-seed team's cells always keep all their episodes (1 x 1 multiplicity)
    single = (games.red != h) & (games.blue != h)
    assert all((d[single].sum(axis=1) == 500).all() for d in draws)


def test_grouped_grid_pools_a_stages_seeds_into_one_column():
    rows = synthetic_rows(episodes=100)
    grid = ratings.grouped_grid(rows, 3)
    assert list(grid.columns) == ["heuristic", "evade", "pursuit", "h-MADDPG (paper)"]
    assert list(grid.index) == ["h-MADDPG (paper)", "heuristic", "pursuit"]
    mine = rows[(rows.policy == "pursuit") & rows.opponent.str.startswith("hmaddpg")]
    assert grid.loc["pursuit", "h-MADDPG (paper)"] == pytest.approx(mine.win_rate.mean())


def test_figures_and_table_r31_from_the_written_tables(tmp_path):
    results = tmp_path / "results"
    (results / "tables").mkdir(parents=True)
    rows = pd.concat([synthetic_rows(episodes=200), synthetic_rows(episodes=200, seed=1, scale=5)])
    rows.loc[rows.scale == 5, "opponent"] = rows.loc[rows.scale == 5, "opponent"].str.replace("_3v3_", "_5v5_")
    rows.to_csv(results / "tables" / "crossplay_seeds.csv", index=False)
    written = ratings.write_ratings(results)
    assert written == [results / ratings.TABLE, results / ratings.MODEL_TABLE]
    before = [p.read_bytes() for p in written]
    figures = ratings.draw_figures(results)
    assert [p.name for p in figures] == ["ratings.png", "crossplay_grouped_3v3.png", "crossplay_grouped_5v5.png"]
    pngs = [p.read_bytes() for p in figures]
    assert ratings.write_ratings(results) == written and [p.read_bytes() for p in written] == before
    assert [p.read_bytes() for p in ratings.draw_figures(results)] == pngs  # a rerun changes no byte
    text = ratings.RATING_BLOCKS["ratings"].render(Tables(results, writer_of))
    ratings_table, model_table = text.split("\n\n")
    lines = ratings_table.splitlines()
    assert lines[0] == "| scale | rank | team | rating [95% CI] | games | plays |"
    assert len(lines) == 2 + 2 * 4  # every team: the top five hold all four at each scale
    assert len(model_table.splitlines()) == 2 + 2 and "| 3v3 | 4 | " in model_table
    assert "| 3v3 | 1 of 4 | h-MADDPG (paper) | +" in text and "| heuristic (scripted) | +0 [+0, +0] |" in text
    assert writer_of(ratings.TABLE) and writer_of(ratings.FIGURE) and writer_of(ratings.grouped_name(3))


def test_no_cross_play_no_ratings(tmp_path):
    assert ratings.write_ratings(tmp_path) == [] and ratings.draw_figures(tmp_path) == []
