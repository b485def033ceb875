"""Can an exploiter reach what a short rule reaches (issue 34)? The report's Table R35, from the
study `results/studies/exploiter_kickstart.py`: the exploiters' control (MAPPO without the death
penalty against the paper's h-MADDPG at 3v3), from scratch and kickstarted from the pursuit rule,
read at two budgets of the same runs.

One row per start and budget: the net score of the last three evaluations up to the budget, mean
over the training seeds with its Student-t 95% interval, the win and loss rates, and whether the
mean reaches the bar: the weaker of what the scripted pursuit and hold teams get against the same
target flying blue (cross-play, `champion.control_bar`), as Table R32's control column reads it.
"""

from __future__ import annotations

from pipeline.report.blocks import Block, Tables, markdown_table
from pipeline.report.champion import NET, _fmt, control_bar
from pipeline.report.stats import t_interval

STUDY = "studies/exploiter_kickstart.csv"
SEEDS_TABLE = "tables/crossplay_seeds.csv"
SCALE = 3
"""The study's scale (its script's SCALE)."""
STARTS = {"scratch": "from scratch", "kickstart": "kickstarted from pursuit"}


def _kickstart(t: Tables) -> str:
    study = t.frame(STUDY)
    bar = control_bar(t.frame(SEEDS_TABLE))
    bar = bar[bar.scale == SCALE]
    need = float(bar.net.min()) if not bar.empty else float("nan")
    bar_text = ", ".join(f"{r.opponent} {r.net:+.2f}" for r in bar.itertuples())
    rows = []
    for budget in sorted(set(study.env_steps)):
        for start in [s for s in STARTS if s in set(study.start)]:
            part = study[(study.start == start) & (study.env_steps == budget)]
            if part.empty:
                continue
            mean, low, high, seeds = t_interval(part.net.to_numpy(), bounds=NET)
            verdict = "reaches it" if mean >= need else f"below it by {need - mean:.2f}"
            rows.append(
                [
                    f"{budget / 1e6:g}M",
                    STARTS[start],
                    str(seeds),
                    _fmt(mean, low, high),
                    f"{part.win_rate.mean():.0%} / {part.loss_rate.mean():.0%}",
                    f"{verdict} ({bar_text})" if bar_text else "no bar in cross-play",
                ]
            )
    header = " | ".join(
        [
            "env steps",
            "exploiter",
            "seeds",
            "net score [95% CI]",
            "win / loss",
            "against the bar (scripted, flying blue)",
        ]
    )
    return markdown_table(header, rows)


KICKSTART_BLOCKS: dict[str, Block] = {
    "exploiter_kickstart": Block(
        "Table R35",
        "Stronger exploiters (results/studies/exploiter_kickstart.py): MAPPO without the death penalty trained "
        "against the paper's five h-MADDPG 3v3 seeds flying blue as one mix (the exploiters' control), from scratch "
        "and kickstarted from the pursuit rule, training seeds 10 and 11, read at 1M and 3M env steps of the same "
        "runs; net score (win rate minus loss rate) of the last three evaluations up to each budget, mean over seeds",
        (STUDY, SEEDS_TABLE),
        _kickstart,
    ),
}
