"""The cross-play table and heatmaps (pipeline.report.crossplay)."""

from __future__ import annotations

import matplotlib
import pandas as pd
import pytest

from pipeline.report.crossplay import COLUMNS, TABLE, aggregate, build_crossplay, draw_heatmaps, wilson, worst_case

matplotlib.use("Agg")


def _rows() -> pd.DataFrame:
    rows = []
    for policy, seeds in (("hmaddpg", (0, 1, 2)), ("pursuit", (0,))):
        for seed in seeds:
            for opponent, base in (("heuristic", 0.8), ("pursuit", 0.3), ("hmaddpg_3v3_s0", 0.5)):
                w = base + 0.05 * seed if policy == "hmaddpg" else 0.45
                rows.append(
                    {
                        "policy": policy,
                        "seed": seed,
                        "opponent": opponent,
                        "scale": 3,
                        "obstacles": False,
                        "win_rate": w,
                        "draw_rate": 0.1,
                        "loss_rate": 0.9 - w,
                        "kills": 1.0,
                        "losses": 1.0,
                        "episodes": 200,
                        "episode_seed": 50_003,
                    }  # fmt: skip
                )
    return pd.DataFrame(rows)


def test_aggregate_t_over_seeds_and_wilson_without():
    t = aggregate(_rows()).set_index(["policy", "opponent"])
    h = t.loc[("hmaddpg", "heuristic")]
    assert h["seeds"] == 3 and h["win_rate_mean"] == pytest.approx(0.85)
    # Student-t, 2 degrees of freedom: 4.303 * 0.05 / sqrt(3)
    assert h["ci95_high"] - h["win_rate_mean"] == pytest.approx(4.3027 * 0.05 / 3**0.5, rel=1e-3)
    p = t.loc[("pursuit", "heuristic")]
    assert p["seeds"] == 1 and (p["ci95_low"], p["ci95_high"]) == pytest.approx(wilson(0.45, 200))
    assert 0.38 < p["ci95_low"] < 0.45 < p["ci95_high"] < 0.52


def test_worst_case_names_the_lowest_opponent():
    worst = worst_case(aggregate(_rows())).set_index("policy")
    assert worst.loc["hmaddpg", "opponent"] == "pursuit"
    assert worst.loc["pursuit", "opponent"] == "heuristic"  # a tie: the first by name
    assert list(worst.reset_index().columns) == COLUMNS


def test_heatmaps_redraw_byte_for_byte(tmp_path):
    paths = build_crossplay(_rows(), tmp_path)
    png = tmp_path / "figures" / "crossplay_3v3.png"
    assert png in paths and (tmp_path / "tables" / TABLE).exists()
    first = png.read_bytes()
    png.unlink()
    assert draw_heatmaps(tmp_path) == [png] and png.read_bytes() == first
    assert list(pd.read_csv(tmp_path / "tables" / TABLE).columns[: len(COLUMNS)]) == COLUMNS
