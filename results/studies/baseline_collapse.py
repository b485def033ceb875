"""Why our flat baselines fall below the paper's (issue 36): which cause removes the draw
collapse of i-DDPG and MADDPG?

8 of the 30 baseline runs without obstacles end with at least 75% draws (REPORT.md Table R4),
MADDPG at 5v5 in 4 of 5 seeds. A first probe (issue 36) found the -1 for dying
(`SwarmConfig.reward_death`) the likely cause: a flat learner that meets the heuristic learns
that keeping away until the time limit costs nothing, while every fight risks -1. So each cell
trains with the paper's reward and with `reward_death=0` (everything else the paper's), on
training seeds 10 and up (never the evaluation's), 500k env steps, evaluated every 50k on the
100 fixed evaluation episodes against the heuristic; the final rates are each seed's mean of
its last three evaluations (REPORT.md Table R30):

- MADDPG 5v5, where the collapse is most frequent: seeds 10-12;
- i-DDPG 5v5, the confirmation on the other learner: seeds 10-11.

The confirmation at 3v3 and 10v10 that the issue asks for is not in this table yet (CPU time);
the PPO family's runs at 3v3 with and without the penalty (Table R29) are the same test on
other learners.

Writes results/studies/baseline_collapse.csv: run, algo, n_per_team, variant, seed, env_steps
and the evaluation's statistics (win_rate, draw_rate, loss_rate, mean_return, kills, losses).

    .venv/bin/python results/studies/baseline_collapse.py [--jobs 2] [--budget tiny]
"""

from __future__ import annotations

import _common as c

STEPS, EVAL_EVERY = 500_000, 50_000
VARIANTS = {"paper": (), "nodeath": ("--set", "env.reward_death=0")}
CELLS = [("maddpg", 5, range(10, 13)), ("iddpg", 5, range(10, 12))]
# run -> (algo, scale, variant, seed)
RUNS = {
    f"{algo}_{n}v{n}_{variant}_s{seed}": (algo, n, variant, seed)
    for algo, n, seeds in CELLS
    for seed in seeds
    for variant in VARIANTS
}


def main() -> None:
    args = c.arguments("baseline_collapse", __doc__)

    def run(name: str):
        algo, n, variant, seed = RUNS[name]
        return c.train(args, name, STEPS, EVAL_EVERY, algo, n, seed, *VARIANTS[variant])

    dirs = c.in_parallel(args.jobs, run, list(RUNS))
    table = c.evaluation_table(dirs, ["run", *c.EVALUATION])
    table.insert(3, "variant", table["run"].map(lambda name: RUNS[name][2]))
    c.write_table(args, table)


if __name__ == "__main__":
    main()
