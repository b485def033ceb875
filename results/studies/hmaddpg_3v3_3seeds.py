"""h-MADDPG at 3v3 on 3 seeds (Dec 14, before the paper profile): seeds 0-2, no obstacles,
1M env steps, each over the skills pretrained with its own seed, the high level's logit
penalty at 1e-3 (the value then), evaluated every 100k env steps on the 100 fixed evaluation
episodes. Seed 0 is hmaddpg_first_runs.py's A_agent up to 1M env steps.

REPORT.md Table R19. Writes results/studies/hmaddpg_3v3_3seeds.csv: algo, n_per_team, seed,
env_steps and the evaluation's win_rate, draw_rate, loss_rate, mean_return, kills, losses.

    .venv/bin/python results/studies/hmaddpg_3v3_3seeds.py [--jobs 2] [--budget tiny]
"""

from __future__ import annotations

import _common as c
import pandas as pd

SEEDS, STEPS, EVAL_EVERY = (0, 1, 2), 1_000_000, 100_000
COLUMNS = [
    "algo",
    "n_per_team",
    "seed",
    "env_steps",
    "win_rate",
    "draw_rate",
    "loss_rate",
    "mean_return",
    "kills",
    "losses",
]


def main() -> None:
    args = c.arguments("hmaddpg_3v3_3seeds", __doc__)
    skills = dict(zip(SEEDS, c.in_parallel(args.jobs, [lambda s=s: c.skills(args, s) for s in SEEDS])))
    dirs = c.in_parallel(
        args.jobs,
        [
            lambda seed=seed: c.train(
                args,
                f"hmaddpg_3v3_s{seed}",
                STEPS,
                EVAL_EVERY,
                "--algo",
                "hmaddpg",
                "--scale",
                3,
                "--seed",
                seed,
                "--skills",
                skills[seed],
                "--set",
                "logit_reg=0.001",
            )
            for seed in SEEDS
        ],
    )
    c.write_table(args, pd.concat([c.evaluations(d) for d in dirs], ignore_index=True)[COLUMNS])


if __name__ == "__main__":
    main()
