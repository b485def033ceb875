"""The first h-MADDPG runs (Dec 14, one seed, before the paper profile): 3v3 with the paper's
per-agent reward, 3v3 with an update every 25 env steps instead of 100, and 5v5.

Seed 0, no obstacles, over the skills pretrained with seed 0, the high level's logit penalty at
1e-3 (the value then; HIGH_LEVEL_LEARNER is 1e-2 since Dec 15), evaluated every 100k env steps
on the 100 fixed evaluation episodes:

    A_agent   3v3, 1.5M env steps
    B_upd25   3v3, 700k env steps, learner.update_every = 25
    C_5v5     5v5, 1.1M env steps

REPORT.md Table R19. Writes results/studies/hmaddpg_first_runs.csv: run, algo, n_per_team,
seed, env_steps and the evaluation's win_rate, draw_rate, loss_rate, mean_return, kills, losses.

    .venv/bin/python results/studies/hmaddpg_first_runs.py [--jobs 2] [--budget tiny]
"""

from __future__ import annotations

import _common as c

SEED, EVAL_EVERY = 0, 100_000
RUNS = {  # run: scale, env steps, flags
    "A_agent": (3, 1_500_000, ()),
    "B_upd25": (3, 700_000, ("--set", "update_every=25")),
    "C_5v5": (5, 1_100_000, ()),
}


def main() -> None:
    args = c.arguments("hmaddpg_first_runs", __doc__)
    skills = c.skills(args, SEED)

    def run(name: str):
        scale, steps, flags = RUNS[name]
        return c.train(args, name, steps, EVAL_EVERY, "hmaddpg", scale, SEED, *c.LOGIT_REG_DEC14, *flags, skills=skills)

    c.write_table(args, c.evaluation_table(c.in_parallel(args.jobs, run, RUNS), ["run", *c.EVALUATION]))


if __name__ == "__main__":
    main()
