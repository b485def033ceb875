"""Table R34, the memory study (pipeline.report.memory), from a planted study table."""

from __future__ import annotations

import pandas as pd

from pipeline.report import markdown
from pipeline.report.memory import STUDY


def _study(tmp_path) -> None:
    rows = []
    for memory, base in (("reactive", 0.5), ("gru", 0.6)):
        for seed in (10, 11):
            for opponent in ("heuristic", "pursuit", "flank"):
                win = base + (0.1 * seed - 1.05) - (0.3 if (memory, opponent) == ("reactive", "pursuit") else 0.0)
                loss = 0.9 - win if opponent != "flank" else 0.4
                rows.append({"run": f"{memory}_s{seed}", "memory": memory, "entropy_coef": 0.01, "seed": seed, "opponent": opponent,
                             "episodes": 200, "episode_seed": 40003, "win_rate": win, "draw_rate": 0.1,
                             "loss_rate": loss})  # fmt: skip
    (tmp_path / "studies").mkdir()
    pd.DataFrame(rows).to_csv(tmp_path / STUDY, index=False)


def test_each_memory_gets_its_nets_and_its_worst_member(tmp_path):
    _study(tmp_path)
    text = markdown.render_block("champion_memory", markdown._tables(tmp_path), tmp_path)
    lines = {
        line.split("|")[1].strip(): [c.strip() for c in line.strip("|").split("|")]
        for line in text.splitlines()
        if line.startswith("| re")
    }
    # reactive, seeds 10 and 11: wins 0.45 / 0.55 against the heuristic, pursuit 0.3 lower
    reactive = lines["reactive (MLP)"]
    assert reactive[1:6] == ["0.01", "2", "+0.10", "-0.50", "+0.10"]  # heuristic 2w - 0.9, pursuit, flank w - 0.4
    assert reactive[6].startswith("pursuit: -0.50 [") and reactive[7] == "50%"
    gru = lines["recurrent (GRU)"]
    assert gru[3:6] == ["+0.30", "+0.30", "+0.20"] and gru[6].startswith("flank: +0.20 [")
    low, high = (float(x) for x in gru[6].split("[")[1].rstrip("]").split(", "))
    assert low < 0.20 < high  # Student-t over the two seeds' nets (0.15 and 0.25)
