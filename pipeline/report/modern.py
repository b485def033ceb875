"""The modern baseline (issue 36): the PPO family beside the paper's learners.

Tables, written by the modern stage's after hook from its finished runs (`stages/modern.py`),
so a stage published a part at a time shows every seed that is done:

    tables/modern_curves.csv  one row per run and evaluation: algorithm, variant, scale,
                              obstacles, budget, seed, env_steps, win_rate, draw_rate, loss_rate
    tables/modern.csv         per algorithm x variant x scale x obstacles x budget (env_steps):
                              seeds, win_rate_mean, ci95_low, ci95_high, draw_rate_mean; the
                              final rate is each seed's mean of its last 3 evaluations, the
                              interval Student-t over seeds (as Table 1's); the paper's
                              h-MADDPG (runs.parquet, variant "default") beside them

A figure, drawn by `python -m pipeline figures` from those tables and runs.parquet alone:

    figures/modern.png        win rate against env steps with 95% bands, one panel per scale

and the report's Table R29 (`MODERN_BLOCKS`).
"""

from __future__ import annotations

from pathlib import Path
from types import SimpleNamespace
from typing import Any, Iterable, Mapping

import pandas as pd

from matplotlib.lines import Line2D

from pipeline.env import SCALES
from pipeline.report.blocks import NAMES, Block, Tables, _pct, _rate, _steps, _vs, learner_name, markdown_table
from pipeline.report.figures import _figure, _no_data, _steps_label
from pipeline.report.io import save_png, with_published, write_csv
from pipeline.report.table import grid_steps
from pipeline.report.stats import LAST_K, curves, final_rates, final_scores

CURVES = "tables/modern_curves.csv"
TABLE = "tables/modern.csv"
FIGURE = "figures/modern.png"
LEARNERS = ("ippo", "mappo", "hmappo")
CURVE_COLUMNS = [
    "algorithm",
    "variant",
    "scale",
    "obstacles",
    "budget",
    "seed",
    "env_steps",
    "win_rate",
    "draw_rate",
    "loss_rate",
]
KEYS = ["algorithm", "variant", "scale", "obstacles", "budget"]
TABLE_COLUMNS = ["algorithm", "variant", "scale", "obstacles", "env_steps", "seeds"] + [
    "win_rate_mean",
    "ci95_low",
    "ci95_high",
    "draw_rate_mean",
]


def variant_of(config: Mapping[str, Any]) -> str:
    """A modern run's variant: "nodeath" where the death penalty is off, else "default"."""
    return "nodeath" if config["env"].get("reward_death") == 0 else "default"


def run_curve(config: Mapping[str, Any], seed: int, run_dir: Path) -> pd.DataFrame:
    """One run's evaluations as rows of modern_curves.csv, at their evaluation grid points."""
    table = pd.read_parquet(Path(run_dir) / "eval.parquet")
    env = config["env"]
    rows = table[["env_steps", "win_rate", "draw_rate", "loss_rate"]].copy()
    rows["env_steps"] = grid_steps(rows["env_steps"], config)  # seeds averaged on one grid, as in runs.parquet
    rows.insert(0, "algorithm", config["algo"])
    rows.insert(1, "variant", variant_of(config))
    rows.insert(2, "scale", int(env["n_per_team"]))
    rows.insert(3, "obstacles", bool(env["obstacles"]))
    rows.insert(4, "budget", int(config["steps"]))
    rows.insert(5, "seed", int(seed))
    return rows[CURVE_COLUMNS]


def modern_table(curve_rows: pd.DataFrame, paper_runs: pd.DataFrame | None) -> pd.DataFrame:
    """modern.csv from the curves and, beside them, the paper's h-MADDPG at its budget."""
    parts = [curve_rows]
    if paper_runs is not None and not paper_runs.empty:
        h = paper_runs[
            (paper_runs.algorithm == "hmaddpg") & (paper_runs.variant == "default") & ~paper_runs.obstacles
        ].copy()
        h["budget"] = h.groupby("seed").env_steps.transform("max")
        parts.append(h[[c for c in CURVE_COLUMNS if c in h.columns]])
    rows = pd.concat(parts, ignore_index=True)
    wins = final_rates(rows, KEYS, "win_rate")
    draws = final_rates(rows, KEYS, "draw_rate")[KEYS + ["mean"]].rename(columns={"mean": "draw_rate_mean"})
    out = wins.merge(draws, on=KEYS).rename(
        columns={"budget": "env_steps", "mean": "win_rate_mean", "ci_low": "ci95_low", "ci_high": "ci95_high"}
    )
    return out[TABLE_COLUMNS].sort_values(["scale", "algorithm", "variant", "env_steps"], kind="stable")


def write_tables(runs: Iterable[tuple[Mapping[str, Any], int, Path]], results: Path) -> list[Path]:
    """modern_curves.csv and modern.csv from (config, seed, run folder) of every finished run,
    beside the published curves of the runs they do not cover (`with_published`)."""
    parts = [run_curve(config, seed, d) for config, seed, d in runs]
    curve_rows = pd.concat(parts, ignore_index=True) if parts else pd.DataFrame(columns=CURVE_COLUMNS)
    curve_rows = with_published(results / CURVES, curve_rows, KEYS + ["seed"])  # the runs this cache lacks
    curve_rows = curve_rows.sort_values(KEYS + ["seed", "env_steps"], kind="stable")
    paper = results / "runs.parquet"
    table = modern_table(curve_rows, pd.read_parquet(paper) if paper.is_file() else None)
    written = [results / CURVES, results / TABLE]
    write_csv(written[0], curve_rows)
    write_csv(written[1], table)
    return written


# ---- the figure -------------------------------------------------------------------------------

STYLE = {  # (algorithm, variant) -> color, line style
    ("hmaddpg", "default"): ("#1f77b4", "-"),
    ("hmappo", "default"): ("#d62728", "-"),
    ("mappo", "default"): ("#2ca02c", "-"),
    ("ippo", "default"): ("#9467bd", "-"),
    ("mappo", "nodeath"): ("#2ca02c", "--"),
    ("ippo", "nodeath"): ("#9467bd", "--"),
}


def figure_rows(results: Path) -> pd.DataFrame:
    """The figure's curves: the modern runs and the paper's h-MADDPG, at each one's budget."""
    modern = pd.read_csv(results / CURVES)
    paper = results / "runs.parquet"
    if paper.is_file():
        runs = pd.read_parquet(paper)
        h = runs[(runs.algorithm == "hmaddpg") & (runs.variant == "default") & ~runs.obstacles].copy()
        h["budget"] = h.groupby("seed").env_steps.transform("max")
        modern = pd.concat([modern, h[CURVE_COLUMNS]], ignore_index=True)
    return modern


def draw_figure(results: Path) -> list[Path]:
    """figures/modern.png where the stage has written its curves (nothing before): one row of
    panels per budget, one panel per scale."""
    if not (results / CURVES).is_file():
        return []
    rows = figure_rows(results)
    budgets = sorted(int(b) for b in rows.budget.unique())
    fig, axes = _figure(len(SCALES), len(budgets), bottom=0.16 if len(budgets) > 1 else 0.28)
    fig.subplots_adjust(hspace=0.45)  # room for each row's axis label under the row above's
    seen: dict[str, Line2D] = {}
    for r, budget in enumerate(budgets):
        for c, scale in enumerate(SCALES):
            ax = axes[r * len(SCALES) + c]
            at = rows[(rows.scale == scale) & (rows.budget == budget)]
            if at.empty:
                _no_data(ax, "no runs yet")
            for (algo, variant), (color, style) in STYLE.items():
                part = at[(at.algorithm == algo) & (at.variant == variant)]
                if part.empty:
                    continue
                band = curves(part, ["algorithm"], "win_rate")
                label = learner_name(algo, variant)
                (line,) = ax.plot(band.env_steps, band["mean"], color=color, ls=style)
                ax.fill_between(band.env_steps, band.ci_low, band.ci_high, color=color, alpha=0.15, lw=0)
                seen.setdefault(label, line)
            ax.set_title(f"{scale}v{scale}, {_steps(budget)} env steps")
            ax.set_ylim(0, 1)
            ax.xaxis.set_major_formatter(_steps_label)
            ax.set_xlabel("env steps")
            if c == 0:
                ax.set_ylabel("win rate vs heuristic")
    fig.legend(list(seen.values()), list(seen), loc="lower center", ncol=3, frameon=False)
    fig.suptitle("The PPO family beside h-MADDPG (mean over seeds, 95% t band)")
    return [save_png(results / FIGURE, fig)]


# ---- the report's table -----------------------------------------------------------------------


def _modern(t: Tables) -> str:
    table = t.frame(TABLE)
    rows = []
    for r in table.sort_values(["scale", "env_steps", "algorithm", "variant"], kind="stable").itertuples():
        mean = SimpleNamespace(mean=r.win_rate_mean, ci95_low=r.ci95_low, ci95_high=r.ci95_high)
        name = learner_name(r.algorithm, r.variant)
        rows.append([_vs(r.scale), name, _steps(r.env_steps), str(r.seeds), _rate(mean), _pct(r.draw_rate_mean)])
    return markdown_table(
        "scale | learner | env steps | seeds | final win rate vs heuristic [95% CI] | draw rate", rows
    )


STUDY = "studies/baseline_collapse.csv"
COLLAPSED = 0.75
"""A run whose final draw rate is at least this has collapsed into draws (Table R4's threshold)."""


def _collapse(t: Tables) -> str:
    study = t.frame(STUDY).rename(columns={"n_per_team": "scale"})
    keys = ["algo", "scale", "variant"]
    wins = final_rates(study, keys, "win_rate")
    draws = final_scores(study, keys, "draw_rate")
    rows = []
    for r in wins.sort_values(["scale", "algo", "variant"], ascending=[False, False, True]).itertuples():
        mine = draws[(draws.algo == r.algo) & (draws.scale == r.scale) & (draws.variant == r.variant)].score
        rate = SimpleNamespace(mean=r.mean, ci95_low=r.ci_low, ci95_high=r.ci_high)
        rows.append(
            [
                NAMES.get(r.algo, {"maddpg": "MADDPG", "iddpg": "i-DDPG"}.get(r.algo, r.algo)),
                _vs(r.scale),
                "paper's (-1 for dying)" if r.variant == "paper" else "no death penalty",
                str(r.seeds),
                _rate(rate),
                _pct(mine.mean()),
                f"{int((mine >= COLLAPSED).sum())} of {len(mine)}",
            ]
        )
    header = "learner | scale | reward | seeds | final win rate [95% CI] | final draw rate | seeds with >= 75% draws"
    return markdown_table(header, rows)


MODERN_BLOCKS: dict[str, Block] = {
    "baseline_collapse": Block(
        "Table R30",
        "Why the flat baselines collapse (results/studies/baseline_collapse.py): i-DDPG and MADDPG with the "
        "paper's reward and with the death penalty off, training seeds 10 and up, 500k env steps, evaluated every "
        "50k on the 100 fixed episodes against the heuristic (each seed's mean of its last 3 evaluations; mean over "
        "seeds [Student-t 95%])",
        (STUDY,),
        _collapse,
    ),
    "modern": Block(
        "Table R29",
        "The PPO family (stage modern) beside the paper's h-MADDPG: final win rate against the heuristic "
        f"(each seed's mean of its last {LAST_K} evaluations on 100 episodes; mean over seeds [Student-t 95%]) "
        "and the final draw rate, without obstacles",
        (TABLE,),
        _modern,
    ),
}


def best_per_scale(table: pd.DataFrame) -> dict[int, pd.Series]:
    """The best new learner at each scale (any variant and budget), by its final win rate."""
    new = table[table.algorithm.isin(LEARNERS)]
    return {int(s): part.loc[part.win_rate_mean.idxmax()] for s, part in new.groupby("scale")} if len(new) else {}
