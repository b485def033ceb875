"""The cross-play table and heatmaps (pipeline.report.crossplay)."""

from __future__ import annotations

import matplotlib
import pandas as pd
import pytest

from pipeline.report import markdown
from pipeline.report.crossplay import (
    COLUMNS,
    SEEDS_TABLE,
    TABLE,
    WORST_TABLE,
    aggregate,
    build_crossplay,
    draw_heatmaps,
    wilson,
    worst_case,
)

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


def _at(rows: pd.DataFrame, scale: int, shift: float = 0.0) -> pd.DataFrame:
    return rows.assign(scale=scale, win_rate=rows["win_rate"] + shift, loss_rate=rows["loss_rate"] - shift)


def test_a_part_replaces_whole_settings_and_keeps_the_published_others_byte_for_byte(tmp_path):
    whole, parts = tmp_path / "whole", tmp_path / "parts"
    small, large = _at(_rows(), 3), _at(_rows(), 5)
    build_crossplay(pd.concat([small, large]), whole)
    build_crossplay(pd.concat([small, _at(_rows(), 5, 0.1)]), parts)  # published once with other 5v5 numbers
    build_crossplay(large, parts, keep_published=True)  # a later part: 5v5 alone
    for name in (SEEDS_TABLE, TABLE, WORST_TABLE):
        assert (parts / "tables" / name).read_bytes() == (whole / "tables" / name).read_bytes(), name
    # without keep_published a part is the whole table: the 3v3 rows go
    build_crossplay(large, parts)
    assert set(pd.read_csv(parts / "tables" / SEEDS_TABLE)["scale"]) == {5}


# ---- the robust stage's tables (Table R23, R24) ------------------------------------------------

PANEL = ("evade", "flank", "heuristic", "hold", "idle", "pursuit", "random", "swarm")


def _robust_rows() -> pd.DataFrame:
    """Cross-play rows of the paper's h-MADDPG, a league left without hold and two panel-trained runs."""
    rate = {"hmaddpg": 0.5, "hmaddpg_league_loo_hold": 0.9, "hmaddpg_panel": 0.82, "hmaddpg_league_panel": 0.95}
    rows = []
    for policy, base in rate.items():
        for opponent in PANEL + ("hmaddpg_3v3_s0", "hmaddpg_3v3_league_panel_s0"):
            w = 0.72 if (policy, opponent) == ("hmaddpg_league_loo_hold", "hold") else base
            w = 0.86 if (policy, opponent) == ("hmaddpg_league_loo_hold", "swarm") else w
            w = 0.79 if (policy, opponent) == ("hmaddpg_panel", "flank") else w
            rows.append({"policy": policy, "seed": 0, "opponent": opponent, "scale": 3, "obstacles": False,
                         "win_rate": w, "draw_rate": 0.0, "loss_rate": 1 - w, "kills": 1.0, "losses": 1.0,
                         "episodes": 200, "episode_seed": 50_003})  # fmt: skip
    return pd.DataFrame(rows)


def _render(tmp_path, name: str) -> str:
    build_crossplay(_robust_rows(), tmp_path)
    return markdown.render_block(name, markdown._tables(tmp_path), tmp_path)


def test_the_transfer_table_reads_the_left_out_member_and_judges_the_goal(tmp_path):
    text = _render(tmp_path, "robust_transfer")
    row = next(line for line in text.splitlines() if line.startswith("| league | hold |"))
    cells = [c.strip() for c in row.strip("|").split("|")]
    assert cells[2:5] == ["3v3", "1", "72% [65, 78]"]  # vs hold, Wilson over 200 episodes
    assert cells[5].startswith("90%") and cells[6].startswith("swarm 86%")  # the worst member it trained on
    assert cells[7:] == ["90%", "yes"]  # vs the paper's policy flying blue; 72% >= 70% and 90% >= 85%
    assert "hmaddpg_panel" not in text and "| fixed mix | panel" not in text  # panel runs are Table R24's


def test_the_panel_table_puts_the_league_beside_the_paper_and_judges_every_member(tmp_path):
    text = _render(tmp_path, "robust_panel")
    rows = {line.split("|")[2].strip(): line for line in text.splitlines() if line.startswith("| 3v3")}
    assert set(rows) == {"h-MADDPG (paper)", "fixed mix", "league"}
    assert rows["league"].rstrip(" |").endswith("95% | yes")
    assert rows["fixed mix"].rstrip(" |").endswith("79% | -")  # the goal is the league's
    assert "hmaddpg_league_loo_hold" not in text


def test_the_paper_tables_leave_the_robust_runs_out(tmp_path):
    for name in ("crossplay", "crossplay_worst"):
        text = _render(tmp_path, name)
        assert "league" not in text.replace("league_panel_s0", "") and "panel |" not in text


def test_the_transfer_figure_is_drawn_where_leave_one_out_runs_are(tmp_path):
    paths = build_crossplay(_robust_rows(), tmp_path)
    assert tmp_path / "figures" / "robust_transfer_3v3.png" in paths
    assert not any("robust_transfer" in p.name for p in build_crossplay(_rows(), tmp_path / "paper_only"))


def test_the_specialists_table_puts_each_run_beside_the_league_and_the_best_scripted_red(tmp_path):
    evaluations = [
        {"run": run, "algo": algo, "opponent": opponent, "variant": "default", "n_per_team": 3, "seed": 0,
         "env_steps": steps, "win_rate": w, "draw_rate": 0.1, "loss_rate": 0.9 - w, "mean_return": 0.0,
         "kills": 1.0, "losses": 1.0, "episodes": 100}
        for run, algo, opponent, curve in (
            ("hmaddpg_vs_hold", "hmaddpg", "hold", (0.2, 0.4, 0.5, 0.6, 0.5, 0.4, 0.7)),
            ("maddpg_vs_pursuit", "maddpg", "pursuit", (0.0, 0.1)),
        )
        for steps, w in zip(range(0, 700_000, 100_000), curve)
    ]  # fmt: skip
    scripted = [
        {"red": red, "blue": blue, "n_per_team": 3, "episodes": 400, "seed": 40_003, "win_rate": w,
         "draw_rate": 0.0, "loss_rate": 1 - w, "mean_length": 50.0}
        for red, blue, w in (("pursuit", "hold", 0.49), ("swarm", "hold", 0.3), ("hold", "pursuit", 0.34))
    ]  # fmt: skip
    (tmp_path / "studies").mkdir()
    pd.DataFrame(evaluations).to_csv(tmp_path / "studies" / "robust_ceiling.csv", index=False)
    pd.DataFrame(scripted).to_csv(tmp_path / "studies" / "scripted_matchups.csv", index=False)
    text = _render(tmp_path, "robust_ceiling")
    cells = [[c.strip() for c in line.strip("|").split("|")] for line in text.splitlines() if line.startswith("| ")]
    rows = {row[1]: row for row in cells}
    # untrained, last evaluation [Wilson over 100 episodes], the mean of the last five (0.5 0.6 0.5 0.4 0.7)
    assert rows["hold"][:6] == ["h-MADDPG", "hold", "default", "20%", "70% [60, 78]", "54%"]
    assert rows["hold"][7:] == ["95% [91, 97]", "pursuit 49%"]  # the league against hold; the best scripted red
    assert rows["pursuit"][0] == "MADDPG" and rows["pursuit"][-1] == "hold 34%"


TACTICAL = ("heuristic", "pursuit", "evade", "flank", "hold", "swarm")


def test_the_mix_table_puts_every_run_against_every_member_beside_the_league(tmp_path):
    rates = {"heuristic alone": (0.9, 0.3), "heuristic and pursuit, half each": (0.6, 0.45)}
    rows = [
        {"run": training, "training": training, "opponent": opponent, "episodes": 200, "seed": 40_003,
         "win_rate": w, "draw_rate": 0.0, "loss_rate": 1 - w}
        for training, (home, away) in rates.items()
        for opponent, w in zip(TACTICAL, (home, away, away, away, away, away))
    ]  # fmt: skip
    (tmp_path / "studies").mkdir()
    pd.DataFrame(rows).to_csv(tmp_path / "studies" / "robust_mix.csv", index=False)
    text = _render(tmp_path, "robust_mix")
    cells = [[c.strip() for c in line.strip("|").split("|")] for line in text.splitlines() if line.startswith("| ")]
    assert cells[0] == ["trained against", *[f"vs {o}" for o in TACTICAL], "lowest"]
    table = {row[0]: row for row in cells[2:]}
    assert table["heuristic alone"][1:3] == ["90% [85, 93]", "30% [24, 37]"]  # Wilson over 200 episodes
    assert table["heuristic and pursuit, half each"][-1] == "45%"
    assert table["league of the panel (Table R24)"][1].startswith("95%")  # the league's cross-play record


def test_the_formations_table_takes_each_tactics_best_setting_per_member(tmp_path):
    rows = [
        {"tactic": tactic, "params": params, "blue": blue, "episodes": 400, "seed": 40_003,
         "win_rate": w, "draw_rate": 0.0, "loss_rate": 1 - w}
        for tactic, params, rates in (
            ("pursuit", None, (0.5, 0.46)),
            ("wedge", "out=300", (0.7, 0.3)),
            ("wedge", "out=600", (0.4, 0.38)),
        )
        for blue, w in zip(("heuristic", "pursuit"), rates)
    ]  # fmt: skip
    (tmp_path / "studies").mkdir()
    pd.DataFrame(rows).to_csv(tmp_path / "studies" / "scripted_formations.csv", index=False)
    text = _render(tmp_path, "scripted_formations")
    cells = [[c.strip() for c in line.strip("|").split("|")] for line in text.splitlines() if line.startswith("| ")]
    assert cells[2:] == [["pursuit", "1", "50%", "46%"], ["wedge", "2", "70%", "38%"]]


# ---- past 10 vs 10 (Table R26, the scale_up figure) ----------------------------------------------


def _scale_rows() -> pd.DataFrame:
    """The paper's h-MADDPG (two seeds) and the league (one) at 10v10 and 20v20, and the scripted pursuit red."""
    rate = {"heuristic": 0.9, "pursuit": 0.3, "evade": 0.8, "flank": 0.6, "hold": 0.2, "swarm": 0.4, "idle": 1.0}
    rows = []
    for scale in (10, 20):
        for policy, seeds in (("hmaddpg", (0, 1)), ("hmaddpg_league_panel", (0,)), ("pursuit", (0,))):
            for seed in seeds:
                for opponent, w in (*rate.items(), (f"hmaddpg_{scale}v{scale}_s0", 0.5)):
                    w = 0.5 if policy == "hmaddpg_league_panel" else w + 0.02 * seed
                    rows.append({"policy": policy, "seed": seed, "opponent": opponent, "scale": scale,
                                 "obstacles": False, "win_rate": w, "draw_rate": 0.0, "loss_rate": 1 - w,
                                 "kills": 1.0, "losses": 1.0, "episodes": 200, "episode_seed": 50_000 + scale})  # fmt: skip
    return pd.DataFrame(rows)


def test_the_scale_table_sets_past_10v10_beside_10v10(tmp_path):
    build_crossplay(_scale_rows(), tmp_path)
    text = markdown.render_block("scale_up", markdown._tables(tmp_path), tmp_path)
    cells = [[c.strip() for c in line.strip("|").split("|")] for line in text.splitlines() if line.startswith("| ")]
    rows = {(row[0], row[1]): row for row in cells[2:]}
    assert set(rows) == {
        (s, p) for s in ("10v10", "20v20") for p in ("h-MADDPG (paper)", "h-MADDPG, league", "pursuit (red)")
    }
    paper = rows["20v20", "h-MADDPG (paper)"]
    assert paper[2] == "2" and paper[3].startswith("91%")  # two seeds, 0.90 and 0.92 against the heuristic
    # pursuit, evade, flank, hold, swarm: (0.3 + 0.8 + 0.6 + 0.2 + 0.4) / 5 + 0.01; idle is no tactic
    assert paper[4] == "47%" and paper[5].startswith("hold 21%") and paper[6] == "51%"


def test_the_scale_figure_is_drawn_past_the_papers_scales_only(tmp_path):
    paths = build_crossplay(_scale_rows(), tmp_path)
    assert tmp_path / "figures" / "scale_up_20v20.png" in paths
    assert not (tmp_path / "figures" / "scale_up_10v10.png").exists()
    first = (tmp_path / "figures" / "scale_up_20v20.png").read_bytes()
    draw_heatmaps(tmp_path)
    assert (tmp_path / "figures" / "scale_up_20v20.png").read_bytes() == first
    assert not any("scale_up" in p.name for p in build_crossplay(_rows(), tmp_path / "paper_only"))


def test_the_paper_tables_name_the_modern_learners_and_leave_the_champions_teams_out(tmp_path):
    rows = _rows()
    extra = [rows.assign(policy=p) for p in ("ippo_nodeath", "hmappo_selfplay", "hmaddpg_exploit_champion")]
    build_crossplay(pd.concat([rows, *extra], ignore_index=True), tmp_path)
    for name in ("crossplay", "crossplay_worst"):
        text = markdown.render_block(name, markdown._tables(tmp_path), tmp_path)
        assert "| IPPO (no death penalty) |" in text
        assert "selfplay" not in text and "exploit" not in text  # Tables R31-R33 are theirs
