"""The scripted panel against itself at 3v3 (issue 23): how much does any of its tactical members
win against each other one, flying red? The yardstick for Table R25: what a short rule reaches
against the opponents the robust swarms stall on.

Every tactical member (docs/panel.md) flies red against every one flying blue, 400 episodes on
the stream 40,003 (panel.md's reference episodes, 40,000 + n, the first 200 of them its own),
3v3 without obstacles. No training: seconds.

Writes results/studies/scripted_matchups.csv: red, blue, n_per_team, episodes, seed, win_rate,
draw_rate, loss_rate, mean_length.

    .venv/bin/python results/studies/scripted_matchups.py [--budget tiny]
"""

from __future__ import annotations

import _common as c
import pandas as pd

from pipeline.env import SwarmConfig
from pipeline.env.calibrate import play
from stages.robust import PANEL

SCALE, EPISODES = 3, 400
SEED = 40_000 + SCALE


def main() -> None:
    args = c.arguments("scripted_matchups", __doc__)
    episodes = args.b.calibration_episodes or EPISODES
    rows = []
    for blue in PANEL:
        cfg = SwarmConfig(n_per_team=SCALE, enemy=blue)
        for red in PANEL:
            r = play(cfg, red, episodes, seed=SEED)
            rows.append(
                {
                    "red": red,
                    "blue": blue,
                    "n_per_team": SCALE,
                    "episodes": episodes,
                    "seed": SEED,
                    **{k: r[k] for k in ("win_rate", "draw_rate", "loss_rate", "mean_length")},
                }
            )
    c.write_table(args, pd.DataFrame(rows))


if __name__ == "__main__":
    main()
