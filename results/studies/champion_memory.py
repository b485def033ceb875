"""Does memory let one policy hold every record (issue 34)? A reactive against a recurrent
h-MAPPO high level, trained against the whole panel.

Trained on the whole panel, every reactive learner here wins about half its games against
each tactical member (REPORT.md Tables R24, R27); the specialists win nine in ten against the
opponent they trained on (Table R25). The robust issue's conclusion was that a reactive policy
cannot tell its opponents apart within an episode. A recurrent high level can: its hidden state
sees how the blue team has moved so far. So h-MAPPO 3v3 trains against the fixed mix of the six
tactical members (`mix:heuristic+pursuit+evade+flank+hold+swarm`, one drawn per arena episode),
1M env steps, training seeds 10 and 11 (no reported run uses them), over the published skills
of robust/hmaddpg_3v3_panel_s0, once reactive (the modern stage's h-MAPPO) and once with
`ppo.recurrent=true` (a GRU actor and value, `pipeline/agents/ppo.py`), everything else the
same; and both again with five times MAPPO's entropy bonus (0.05: at 0.01 every run settles
within 100k env steps on Chase wherever it is available, which leaves memory nothing to do). Every final policy then plays each tactical member, 200 episodes on stream 40,003
(docs/panel.md's reference episodes, which no training or cross-play episode uses).

Writes results/studies/champion_memory.csv: run, memory, entropy_coef, seed, opponent, episodes,
episode_seed, win_rate, draw_rate, loss_rate. REPORT.md Table R34.

    .venv/bin/python results/studies/champion_memory.py [--jobs 2] [--budget tiny]
"""

from __future__ import annotations

import os

import _common as c
import pandas as pd

from pipeline.zoo import load_policy
from stages.robust import PANEL

SEEDS, STEPS, EVAL_EVERY = (10, 11), 1_000_000, 100_000
SCALE, EPISODES, EPISODE_SEED = 3, 200, 40_000 + 3
SKILLS_OF = c.REPO / "results" / "policies" / "robust" / "hmaddpg_3v3_panel_s0"
MIX = "mix:" + "+".join(PANEL)
MEMORY = {"reactive": (), "gru": ("--set", "ppo.recurrent=true")}
"""The high level's memory -> its train flags."""
ENTROPY = {0.01: "", 0.05: "_ent05"}
"""The entropy bonus (MAPPO's 0.01, and five times it: at 0.01 every run settles within 100k env
steps on Chase wherever it is available) -> the run name's tag."""


def main() -> None:
    args = c.arguments("champion_memory", __doc__)
    skills = os.path.relpath(load_policy(SKILLS_OF).config.hierarchy.skills, c.REPO)
    episodes = args.b.calibration_episodes or EPISODES
    runs = [(memory, entropy, seed) for entropy in ENTROPY for seed in SEEDS for memory in MEMORY]

    def run(item: tuple[str, float, int]):
        memory, entropy, seed = item
        name = f"hmappo_3v3_panel_{memory}{ENTROPY[entropy]}_s{seed}"
        flags = ("--opponents", MIX, *MEMORY[memory], "--set", f"ppo.entropy_coef={entropy}")
        return c.train(args, name, STEPS, EVAL_EVERY, "hmappo", SCALE, seed, *flags, skills=skills)

    rows = []
    for (memory, entropy, seed), folder in zip(runs, c.in_parallel(args.jobs, run, runs)):
        for member, rates in c.final_record(folder, PANEL, episodes, EPISODE_SEED):
            rows.append(
                {
                    "run": folder.name,
                    "memory": memory,
                    "entropy_coef": entropy,
                    "seed": seed,
                    "opponent": member,
                    "episodes": episodes,
                    "episode_seed": EPISODE_SEED,
                    **rates,
                }
            )
    c.write_table(args, pd.DataFrame(rows))


if __name__ == "__main__":
    main()
