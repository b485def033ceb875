"""Why the robust swarms lose the heuristic (issue 23): the mix's weights, or one reactive
policy that cannot tell its opponents apart?

Trained on the whole panel, the league and the fixed mix win about half their games against the
heuristic (REPORT.md Table R24), where the specialist trained against it alone wins about nine in
ten (Table R25), and both win about half against pursuit. If one policy over the five macros
could hold both records, a run that meets the heuristic more often would keep it. So h-MADDPG
3v3 trains, over the same skills as Table R25 (those of robust/hmaddpg_3v3_panel_s0), seed 0,
1M env steps: against the heuristic and pursuit only, half each; against the whole panel with
the heuristic drawn half the time (a fixed mix, and a league of that mix with a snapshot every
tenth of the budget, as the robust stage's); and the two specialists of robust_ceiling.py
(their run folders are that study's: the same runs). Every final policy then plays each
tactical member of the panel, 200 episodes on stream 40,003 (docs/panel.md's reference
episodes, which no training or cross-play episode uses).

Writes results/studies/robust_mix.csv: run, training, opponent, episodes, seed, win_rate,
draw_rate, loss_rate. REPORT.md Table R27.

    .venv/bin/python results/studies/robust_mix.py [--jobs 2] [--budget tiny]
"""

from __future__ import annotations

import argparse
import os

import _common as c
import pandas as pd

from pipeline.zoo import load_policy
from stages.robust import PANEL

SEED, STEPS, EVAL_EVERY = 0, 1_000_000, 100_000
SCALE, EPISODES, EPISODE_SEED = 3, 200, 40_000 + 3
SKILLS_OF = c.REPO / "results" / "policies" / "robust" / "hmaddpg_3v3_panel_s0"
HALF = "mix:heuristic*5+" + "+".join(m for m in PANEL if m != "heuristic")
# run -> (its study, what it trained against, extra train flags)
RUNS: dict[str, tuple[str, str, tuple[str, ...]]] = {
    "hmaddpg_vs_heuristic": ("robust_ceiling", "heuristic alone", ("--opponents", "heuristic")),
    "hmaddpg_vs_pursuit": ("robust_ceiling", "pursuit alone", ("--opponents", "pursuit")),
    "hmaddpg_vs_heuristic_pursuit": (
        "robust_mix",
        "heuristic and pursuit, half each",
        ("--opponents", "mix:heuristic+pursuit"),
    ),
    "hmaddpg_vs_panel_heuristic_half": ("robust_mix", "panel, heuristic half the draws", ("--opponents", HALF)),
    "hmaddpg_league_panel_heuristic_half": (
        "robust_mix",
        "league of the panel, heuristic half the scripted draws",
        ("--opponents", HALF, "--league", "--set", f"league.snapshot_every={STEPS // 10}"),
    ),
}


def main() -> None:
    args = c.arguments("robust_mix", __doc__)
    skills = os.path.relpath(load_policy(SKILLS_OF).config.hierarchy.skills, c.REPO)
    episodes = args.b.calibration_episodes or EPISODES

    def run(name: str):
        study, _, flags = RUNS[name]
        # a specialist is robust_ceiling's run: train it (or find it) in that study's folder
        owner = argparse.Namespace(**{**vars(args), "name": study})
        return c.train(owner, name, STEPS, EVAL_EVERY, "hmaddpg", SCALE, SEED, *flags, skills=skills)

    rows = []
    for name, folder in zip(RUNS, c.in_parallel(args.jobs, run, list(RUNS))):
        for member, rates in c.final_record(folder, PANEL, episodes, EPISODE_SEED):
            rows.append(
                {
                    "run": name,
                    "training": RUNS[name][1],
                    "opponent": member,
                    "episodes": episodes,
                    "seed": EPISODE_SEED,
                    **rates,
                }
            )
    c.write_table(args, pd.DataFrame(rows))


if __name__ == "__main__":
    main()
