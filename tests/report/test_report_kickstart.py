"""Table R35, the exploiter kickstart study (pipeline.report.kickstart), from planted tables."""

from __future__ import annotations

import pandas as pd

from pipeline.report import markdown
from pipeline.report.kickstart import SEEDS_TABLE, STUDY


def _plant(tmp_path) -> None:
    rows = []
    for start, base in (("scratch", 0.05), ("kickstart", 0.25)):
        for seed, shift in ((10, -0.05), (11, 0.05)):
            for steps, more in ((1_000_000, 0.0), (3_000_000, 0.2)):
                net = base + shift + more
                win = 0.5 + net / 2
                rows.append({"run": f"{start}_s{seed}", "start": start, "seed": seed, "env_steps": steps,
                             "win_rate": win, "draw_rate": 0.0, "loss_rate": win - net, "net": net})  # fmt: skip
    (tmp_path / "studies").mkdir()
    (tmp_path / "tables").mkdir()
    pd.DataFrame(rows).to_csv(tmp_path / STUDY, index=False)
    # the bar: pursuit flying blue nets +0.30 against the paper's h-MADDPG, hold +0.40 (over two seeds)
    bar = [
        {"policy": "hmaddpg", "seed": s, "opponent": o, "scale": 3, "obstacles": False, "win_rate": w,
         "draw_rate": 0.1, "loss_rate": 0.9 - w, "kills": 0, "losses": 0, "episodes": 200, "episode_seed": 50003}
        for s in (0, 1) for o, w in (("pursuit", 0.3), ("hold", 0.25), ("heuristic", 0.9))
    ]  # fmt: skip
    pd.DataFrame(bar).to_csv(tmp_path / SEEDS_TABLE, index=False)


def test_each_start_and_budget_gets_its_net_and_the_verdict_against_the_weaker_bar(tmp_path):
    _plant(tmp_path)
    text = markdown.render_block("exploiter_kickstart", markdown._tables(tmp_path), tmp_path)
    rows = [[c.strip() for c in line.strip("|").split("|")] for line in text.splitlines() if line.startswith("| ")]
    by = {(r[0], r[1]): r for r in rows if r[0].endswith("M")}
    assert sorted(by) == [("1M", "from scratch"), ("1M", "kickstarted from pursuit"),
                          ("3M", "from scratch"), ("3M", "kickstarted from pursuit")]  # fmt: skip
    scratch = by[("1M", "from scratch")]
    assert scratch[2] == "2" and scratch[3].startswith("+0.05 [") and scratch[4] == "52% / 48%"
    # the bar is the weaker of pursuit (+0.30) and hold (+0.40); +0.05 is 0.25 below it
    assert scratch[5].startswith("below it by 0.25") and "pursuit +0.30" in scratch[5] and "hold +0.40" in scratch[5]
    kick = by[("1M", "kickstarted from pursuit")]
    assert kick[3].startswith("+0.25 [") and kick[5].startswith("below it by 0.05")
    low, high = (float(x) for x in kick[3].split("[")[1].rstrip("]").split(", "))
    assert low < 0.25 < high  # Student-t over the two seeds' nets (0.20 and 0.30)
    assert by[("3M", "kickstarted from pursuit")][3].startswith("+0.45 [")
    assert by[("3M", "kickstarted from pursuit")][5].startswith("reaches it")
