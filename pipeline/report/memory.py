"""Does memory help one policy hold every record (issue 34)? The report's Table R34, from the
study `results/studies/champion_memory.py`: a reactive and a recurrent (GRU) h-MAPPO high
level, both trained against the whole panel, each final policy against every tactical member.

One row per memory and entropy bonus: the net score (win rate minus loss rate) against each member, mean over
the training seeds, and the worst member's net with its Student-t 95% interval over seeds (of
each seed's net against that member, the member worst on the mean).
"""

from __future__ import annotations

from pipeline.report.blocks import Block, Tables, markdown_table
from pipeline.report.champion import NET, _fmt
from pipeline.report.stats import t_interval

STUDY = "studies/champion_memory.csv"
MEMORY_NAMES = {"reactive": "reactive (MLP)", "gru": "recurrent (GRU)"}


def _memory(t: Tables) -> str:
    study = t.frame(STUDY)
    study = study.assign(net=study.win_rate - study.loss_rate)
    members = list(dict.fromkeys(study.opponent))  # the study's order: the heuristic first
    rows = []
    for entropy in sorted(set(study.entropy_coef)):
        for memory in [m for m in MEMORY_NAMES if m in set(study.memory)]:
            part = study[(study.memory == memory) & (study.entropy_coef == entropy)]
            if part.empty:
                continue
            net = part.groupby("opponent").net.mean()
            worst = net.idxmin()
            mean, low, high, seeds = t_interval(part[part.opponent == worst].net.to_numpy(), bounds=NET)
            win = part[part.opponent == "heuristic"].win_rate.mean()
            rows.append(
                [
                    MEMORY_NAMES[memory],
                    f"{entropy:g}",
                    str(seeds),
                    *(f"{net[m]:+.2f}" for m in members),
                    f"{worst}: {_fmt(mean, low, high)}",
                    f"{win:.0%}",
                ]
            )
    header = " | ".join(
        ["high level", "entropy bonus", "seeds", *members, "worst member: net [95% CI]", "win rate vs heuristic"]
    )
    return markdown_table(header, rows)


MEMORY_BLOCKS: dict[str, Block] = {
    "champion_memory": Block(
        "Table R34",
        "Memory (results/studies/champion_memory.py): h-MAPPO 3v3, reactive and recurrent, trained against the "
        "fixed mix of the six tactical panel members over the same skills, training seeds 10 and 11, 1M env steps, "
        "with MAPPO's entropy bonus (0.01) and five times it; "
        "each final policy's net score (win rate minus loss rate) against each member, 200 episodes on stream "
        "40,003, mean over seeds",
        (STUDY,),
        _memory,
    ),
}
