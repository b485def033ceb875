"""Table 1 (final win rates beside the paper's) and the aggregate across tasks.

results/tables/table1.csv, one row per (scale, obstacles, algorithm) for the paper's scales
(and any other scale in the runs table), obstacles False then True, algorithms in TABLE1_ALGORITHMS
order; exactly the columns

    scale, obstacles, algorithm, win_rate_mean, ci95_low, ci95_high, seeds, paper_win_rate

Learners: the final win rate of variant "default" (`learner_rates`: per seed the mean of its
last 3 evaluations, mean over seeds, Student-t 95% interval clipped to [0, 1]). References:
the mean over reference seeds of their win rate with the same interval (`reference_rates`).
The same rates, per variant and budget, make the `finals` command's table
(`pipeline.analysis.finals`). Rates are fractions;
win_rate_mean and the interval are empty and seeds 0 where there are no runs; paper_win_rate
is empty where the paper gives no number (every obstacle row, the references).

results/tables/aggregate.csv: for the settings no obstacles, obstacles and all (the tasks are
scale x obstacles), the IQM of each learner's final scores with a stratified-bootstrap 95%
interval, and the probability that h-MADDPG's final score beats each baseline's, with its
interval (`stats`). Columns: setting, metric (iqm | prob_improvement), algorithm, baseline,
value, ci95_low, ci95_high, tasks, runs.
"""

from __future__ import annotations

import os
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pandas as pd

from pipeline.env import SCALES
from pipeline.report import stats
from pipeline.report.io import write_csv, write_text
from pipeline.report.table import ALGORITHMS, REFERENCE_POLICIES

TABLE1_COLUMNS = [
    "scale",
    "obstacles",
    "algorithm",
    "win_rate_mean",
    "ci95_low",
    "ci95_high",
    "seeds",
    "paper_win_rate",
]
TABLE1_ALGORITHMS = ALGORITHMS + REFERENCE_POLICIES
# Paper section 5.2, without obstacles; the paper gives no numbers with obstacles.
PAPER_WIN_RATES: dict[tuple[int, bool, str], float] = {
    (3, False, "hmaddpg"): 0.87,
    (3, False, "iddpg"): 0.82,
    (3, False, "maddpg"): 0.66,
    (5, False, "hmaddpg"): 0.88,
    (5, False, "iddpg"): 0.70,
    (5, False, "maddpg"): 0.50,
    (10, False, "hmaddpg"): 0.91,
    (10, False, "iddpg"): 0.57,
    (10, False, "maddpg"): 0.59,
}
NAMES = {
    "hmaddpg": "h-MADDPG",
    "maddpg": "MADDPG",
    "iddpg": "i-DDPG",
    "expert": "expert (macro rules)",
    "random": "random macros",
}
AGGREGATE_COLUMNS = ["setting", "metric", "algorithm", "baseline", "value", "ci95_low", "ci95_high", "tasks", "runs"]
SETTINGS = {"no_obstacles": (False,), "obstacles": (True,), "all": (False, True)}


RATE_COLUMNS = ["seeds", "per_seed", "mean", "ci95_low", "ci95_high"]
_NO_RUNS = SimpleNamespace(mean=np.nan, ci95_low=np.nan, ci95_high=np.nan, seeds=0)


def learner_rates(runs: pd.DataFrame, keys: list[str]) -> pd.DataFrame:
    """keys + RATE_COLUMNS, one row per configuration (a group of `keys`, in order): a seed's
    final rate is the mean of its last 3 evaluations (`stats.final_scores`)."""
    return _rates(stats.final_scores(runs, keys), keys)


def reference_rates(refs: pd.DataFrame, keys: list[str]) -> pd.DataFrame:
    """`learner_rates` of the references, whose seeds have one evaluation each."""
    return _rates(refs.rename(columns={"win_rate": "score"}), keys)


def _rates(scores: pd.DataFrame, keys: list[str]) -> pd.DataFrame:
    """The seeds' scores of each configuration ("seed:score" in seed order), their mean and
    its Student-t 95% interval (`stats.t_interval`)."""
    rows = []
    for key, part in scores.groupby(keys, sort=True):
        part = part.sort_values("seed")
        mean, low, high, n = stats.t_interval(part["score"].to_numpy())
        per_seed = " / ".join(f"{s}:{v:.2f}" for s, v in zip(part["seed"], part["score"]))
        rows.append(
            {**dict(zip(keys, key)), "seeds": n, "per_seed": per_seed, "mean": mean, "ci95_low": low, "ci95_high": high}
        )
    return pd.DataFrame(rows, columns=keys + RATE_COLUMNS)


def table1(runs: pd.DataFrame, refs: pd.DataFrame | None) -> pd.DataFrame:
    """The Table 1 frame (module docstring)."""
    keys = ["algorithm", "scale", "obstacles"]
    rates = [learner_rates(runs[runs["variant"] == "default"], keys)]
    if refs is not None:
        rates.append(reference_rates(refs, keys))
    found = {
        (r.algorithm, int(r.scale), bool(r.obstacles)): r for frame in rates for r in frame.itertuples(index=False)
    }
    seen = {int(s) for s in runs["scale"]} | ({int(s) for s in refs["scale"]} if refs is not None else set())
    scales = sorted(set(SCALES) | seen)
    rows = []
    for obstacles in (False, True):
        for scale in scales:
            for algo in TABLE1_ALGORITHMS:
                r = found.get((algo, scale, obstacles), _NO_RUNS)
                rows.append(
                    {
                        "scale": scale,
                        "obstacles": obstacles,
                        "algorithm": algo,
                        "win_rate_mean": r.mean,
                        "ci95_low": r.ci95_low,
                        "ci95_high": r.ci95_high,
                        "seeds": int(r.seeds),
                        "paper_win_rate": PAPER_WIN_RATES.get((scale, obstacles, algo), np.nan),
                    }
                )
    out = pd.DataFrame(rows, columns=TABLE1_COLUMNS)
    return out.astype(
        {
            "scale": np.int64,
            "obstacles": bool,
            "seeds": np.int64,
            "win_rate_mean": float,
            "ci95_low": float,
            "ci95_high": float,
            "paper_win_rate": float,
        }
    )


def _pct(x: float) -> str:
    return f"{100 * x:.0f}%"


def table1_markdown(t1: pd.DataFrame) -> str:
    lines = [
        "# Table 1: final win rates, paper vs. this replication",
        "",
        "Ours: mean over seeds of each seed's last 3 evaluations (the right end of the window-3",
        "curves), with the Student-t 95% interval over seeds in brackets; `n` is the number of seeds.",
        "The paper gives no numbers with obstacles, nor for the references.",
        "",
    ]
    for obstacles in (False, True):
        lines += [
            f"## {'With' if obstacles else 'Without'} obstacles",
            "",
            "| scale | algorithm | paper | ours [95% CI] | n |",
            "| --- | --- | --- | --- | --- |",
        ]
        for r in t1[t1["obstacles"] == obstacles].itertuples(index=False):
            paper = _pct(r.paper_win_rate) if np.isfinite(r.paper_win_rate) else "-"
            ours = (
                f"{_pct(r.win_rate_mean)} [{100 * r.ci95_low:.0f}, {100 * r.ci95_high:.0f}]"
                if np.isfinite(r.win_rate_mean)
                else "no runs"
            )
            lines.append(f"| {r.scale}v{r.scale} | {NAMES[r.algorithm]} | {paper} | {ours} | {r.seeds} |")
        lines.append("")
    return "\n".join(lines)


def aggregate(runs: pd.DataFrame, reps: int = stats.BOOTSTRAP_REPS, seed: int = stats.BOOTSTRAP_SEED) -> pd.DataFrame:
    """The aggregate frame (module docstring)."""
    scores = stats.final_scores(runs[runs["variant"] == "default"], ["algorithm", "scale", "obstacles"])
    rows = []
    for setting, obstacle_values in SETTINGS.items():
        part = scores[scores["obstacles"].isin(obstacle_values)] if not scores.empty else scores
        per_algo = {a: stats.task_scores(part, a) if not part.empty else {} for a in ALGORITHMS}
        for algo in ALGORITHMS:
            ts = per_algo[algo]
            value, lo, hi = stats.iqm_bootstrap(ts, reps, seed)
            rows.append(
                {
                    "setting": setting,
                    "metric": "iqm",
                    "algorithm": algo,
                    "baseline": "",
                    "value": value,
                    "ci95_low": lo,
                    "ci95_high": hi,
                    "tasks": len(ts),
                    "runs": sum(len(v) for v in ts.values()),
                }
            )
        for base in ALGORITHMS[1:]:
            x, y = per_algo["hmaddpg"], per_algo[base]
            common = sorted(set(x) & set(y))
            value, lo, hi = stats.poi_bootstrap(x, y, reps, seed)
            rows.append(
                {
                    "setting": setting,
                    "metric": "prob_improvement",
                    "algorithm": "hmaddpg",
                    "baseline": base,
                    "value": value,
                    "ci95_low": lo,
                    "ci95_high": hi,
                    "tasks": len(common),
                    "runs": sum(len(x[t]) + len(y[t]) for t in common),
                }
            )
    out = pd.DataFrame(rows, columns=AGGREGATE_COLUMNS)
    return out.astype({"tasks": np.int64, "runs": np.int64})


def aggregate_markdown(agg: pd.DataFrame) -> str:
    def cell(r) -> str:
        if not np.isfinite(r.value):
            return "no runs"
        return f"{r.value:.2f} [{r.ci95_low:.2f}, {r.ci95_high:.2f}]"

    lines = [
        "# Aggregate over tasks (task = scale x obstacles)",
        "",
        "IQM: interquartile mean of the final win rates of every (task, seed) run; P(h-MADDPG > X):",
        "probability of improvement (Agarwal et al. 2021), per task over seed pairs, averaged over tasks.",
        f"95% intervals: stratified bootstrap over seeds within tasks, {stats.BOOTSTRAP_REPS} replicates, "
        f"seed {stats.BOOTSTRAP_SEED}.",
        "",
        "| setting | statistic | value [95% CI] | tasks | runs |",
        "| --- | --- | --- | --- | --- |",
    ]
    for r in agg.itertuples(index=False):
        what = f"IQM {NAMES[r.algorithm]}" if r.metric == "iqm" else f"P({NAMES[r.algorithm]} > {NAMES[r.baseline]})"
        lines.append(f"| {r.setting.replace('_', ' ')} | {what} | {cell(r)} | {r.tasks} | {r.runs} |")
    return "\n".join(lines) + "\n"


def build_tables(runs: pd.DataFrame, refs: pd.DataFrame | None, out_dir: str | os.PathLike) -> list[Path]:
    """Write table1.csv/.md and aggregate.csv/.md into `out_dir`; returns the paths."""
    out_dir = Path(out_dir)
    t1 = table1(runs, refs)
    agg = aggregate(runs)
    return [
        write_csv(out_dir / "table1.csv", t1),
        write_text(out_dir / "table1.md", table1_markdown(t1)),
        write_csv(out_dir / "aggregate.csv", agg),
        write_text(out_dir / "aggregate.md", aggregate_markdown(agg)),
    ]
