"""Where the robust swarms' ceiling comes from (issue 23): is it the population, or what one
policy over the five macros can do against a competent opponent?

The league and the fixed mix win about half their games against `pursuit`, `hold`, `swarm`
and the heuristic (REPORT.md Tables R23-R24). If that were a compromise between opponents, a
specialist trained against one member alone would beat it. So h-MADDPG 3v3 trains against one
panel member each, over the skills published with the whole-panel run of seed 0
(results/policies/robust/hmaddpg_3v3_panel_s0: pretrained against the panel), seed 0, 1M env
steps, evaluated every 100k on the 100 fixed evaluation episodes against that same member:
`pursuit`, `hold`, `swarm`, and `heuristic` as the control (the paper's own setting, 89%).
Beside them, against `pursuit`: h-MADDPG with the team's mean reward (`--reward team`), with a
macro decision every step (`--interval 1`), and the flat MADDPG learner (no macros at all).

Writes results/studies/robust_ceiling.csv: run, algo, opponent, variant, n_per_team, seed,
env_steps, the evaluation's win_rate, draw_rate, loss_rate, mean_return, kills, losses, and its
episodes. REPORT.md Table R25.

    .venv/bin/python results/studies/robust_ceiling.py [--jobs 2] [--budget tiny]
"""

from __future__ import annotations

import json
import os

import _common as c

from pipeline.zoo import load_policy

SEED, STEPS, EVAL_EVERY = 0, 1_000_000, 100_000
SKILLS_OF = c.REPO / "results" / "policies" / "robust" / "hmaddpg_3v3_panel_s0"  # whose skills they fly
# run -> (algo, opponent, variant, extra train flags)
RUNS: dict[str, tuple[str, str, str, tuple[str, ...]]] = {
    "hmaddpg_vs_pursuit": ("hmaddpg", "pursuit", "default", ()),
    "hmaddpg_vs_hold": ("hmaddpg", "hold", "default", ()),
    "hmaddpg_vs_swarm": ("hmaddpg", "swarm", "default", ()),
    "hmaddpg_vs_heuristic": ("hmaddpg", "heuristic", "default", ()),
    "hmaddpg_vs_pursuit_team_reward": ("hmaddpg", "pursuit", "team_reward", ("--reward", "team")),
    "hmaddpg_vs_pursuit_interval_1": ("hmaddpg", "pursuit", "interval_1", ("--interval", "1")),
    "maddpg_vs_pursuit": ("maddpg", "pursuit", "default", ()),
}


def main() -> None:
    args = c.arguments("robust_ceiling", __doc__)
    # relative to the repository, where the study's commands run: the runs' configs name it so
    skills = os.path.relpath(load_policy(SKILLS_OF).config.hierarchy.skills, c.REPO)

    def run(name: str):
        algo, opponent, _, flags = RUNS[name]
        low = skills if algo == "hmaddpg" else None
        return c.train(args, name, STEPS, EVAL_EVERY, algo, 3, SEED, "--opponents", opponent, *flags, skills=low)

    dirs = c.in_parallel(args.jobs, run, list(RUNS))
    table = c.evaluation_table(dirs, ["run", *c.EVALUATION])
    about = table["run"].map(lambda name: RUNS[name][1:3])
    table.insert(2, "opponent", about.str[0])
    table.insert(3, "variant", about.str[1])
    episodes = {d.name: json.loads((d / "config.json").read_text())["eval_episodes"] for d in dirs}
    table["episodes"] = table["run"].map(episodes)
    c.write_table(args, table)


if __name__ == "__main__":
    main()
