"""The primitive-action learners' first learning curves (issue 3, Dec 14): i-DDPG and MADDPG at
3v3 without obstacles, seeds 0-2, 1M env steps, evaluated every 50k env steps on the 100 fixed
evaluation episodes, the paper's hyperparameters.

REPORT.md Table R19. Writes results/studies/learners_3v3_issue3.csv: the runs' evaluation
tables (eval.parquet) one after the other, i-DDPG seeds 0-2 then MADDPG seeds 0-2, with the
run's algo, n_per_team, obstacles and seed on every row. Its update_time_s and wall_time_s
columns are timings and differ on every rerun.

    .venv/bin/python results/studies/learners_3v3_issue3.py [--jobs 2] [--budget tiny]
"""

from __future__ import annotations

import _common as c

ALGOS, SEEDS, STEPS, EVAL_EVERY = ("iddpg", "maddpg"), (0, 1, 2), 1_000_000, 50_000
COLUMNS = [  # eval.parquet's columns of the day, in its order
    "env_steps",
    *c.METRICS,
    "mean_length",
    "train_episodes",
    "train_win_rate",
    "updates",
    "update_time_s",
    "wall_time_s",
    "algo",
    "n_per_team",
    "obstacles",
    "seed",
    "loss/critic",
    "loss/actor",
    "q/mean",
]


def main() -> None:
    args = c.arguments("learners_3v3_issue3", __doc__)

    def run(config: tuple[str, int]):
        algo, seed = config
        return c.train(args, f"{algo}_3v3_s{seed}", STEPS, EVAL_EVERY, algo, 3, seed)

    configs = [(algo, seed) for algo in ALGOS for seed in SEEDS]
    c.write_table(args, c.evaluation_table(c.in_parallel(args.jobs, run, configs), COLUMNS))


if __name__ == "__main__":
    main()
