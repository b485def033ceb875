"""The choice of h-MADDPG's logit penalty (HIGH_LEVEL_LEARNER: 1e-2 for the high level, against
the MADDPG reference code's 1e-3), made on training seeds the report never uses.

For 3v3 seeds 10-13 and 10v10 seeds 10-11 (no obstacles), each over the skills pretrained with
its own seed, h-MADDPG trains for 400k env steps with the penalty at 1e-3 and at 1e-2,
evaluated every 25k on the 100 fixed evaluation episodes. The choice was made on the training
win rate at the last evaluation (the evaluation episodes are the report's), REPORT.md Table R7.

Writes results/studies/tuning_logit_reg.csv: scale, seed, logit_reg, env_steps,
train_win_rate (wins / episodes of the training arenas since the previous evaluation),
win_rate (greedy, evaluation episodes), escape_share (the greedy high level's share of Escape
among the live UAVs' macro decisions).

    .venv/bin/python results/studies/tuning_logit_reg.py [--jobs 2] [--budget tiny]
"""

from __future__ import annotations

import _common as c
import pandas as pd

RUNS = [(3, seed) for seed in (10, 11, 12, 13)] + [(10, seed) for seed in (10, 11)]
LOGIT_REGS = (1e-3, 1e-2)
STEPS, EVAL_EVERY = 400_000, 25_000


def main() -> None:
    args = c.arguments("tuning_logit_reg", __doc__)
    skills = c.skills_of(args, [seed for _, seed in RUNS])

    def run(config: tuple[int, int, float]):
        scale, seed, reg = config
        name = f"hmaddpg_{scale}v{scale}_s{seed}_logit_reg_{reg:g}"
        return c.train(
            args, name, STEPS, EVAL_EVERY, "hmaddpg", scale, seed, "--set", f"logit_reg={reg}", skills=skills[seed]
        )

    configs = [(scale, seed, reg) for scale, seed in RUNS for reg in LOGIT_REGS]
    parts = []
    for (scale, seed, reg), run_dir in zip(configs, c.in_parallel(args.jobs, run, configs)):
        e = c.evaluations(run_dir)
        parts.append(
            pd.DataFrame(
                {
                    "scale": scale,
                    "seed": seed,
                    "logit_reg": reg,
                    "env_steps": e["env_steps"],
                    "train_win_rate": e["train_win_rate"],
                    "win_rate": e["win_rate"],
                    "escape_share": e["macro/escape"],
                }
            )
        )
    c.write_table(args, pd.concat(parts, ignore_index=True))


if __name__ == "__main__":
    main()
