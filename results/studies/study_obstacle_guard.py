"""The obstacle guard (`train --obstacle-guard`, HierarchyConfig.obstacle_guard; off in every
profile): does the scripted obstacle swerve put over the pretrained skills help h-MADDPG with
obstacles, as a safety layer at evaluation or as a change to training?

On training seeds 10-12 (never the reported 0-4), 3v3 with obstacles at the paper's budget
(1M env steps), h-MADDPG trains twice over the skills pretrained with its seed: over the bare
skills and over the guarded ones. Each final greedy high level then plays 200 calibration
episodes (seed 20000, not the evaluation episodes): the guarded run over the guarded skills,
the unguarded run over the bare skills and over the guarded ones (the guard added at
evaluation only). REPORT.md Table R10.

Writes results/studies/study_obstacle_guard.csv: trained (the low level the high level trained
over), evaluated_over, seed, train_win_rate_final (the training win rate of the run's last
evaluation window), calib_win_rate, calib_red_crashes_per_episode, calib_red_lost_per_episode.

    .venv/bin/python results/studies/study_obstacle_guard.py [--jobs 2] [--budget tiny]
"""

from __future__ import annotations

import _common as c
import numpy as np
import pandas as pd

from pipeline.analysis.replay import load_final
from pipeline.hierarchy import with_obstacle_guard
from pipeline.hierarchy.skills import load_skills
from pipeline.training.evaluate import evaluate_macro

SEEDS = (10, 11, 12)
STEPS, EVAL_EVERY = 1_000_000, 25_000
CALIBRATION_SEED, CALIBRATION_EPISODES = 20_000, 200
LOW_LEVELS = {False: "skills", True: "guarded skills"}


def calibrate(run_dir, skills, guard: bool, episodes: int) -> dict:
    """The run's final greedy high level over the skills (guarded or not) on the calibration
    episodes: win rate, red UAVs crashed and lost per episode."""
    run = load_final(run_dir)
    h, n = run.cfg.hierarchy, run.cfg.env.n_per_team
    low = load_skills(str(skills))
    crashed = np.zeros(1)

    def count(out) -> None:
        crashed[0] += out.transition.crashed[:, :n].sum()

    stats = evaluate_macro(
        run.cfg.env,
        run.greedy,
        with_obstacle_guard(low) if guard else low,
        episodes,
        seed=CALIBRATION_SEED,
        interval=h.interval,
        fire_interrupt=h.fire_interrupt,
        on_step=count,
    )
    return {
        "calib_win_rate": stats["win_rate"],
        "calib_red_crashes_per_episode": float(crashed[0]) / episodes,
        "calib_red_lost_per_episode": stats["losses"],
    }


def main() -> None:
    args = c.arguments("study_obstacle_guard", __doc__)
    skills = c.skills_of(args, SEEDS)

    def run(config: tuple[bool, int]):
        guard, seed = config
        name = f"hmaddpg_3v3_obstacles_s{seed}{'_guard' if guard else ''}"
        flags = ("--obstacle-guard",) if guard else ()
        return c.train(args, name, STEPS, EVAL_EVERY, "hmaddpg", 3, seed, *flags, obstacles=True, skills=skills[seed])

    configs = [(guard, seed) for guard in (True, False) for seed in SEEDS]
    dirs = dict(zip(configs, c.in_parallel(args.jobs, run, configs)))
    episodes = args.b.calibration_episodes or CALIBRATION_EPISODES
    # the published order: the guarded runs, then each unguarded run over both low levels
    plays = [(True, seed, True) for seed in SEEDS] + [(False, seed, g) for seed in SEEDS for g in (False, True)]
    rows = []
    for trained_guard, seed, eval_guard in plays:
        run_dir = dirs[(trained_guard, seed)]
        rows.append(
            {
                "trained": LOW_LEVELS[trained_guard],
                "evaluated_over": LOW_LEVELS[eval_guard],
                "seed": seed,
                "train_win_rate_final": float(c.evaluations(run_dir)["train_win_rate"].iloc[-1]),
                **calibrate(run_dir, skills[seed], eval_guard, episodes),
            }
        )
    c.write_table(args, pd.DataFrame(rows))


if __name__ == "__main__":
    main()
