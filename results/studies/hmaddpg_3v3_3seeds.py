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

SEEDS, STEPS, EVAL_EVERY = (0, 1, 2), 1_000_000, 100_000


def main() -> None:
    args = c.arguments("hmaddpg_3v3_3seeds", __doc__)
    skills = c.skills_of(args, SEEDS)

    def run(seed: int):
        name = f"hmaddpg_3v3_s{seed}"
        return c.train(args, name, STEPS, EVAL_EVERY, "hmaddpg", 3, seed, *c.LOGIT_REG_DEC14, skills=skills[seed])

    c.write_table(args, c.evaluation_table(c.in_parallel(args.jobs, run, SEEDS), c.EVALUATION))


if __name__ == "__main__":
    main()
