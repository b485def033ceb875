"""The report's result tables: each block of results/REPORT.md and the README, a pure function of
the committed tables of one results folder (`Tables`), registered with its label, title and
source files in RESULT_BLOCKS. `pipeline.report.markdown` writes them between their markers,
captioned, beside its own block, the index of results/.

Every number is formatted here, by the helpers below: rates as percentages ("85% [80, 90]",
Student-t 95% intervals over seeds), differences in points, env steps as "400k" or "1M".
"""

from __future__ import annotations

import itertools
import re
import statistics
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable, Iterator

import numpy as np
import pandas as pd

from pipeline.env import SCALES
from pipeline.report.crossplay import (
    ROBUST_HOME,
    ROBUST_LEFT_OUT,
    ROBUST_PANEL,
    UNTACTICAL,
    robust_label,
    scripted_panel,
    wilson,
)
from pipeline.report.stats import final_scores, t_interval
from pipeline.report.table import ReportError

LEARNERS = ("hmaddpg", "maddpg", "iddpg")
POLICIES = LEARNERS + ("expert", "random")
NAMES = {
    "hmaddpg": "h-MADDPG",
    "maddpg": "MADDPG",
    "iddpg": "i-DDPG",
    "expert": "expert macros",
    "random": "random macros",
    "expert (scripted low level)": "expert macros, scripted low level",
    "random (scripted low level)": "random macros, scripted low level",
    "ippo": "IPPO",
    "mappo": "MAPPO",
    "hmappo": "h-MAPPO",
}


def learner_name(algo: str, variant: str = "default") -> str:
    """A learner's name in the tables, figures and ratings, e.g. "MAPPO (no death penalty)"."""
    return NAMES.get(algo, algo) + (" (no death penalty)" if variant == "nodeath" else "")


VARIANTS = {
    "default": "h-MADDPG (both masks)",
    "no_action_mask": "no action masking",
    "no_death_mask": "no death masking",
    "concat_obs": "concatenated observations",
}
INTERVALS = (1, 3, 5, 7, 10)
INTERVAL_VARIANTS = {
    ("default" if n == 5 else f"interval_{n}"): (f"n = {n} (default)" if n == 5 else f"n = {n}") for n in INTERVALS
}
DRAW_COLLAPSE = 0.75  # a run that ends with at least this draw rate avoids combat
PLATEAU_EXIT = 0.75  # the win rate that marks leaving the Cruise/Chase plateau
GOAL_RATE, GOAL_HALF_WIDTH = 0.90, 0.05  # the project's goal for h-MADDPG at every scale (DESIGN.md section 3)
CURVE_POINTS = (100_000, 200_000, 400_000, 1_000_000)
# DESIGN.md section 3, the prototype's calibration (reference values, as the paper's are in table1.py)
DESIGN_PROTOTYPE = {
    ("heuristic", 3): "43-45% (8-12% draws)",
    ("heuristic", 5): "43-45% (8-12% draws)",
    ("heuristic", 10): "43-45% (8-12% draws)",
    ("pursuit", 3): "49%",
    ("pursuit", 5): "54%",
    ("pursuit", 10): "73%",
}
DONE_RE = re.compile(r"\] done  (?P<stage>[a-z_]+)/(?P<name>\S+?)(?:_s\d+)? in (?P<seconds>[0-9.]+)s")


class Tables:
    """The committed files of one results folder, each read once; a missing one is a ReportError
    that names the command that writes it (`writer_of`, from a path relative to the folder)."""

    def __init__(self, results: Path, writer_of: Callable[[str], str | None]):
        self.results = Path(results)
        self._writer_of = writer_of
        self._frames: dict[str, pd.DataFrame] = {}
        self._texts: dict[str, list[str]] = {}

    def path(self, rel: str) -> Path:
        path = self.results / rel
        if not path.is_file():
            raise ReportError(f"{path} does not exist (written by {self._writer_of(rel) or 'no known command'})")
        return path

    def frame(self, rel: str) -> pd.DataFrame:
        if rel not in self._frames:
            path = self.path(rel)
            try:
                self._frames[rel] = pd.read_parquet(path) if rel.endswith(".parquet") else pd.read_csv(path)
            except (OSError, ValueError) as err:
                raise ReportError(f"cannot read {path}: {err}") from None
        return self._frames[rel].copy()

    def text(self, pattern: str) -> list[str]:
        """The contents of the files matching a glob pattern, in path order."""
        if pattern not in self._texts:
            self._texts[pattern] = [p.read_text() for p in sorted(self.results.glob(pattern)) if p.is_file()]
        return list(self._texts[pattern])


@dataclass(frozen=True)
class Block:
    label: str  # what the prose cites: "Table R4"
    title: str
    sources: tuple[str, ...]  # files (or glob patterns) relative to the results folder
    render: Callable[[Tables], str]  # the table (and any generated notes), without label and caption


RESULT_BLOCKS: dict[str, Block] = {}


def _block(name: str, label: str, title: str, *sources: str):
    def register(fn: Callable[[Tables], str]) -> Callable[[Tables], str]:
        RESULT_BLOCKS[name] = Block(label, title, sources, fn)
        return fn

    return register


# ---- formatting ---------------------------------------------------------------------------------


def _finite(x) -> bool:
    return x is not None and not (isinstance(x, float) and np.isnan(x)) and bool(np.isfinite(x))


def _pct(x) -> str:
    return f"{100 * x:.0f}%" if _finite(x) else "-"


def _pct1(x) -> str:
    return f"{100 * x:.1f}%"


def _rate(r) -> str:
    """A row's mean rate [its 95% CI] ("85% [80, 90]"); "no runs" without a row or a mean."""
    if r is None or not _finite(r.mean):
        return "no runs"
    return _pct(r.mean) + (f" [{100 * r.ci95_low:.0f}, {100 * r.ci95_high:.0f}]" if _finite(r.ci95_low) else "")


def _within(x, r) -> bool:
    return r.ci95_low <= x <= r.ci95_high


def _num(x, digits: int = 2) -> str:
    return f"{x:.{digits}f}" if _finite(x) else "-"


def _num_ci(values, digits: int = 2) -> str:
    """Mean [Student-t 95% CI] of a count per episode (never below 0)."""
    mean, low, high, n = t_interval(values, bounds=(0.0, np.inf))
    if n == 0:
        return "-"
    return f"{mean:.{digits}f} [{low:.{digits}f}, {high:.{digits}f}]" if n > 1 else f"{mean:.{digits}f}"


def _points(x) -> str:
    return f"{100 * x:+.0f}" if _finite(x) else "-"


def _steps(n) -> str:
    n = int(n)
    if n >= 1_000_000 and n % 100_000 == 0:
        return f"{n / 1e6:g}M"
    return f"{n // 1000}k" if n % 1000 == 0 else f"{n:,}"


def _vs(scale) -> str:
    return f"{scale}v{scale}"


def _yes(flag) -> str:
    return "yes" if flag else "no"


def _slash(values, fmt: Callable[[Any], str] = _num) -> str:
    return " / ".join(fmt(x) for x in values)


def _per_seed(finals_row) -> str:
    """finals.csv's "0:0.83 / 1:0.87" as "0.83 / 0.87" (seeds in order)."""
    return " / ".join(part.split(":", 1)[1] for part in str(finals_row.per_seed).split(" / "))


def markdown_table(header: str | list[str], rows: list[list[Any]]) -> str:
    """A markdown table; `header` is its columns, or one string of them joined by " | "."""
    columns = header.split(" | ") if isinstance(header, str) else header
    lines = ["| " + " | ".join(columns) + " |", "| " + " | ".join("---" for _ in columns) + " |"]
    lines += ["| " + " | ".join(str(c) for c in row) + " |" for row in rows]
    return "\n".join(lines)


def _at(table: pd.DataFrame, key: tuple, column: str, digits: int = 2) -> str:
    """A cell of an indexed table; "-" where the table has no row `key`."""
    return _num(table.loc[key, column], digits) if key in table.index else "-"


def _paragraphs(*parts: str) -> str:
    return "\n\n".join(parts)


# ---- the committed tables, by key ---------------------------------------------------------------


def _finals(t: Tables, rel: str = "tables/finals.csv") -> dict[tuple, Any]:
    """(algorithm, scale, obstacles, variant) -> the row of a finals table."""
    f = t.frame(rel)
    return {(r.algorithm, int(r.scale), bool(r.obstacles), r.variant): r for r in f.itertuples(index=False)}


def _final(finals: dict[tuple, Any], algo: str, scale: int, obstacles: bool, variant: str | None = None):
    """A policy's published finals row: a learner's default variant, a macro policy's reference."""
    if variant is None:
        variant = "default" if algo in LEARNERS else "reference"
    return finals.get((algo, scale, obstacles, variant))


def _table1(t: Tables, rel: str = "tables/table1.csv") -> dict[tuple, Any]:
    """(algorithm, scale, obstacles) -> the row of a Table 1, its mean win rate as `mean`."""
    t1 = t.frame(rel).rename(columns={"win_rate_mean": "mean"})
    return {(r.algorithm, int(r.scale), bool(r.obstacles)): r for r in t1.itertuples(index=False)}


# ---- the blocks, by label -----------------------------------------------------------------------


@_block(
    "table1",
    "Table 1",
    "Final win rates (paper profile, 5 seeds): ours with the Student-t 95% interval over "
    "seeds, the paper's in parentheses",
    "tables/table1.csv",
)
def _table1_block(t: Tables) -> str:
    t1 = _table1(t)
    rows = [
        [_vs(scale), _yes(obstacles)]
        + [_rate(r) + _paper(r) for r in (t1.get((a, scale, obstacles)) for a in POLICIES)]
        for obstacles in (False, True)
        for scale in SCALES
    ]
    header = "scale | obstacles | h-MADDPG (paper) | MADDPG (paper) | i-DDPG (paper) | expert macros | random macros"
    return markdown_table(header, rows)


def _paper(r) -> str:
    return f" ({_pct(r.paper_win_rate)})" if r is not None and _finite(r.paper_win_rate) else ""


@_block(
    "calibration",
    "Table R1",
    "Scripted red teams against the blue heuristic (1,000 episodes per row, seed 20000) beside DESIGN.md's prototype",
    "tables/calibration.csv",
)
def _calibration(t: Tables) -> str:
    c = t.frame("tables/calibration.csv")
    rows = [
        [r.red_policy, _vs(r.n_per_team), _yes(r.obstacles)]
        + [_pct1(r.win_rate), _pct1(r.draw_rate), _pct1(r.loss_rate), f"{r.mean_length:.0f}"]
        + [_num(r.red_lost), _num(r.blue_lost), f"{r.red_crashed:.2f} / {r.blue_crashed:.2f}"]
        + [DESIGN_PROTOTYPE.get((r.red_policy, int(r.n_per_team)), "") if not r.obstacles else ""]
        for r in c.itertuples(index=False)
    ]
    half = float((1.96 * np.sqrt(c["win_rate"] * (1 - c["win_rate"]) / c["episodes"])).max())
    header = (
        "red policy | scale | obstacles | win | draw | loss | mean length | red lost | blue lost | "
        "crashes (red / blue) | DESIGN.md prototype"
    )
    return _paragraphs(
        markdown_table(header, rows), f"Largest 95% binomial half-width of a win rate here: {100 * half:.1f} points."
    )


@_block(
    "table1_seeds",
    "Table R2",
    "Final win rates without obstacles per seed (seeds 0-4), and whether the paper's value lies inside our interval",
    "tables/finals.csv",
    "tables/table1.csv",
)
def _table1_seeds(t: Tables) -> str:
    finals, t1 = _finals(t), _table1(t)
    rows = []
    for scale, algo in itertools.product(SCALES, POLICIES):
        f, r = _final(finals, algo, scale, False), t1.get((algo, scale, False))
        if f is not None and r is not None:
            inside = _yes(_within(r.paper_win_rate, r)) if _finite(r.paper_win_rate) else "-"
            rows.append([_vs(scale), NAMES[algo], _pct(r.paper_win_rate), _rate(r), _per_seed(f), inside])
    met = [
        _vs(s)
        for s in SCALES
        if (r := t1.get(("hmaddpg", s, False))) is not None
        and r.mean >= GOAL_RATE
        and (r.ci95_high - r.ci95_low) / 2 <= GOAL_HALF_WIDTH
    ]
    return _paragraphs(
        markdown_table("scale | algorithm | paper | ours [95% CI] | per seed | paper inside our CI", rows),
        f"The goal for h-MADDPG, a final win rate of at least {GOAL_RATE:.0%} with a CI half-width of at "
        f"most {100 * GOAL_HALF_WIDTH:.0f} points at every scale, is met at: {', '.join(met) or 'no scale'}.",
    )


@_block(
    "aggregate",
    "Table R3",
    "Aggregate over tasks (task = scale x obstacles): IQM of the final win rates and "
    "probability of improvement, stratified-bootstrap 95% intervals",
    "tables/aggregate.csv",
)
def _aggregate(t: Tables) -> str:
    a = t.frame("tables/aggregate.csv").fillna({"baseline": ""})
    cell = {
        (r.setting, r.metric, r.algorithm, r.baseline): f"{r.value:.2f} [{r.ci95_low:.2f}, {r.ci95_high:.2f}]"
        if _finite(r.value)
        else "no runs"
        for r in a.itertuples(index=False)
    }
    rows = [
        [setting.replace("_", " ")]
        + [cell.get((setting, "iqm", algo, ""), "-") for algo in LEARNERS]
        + [cell.get((setting, "prob_improvement", "hmaddpg", base), "-") for base in ("iddpg", "maddpg")]
        for setting in ("no_obstacles", "obstacles", "all")
    ]
    return markdown_table(
        "setting | IQM h-MADDPG | IQM MADDPG | IQM i-DDPG | P(h-MADDPG > i-DDPG) | P(h-MADDPG > MADDPG)", rows
    )


@_block(
    "baseline_outcomes",
    "Table R4",
    f"How the baselines' runs end: each seed's final win and draw rates "
    f"(mean of its last 3 evaluations), and the runs that end with at least {DRAW_COLLAPSE:.0%} draws",
    "runs.parquet",
)
def _baseline_outcomes(t: Tables) -> str:
    runs = t.frame("runs.parquet")
    runs = runs[runs["algorithm"].isin(["maddpg", "iddpg"]) & (runs["variant"] == "default")]
    keys = ["algorithm", "scale", "obstacles"]
    scores = {
        v: final_scores(runs, keys, v).set_index(keys + ["seed"])["score"]
        for v in ("win_rate", "draw_rate", "loss_rate")
    }
    rows, counts = [], []
    for obstacles in (False, True):
        collapsed = total = 0
        for algo, scale in itertools.product(("maddpg", "iddpg"), SCALES):
            try:
                win, draw, loss = (scores[v].loc[(algo, scale, obstacles)] for v in scores)
            except KeyError:
                continue
            drawn = draw.index[draw >= DRAW_COLLAPSE]
            collapsed, total = collapsed + len(drawn), total + len(draw)
            rows.append(
                [NAMES[algo], _vs(scale), _yes(obstacles), _slash(win), _slash(draw)]
                + [", ".join(str(s) for s in drawn) or "none", _num(loss.mean())]
            )
        counts.append(f"{collapsed} of {total} {'with' if obstacles else 'without'} obstacles")
    header = (
        "algorithm | scale | obstacles | final win rate per seed | final draw rate per seed | "
        f"seeds with >= {DRAW_COLLAPSE:.0%} draws | mean final loss rate"
    )
    return _paragraphs(
        markdown_table(header, rows), f"Runs ending with at least {DRAW_COLLAPSE:.0%} draws: {', '.join(counts)}."
    )


@_block(
    "plateau",
    "Table R5",
    f"When h-MADDPG leaves its first plateau: the env steps of each seed's first "
    f"evaluation at a win rate of at least {PLATEAU_EXIT:.2f}",
    "runs.parquet",
)
def _plateau(t: Tables) -> str:
    runs = t.frame("runs.parquet")
    rows = []
    for stage, obstacles in (("train_high", False), ("obstacles", True)):
        h = runs[(runs["algorithm"] == "hmaddpg") & (runs["variant"] == "default") & (runs["stage"] == stage)]
        for scale in SCALES:
            part = h[h["scale"] == scale]
            if part.empty:
                continue
            first = {s: g.loc[g["win_rate"] >= PLATEAU_EXIT, "env_steps"].min() for s, g in part.groupby("seed")}
            reached = [v for v in first.values() if _finite(v)]
            rows.append(
                [_vs(scale), _yes(obstacles), _slash(first.values(), lambda v: _steps(v) if _finite(v) else "never")]
                + [_steps(max(reached)) if reached else "-", str(len(first) - len(reached))]
            )
    return markdown_table("scale | obstacles | first at the mark, per seed | latest | seeds that never reach it", rows)


@_block(
    "logit_reg_finals",
    "Table R6",
    "h-MADDPG's final win rates with the high level's logit penalty at 1e-3 "
    "(the first 5-seed run) and at 1e-2 (the published runs), no obstacles",
    "tables/finals_hmaddpg_logit_reg_1e-3.csv",
    "tables/finals.csv",
)
def _logit_reg_finals(t: Tables) -> str:
    old, new = _finals(t, "tables/finals_hmaddpg_logit_reg_1e-3.csv"), _finals(t)
    pairs = [(s, _final(old, "hmaddpg", s, False), _final(new, "hmaddpg", s, False)) for s in SCALES]
    rows = [
        [_vs(s), _rate(a), _per_seed(a), _rate(b), _per_seed(b), _points(b.mean - a.mean)]
        for s, a, b in pairs
        if a is not None and b is not None
    ]
    return markdown_table(
        "scale | 1e-3 [95% CI] | 1e-3 per seed | 1e-2 [95% CI] | 1e-2 per seed | change (points)", rows
    )


@_block(
    "logit_reg_tuning",
    "Table R7",
    "Choosing the logit penalty on training seeds (never the reported 0-4): "
    "each run's training win rate, greedy evaluation win rate and Escape share at its last evaluation "
    "(400k env steps)",
    "studies/tuning_logit_reg.csv",
)
def _logit_reg_tuning(t: Tables) -> str:
    d = t.frame("studies/tuning_logit_reg.csv")
    last = d.sort_values("env_steps", kind="stable").groupby(["scale", "seed", "logit_reg"]).tail(1)
    regs = sorted(last["logit_reg"].unique())
    columns = list(itertools.product(("train_win_rate", "win_rate", "escape_share"), regs))
    rows = []
    for scale, part in last.groupby("scale", sort=True):
        table = part.set_index(["seed", "logit_reg"])
        for seed in sorted(part["seed"].unique()):
            rows.append([_vs(scale), str(seed)] + [_at(table, (seed, reg), col) for col, reg in columns])
        rows.append(
            [_vs(scale), "mean"] + [_num(part.loc[part["logit_reg"] == reg, col].mean()) for col, reg in columns]
        )
    header = ["scale", "seed"] + [
        f"{what} {reg:g}" for what, reg in itertools.product(("training win", "evaluation win", "Escape share"), regs)
    ]
    return markdown_table(header, rows)


@_block(
    "obstacles",
    "Table R8",
    "Final win rates with and without obstacles (5 seeds; h-MADDPG per seed)",
    "tables/table1.csv",
    "tables/finals.csv",
)
def _obstacles(t: Tables) -> str:
    t1, finals = _table1(t), _finals(t)
    rows = []
    for scale, algo in itertools.product(SCALES, POLICIES):
        w, wo = t1.get((algo, scale, True)), t1.get((algo, scale, False))
        if w is not None and wo is not None:
            f = _final(finals, algo, scale, True)
            seeds = _per_seed(f) if f is not None and algo == "hmaddpg" else ""
            rows.append([_vs(scale), NAMES[algo], _rate(w), seeds, _rate(wo), _points(w.mean - wo.mean)])
    return markdown_table(
        "scale | algorithm | with obstacles [95% CI] | per seed | without [95% CI] | change (points)", rows
    )


@_block(
    "crashes",
    "Table R9",
    "How red UAVs are lost with obstacles: each run's final greedy policy replayed on "
    "its 100 evaluation episodes, per episode, mean over 5 seeds",
    "tables/crashes.csv",
)
def _crashes(t: Tables) -> str:
    c = t.frame("tables/crashes.csv")
    rows, means = [], {}
    for (scale, algo), part in c.groupby(["scale", "algorithm"], sort=True):
        crashed, lost = part["red_crashed"].mean(), part["red_lost"].mean()
        means[(algo, scale)] = crashed
        rows.append(
            [_vs(scale), NAMES.get(algo, algo), str(len(part)), _num(part["win_rate"].mean())]
            + [_num_ci(part["red_crashed"]), _pct(crashed / scale), _pct(crashed / lost) if lost else "-"]
            + [_num(part["blue_crashed"].mean())]
        )
    policies = ("hmaddpg", "expert", "expert (scripted low level)")
    diff = [
        [_vs(s)]
        + [_num(means.get((p, s))) for p in policies]
        + [_num(means.get(("hmaddpg", s), np.nan) - means.get(("expert", s), np.nan))]
        for s in SCALES
    ]
    return _paragraphs(
        markdown_table(
            "scale | policy | seeds | win rate | red crashed [95% CI] | of the team | of red losses | blue crashed",
            rows,
        ),
        "The skills' share and the high level's: red crashes per episode",
        markdown_table(
            "scale | h-MADDPG | expert macros over the same skills | expert macros, scripted low level | "
            "h-MADDPG minus expert over the skills",
            diff,
        ),
    )


@_block(
    "obstacle_guard",
    "Table R10",
    "The obstacle guard (3v3 with obstacles, training seeds 10-12, 1M env "
    "steps): final training win rate, and on 200 calibration episodes (seed 20000) the win rate, red crashes "
    "and red losses per episode",
    "studies/study_obstacle_guard.csv",
)
def _obstacle_guard(t: Tables) -> str:
    g = t.frame("studies/study_obstacle_guard.csv")
    rows = []
    for (trained, over), part in g.groupby(["trained", "evaluated_over"], sort=False):
        part = part.sort_values("seed")
        rows.append(
            [f"over {trained}", f"over {over}", _slash(part["seed"], str), _num(part["train_win_rate_final"].mean(), 3)]
            + [f"{_num(part['calib_win_rate'].mean())} ({_slash(part['calib_win_rate'])})"]
            + [_num(part["calib_red_crashes_per_episode"].mean(), 3), _num(part["calib_red_lost_per_episode"].mean())]
        )
    header = (
        "high level trained | evaluated | seeds | training win rate | calibration win rate (per seed) | "
        "red crashes | red lost"
    )
    return markdown_table(header, rows)


def _variant_finals(t: Tables, variants: dict[str, str], column: str, base_name: str) -> str:
    """h-MADDPG's final win rate per scale and variant without obstacles, against the default's."""
    finals, rows = _finals(t), []
    for scale in SCALES:
        base = _final(finals, "hmaddpg", scale, False)
        for variant, name in variants.items():
            f = _final(finals, "hmaddpg", scale, False, variant)
            if f is None or base is None:
                continue
            change = outside = overlap = "-"
            if variant != "default":
                change, outside = _points(f.mean - base.mean), _yes(not _within(f.mean, base))
                overlap = _yes(f.ci95_low <= base.ci95_high and base.ci95_low <= f.ci95_high)
            rows.append([_vs(scale), name, _rate(f), _per_seed(f), change, outside, overlap])
    header = (
        f"scale | {column} | final [95% CI] | per seed | change vs {base_name} (points) | "
        f"mean outside {base_name}'s CI | CIs overlap"
    )
    return markdown_table(header, rows)


def _curves(t: Tables, variants: dict[str, str]) -> str:
    """h-MADDPG's mean win rate at CURVE_POINTS per scale and variant, and its final draw and
    loss rates, without obstacles."""
    runs = t.frame("runs.parquet")
    runs = runs[
        (runs["algorithm"] == "hmaddpg")
        & ~runs["obstacles"]
        & runs["variant"].isin(list(variants))
        & ((runs["variant"] != "default") | (runs["stage"] == "train_high"))
    ]
    keys = ["scale", "variant"]
    at = runs[runs["env_steps"].isin(CURVE_POINTS)].groupby(keys + ["env_steps"])["win_rate"].mean()
    ends = {v: final_scores(runs, keys, v).groupby(keys)["score"].mean() for v in ("draw_rate", "loss_rate")}
    rows = [
        [_vs(scale), name]
        + [_num(at.get((scale, variant, s), np.nan)) for s in CURVE_POINTS]
        + [_num(ends[v][(scale, variant)]) for v in ("draw_rate", "loss_rate")]
        for scale, (variant, name) in itertools.product(SCALES, variants.items())
        if (scale, variant) in ends["draw_rate"].index
    ]
    header = ["scale", "variant"] + [f"win rate at {_steps(s)}" for s in CURVE_POINTS]
    return markdown_table(header + ["final draw rate", "final loss rate"], rows)


@_block(
    "ablations", "Table R11", "Ablations without obstacles (Fig. 7-8): final win rates, 5 seeds", "tables/finals.csv"
)
def _ablations(t: Tables) -> str:
    return _variant_finals(t, VARIANTS, "variant", "default")


@_block(
    "ablation_curves",
    "Table R12",
    "How fast the ablations learn: the mean over seeds of the single evaluation "
    "at each point (the figures plot a trailing 3-evaluation mean), and the final draw and loss rates",
    "runs.parquet",
)
def _ablation_curves(t: Tables) -> str:
    return _curves(t, VARIANTS)


@_block(
    "masking",
    "Table R13",
    "How often the high level wants an unavailable macro: the final greedy policy "
    "replayed on its 100 evaluation episodes, shares of the live UAVs' macro decisions, mean over seeds",
    "tables/masking.csv",
)
def _masking(t: Tables) -> str:
    m = t.frame("tables/masking.csv")
    rows = []
    for (scale, variant), part in m.groupby(["scale", "variant"], sort=True):
        part = part.sort_values("seed")
        wants = part["wants_unavailable"]
        of = [
            part[f"wants_unavailable/{k}"].mean() / wants.mean() if wants.mean() else np.nan
            for k in ("fire", "chase", "escape", "support")
        ]
        rows.append(
            [_vs(scale), VARIANTS.get(variant, variant), _slash(part["seed"], str), _num_ci(wants), _slash(wants)]
            + [_num(part["picks_unavailable"].mean()), _slash(part["wants_unavailable/fire"])]
            + [_num(part["available/fire"].mean())]
            + [_pct(x) for x in of]
        )
    header = (
        "scale | variant | seeds | wants unavailable [95% CI] | per seed | picks unavailable | "
        "Fire without a target, per seed | Fire available | of which Fire | Chase | Escape | Support"
    )
    return markdown_table(header, rows)


@_block(
    "interval_sweep",
    "Table R14",
    "The macro action interval (Fig. 9): final win rates, 5 seeds, no obstacles",
    "tables/finals.csv",
)
def _interval_sweep(t: Tables) -> str:
    finals, best = _finals(t), {}
    for scale in SCALES:
        means = {
            name: f.mean
            for variant, name in INTERVAL_VARIANTS.items()
            if (f := _final(finals, "hmaddpg", scale, False, variant)) is not None
        }
        if means:
            best[scale] = max(means, key=means.__getitem__)
    return _paragraphs(
        _variant_finals(t, INTERVAL_VARIANTS, "interval", "n = 5"),
        "Highest final mean: " + "; ".join(f"{_vs(s)} {name}" for s, name in best.items()) + ".",
    )


@_block(
    "interval_curves",
    "Table R15",
    "How fast each interval learns: the mean over seeds of the single "
    "evaluation at each point, and the final draw and loss rates",
    "runs.parquet",
)
def _interval_curves(t: Tables) -> str:
    return _curves(t, INTERVAL_VARIANTS)


@_block(
    "run_durations",
    "Table R16",
    "How long a paper-profile run takes: the `done ... in` lines of every logged "
    "`reproduce` invocation (two runs at a time on 2 cores; a resumed run counts only its last part)",
    "logs/paper/*.log",
    "logs/paper/attempt-1/*.log",
)
def _run_durations(t: Tables) -> str:
    seconds: dict[tuple[str, str], list[float]] = {}
    for text in t.text("logs/paper/*.log") + t.text("logs/paper/attempt-1/*.log"):
        for m in DONE_RE.finditer(text):
            seconds.setdefault((m["stage"], m["name"]), []).append(float(m["seconds"]))
    rows = [
        [stage, name, str(len(s))] + [f"{x / 60:.1f}" for x in (statistics.median(s), min(s), max(s))]
        for (stage, name), s in sorted(seconds.items())
    ]
    return markdown_table("stage | run (all seeds) | runs logged | median min | shortest | longest", rows)


@_block(
    "skill_quality",
    "Table R17",
    "The low level per macro (3v3, seed 30003, 100 episodes, decisions of 10 "
    "steps): mean intrinsic reward per decision of the pretrained skills, the scripted rules and random actions",
    "tables/skill_quality.csv",
)
def _skill_quality(t: Tables) -> str:
    q = t.frame("tables/skill_quality.csv")
    rows = []
    for obstacles in (False, True):
        part = q[q["obstacles"] == obstacles]
        table = part.set_index(["macro", "low_level"])
        rows += [
            [macro, _yes(obstacles)]
            + [_at(table, (macro, low), "r_int", 3) for low in ("pretrained", "scripted", "random")]
            + [_at(table, (macro, "pretrained"), "died")]
            for macro in part["macro"].drop_duplicates()
        ]
    return markdown_table("macro | obstacles | pretrained | scripted | random | died (pretrained)", rows)


@_block(
    "quick",
    "Table R18",
    "The quick profile (5 seeds, 50k env steps, 20 evaluation episodes: indicative, not the replication), no obstacles",
    "quick/tables/table1.csv",
)
def _quick(t: Tables) -> str:
    t1 = _table1(t, "quick/tables/table1.csv")
    rows = [[_vs(s)] + [_rate(t1.get((a, s, False))) for a in POLICIES] for s in SCALES]
    return markdown_table("scale | h-MADDPG | MADDPG | i-DDPG | expert macros | random macros", rows)


@_block(
    "early_runs",
    "Table R19",
    "The first learning runs (3v3 and 5v5 without obstacles, logit penalty 1e-3, "
    "code of Dec 14): the win rate at each run's last evaluation and the range over its evaluations from 1M "
    "env steps on",
    "studies/learners_3v3_issue3.csv",
    "studies/hmaddpg_3v3_3seeds.csv",
    "studies/hmaddpg_first_runs.csv",
)
def _early_runs(t: Tables) -> str:
    parts = [
        ("learners_3v3_issue3", t.frame("studies/learners_3v3_issue3.csv").assign(run="default")),
        ("hmaddpg_3v3_3seeds", t.frame("studies/hmaddpg_3v3_3seeds.csv").assign(run="default")),
        ("hmaddpg_first_runs", t.frame("studies/hmaddpg_first_runs.csv")),
    ]
    rows = []
    for study, d in parts:
        for (run, algo, n, seed), g in d.groupby(["run", "algo", "n_per_team", "seed"], sort=True):
            g = g.sort_values("env_steps")
            last, late = g.iloc[-1], g[g["env_steps"] >= 1_000_000]["win_rate"]
            rows.append(
                [study, run, NAMES.get(algo, algo), _vs(n), str(seed), f"{int(last.env_steps):,}"]
                + [
                    _num(last.win_rate),
                    _num(last.draw_rate),
                    f"{late.min():.2f}-{late.max():.2f}" if len(late) > 1 else "-",
                ]
            )
    header = (
        "study | run | algorithm | scale | seed | last evaluation (env steps) | win rate | draw rate | "
        "win rate from 1M on"
    )
    return markdown_table(header, rows)


# ---- cross-play (stage crossplay) -----------------------------------------------------------

CROSSPLAY_NAMES = {
    **NAMES,
    "expert_macro": "expert macros",
    "random_macro": "random macros",
    "expert_macro_scripted": "expert macros, scripted low level",
    "random_macro_scripted": "random macros, scripted low level",
    "heuristic": "heuristic (red)",
    "pursuit": "pursuit (red)",
    "ippo_nodeath": learner_name("ippo", "nodeath"),
    "mappo_nodeath": learner_name("mappo", "nodeath"),
    # the modern stage's second budget (stages.modern: `_x10` after the variant)
    **{
        f"{algo}{'_' + variant if variant != 'default' else ''}_x10": f"{learner_name(algo, variant)}, ten times the budget"
        for algo in ("hmaddpg", "hmappo", "ippo", "mappo")
        for variant in ("default", "nodeath")
    },
}
CHAMPION_LABEL = re.compile(r"(^|_)(selfplay|exploit)(_|$)")
"""The champion module's teams (its self-play and exploiters): Tables R31-R33 are theirs."""
CROSSPLAY_ROWS = LEARNERS + (
    "expert_macro",
    "random_macro",
    "expert_macro_scripted",
    "random_macro_scripted",
    "heuristic",
    "pursuit",
)


def _crossplay(t: Tables, rel: str = "tables/crossplay.csv") -> dict[tuple, Any]:
    """(policy, opponent, scale, obstacles) -> the row, its rate as `mean` (for `_rate`)."""
    c = t.frame(rel).rename(columns={"win_rate_mean": "mean"})
    return {(r.policy, r.opponent, int(r.scale), bool(r.obstacles)): r for r in c.itertuples(index=False)}


def _crossplay_rows(policies: set[str]) -> list[str]:
    """The red teams of the paper's methods and references, in table order (the robust
    stage's have tables of their own, `_robust_*`)."""
    policies = {p for p in policies if robust_label(p) is None and not CHAMPION_LABEL.search(p)}
    return [p for p in CROSSPLAY_ROWS if p in policies] + sorted(policies - set(CROSSPLAY_ROWS))


def _paper_learned(opponent: str) -> bool:
    """A published policy of the paper's h-MADDPG flying blue (hmaddpg_<n>v<n>_s<k>)."""
    return re.fullmatch(r"hmaddpg_\d+v\d+_s\d+", opponent) is not None


def _red_teams(
    t: Tables, order: Callable[[set[str]], list[str]], scales: Callable[[list[int]], list[int]] = list
) -> Iterator[tuple[int, str, dict[str, Any]]]:
    """(scale, red team, its rows by opponent) of the cross-play without obstacles, for the
    scales `scales` picks from those there are and the red teams `order` picks from each's."""
    c = {k: r for k, r in _crossplay(t).items() if not k[3]}
    for scale in scales(sorted({k[2] for k in c})):
        at = {k: r for k, r in c.items() if k[2] == scale}
        for policy in order({k[0] for k in at}):
            yield scale, policy, {k[1]: r for k, r in at.items() if k[0] == policy}


@_block(
    "crossplay",
    "Table R20",
    "Cross-play without obstacles: red's win rate against each scripted blue team of the panel (mean over "
    "seeds [95% CI]; one run: Wilson interval over the episodes), and its mean against the published policies "
    "flying blue",
    "tables/crossplay.csv",
)
def _crossplay_block(t: Tables) -> str:
    rows, opponents = [], scripted_panel({k[1] for k in _crossplay(t) if not k[3]})
    for scale, policy, mine in _red_teams(t, _crossplay_rows):
        learned = [r.mean for o, r in mine.items() if o not in opponents]
        rows.append(
            [_vs(scale), CROSSPLAY_NAMES.get(policy, policy), str(max(r.seeds for r in mine.values()))]
            + [_rate(mine.get(o)) if o in mine else "-" for o in opponents]
            + [_pct(float(np.mean(learned))) if learned else "-"]
        )
    header = ["scale", "red team", "seeds"] + [f"vs {o}" for o in opponents] + ["vs learned (mean)"]
    return markdown_table(header, rows)


@_block(
    "crossplay_worst",
    "Table R21",
    "Each red team's worst opponent at each scale (lowest mean win rate over the whole panel, learned "
    "opponents included), beside its win rate against the heuristic, the learners' training opponent",
    "tables/crossplay.csv",
    "tables/crossplay_worst.csv",
)
def _crossplay_worst(t: Tables) -> str:
    c = _crossplay(t)
    worst = _crossplay(t, "tables/crossplay_worst.csv")
    order = {p: k for k, p in enumerate(CROSSPLAY_ROWS)}
    rows = []
    for (policy, opponent, scale, obstacles), r in sorted(
        worst.items(), key=lambda kv: (kv[0][3], kv[0][2], order.get(kv[0][0], len(order)), kv[0][0])
    ):
        if robust_label(policy) is not None or CHAMPION_LABEL.search(policy):  # Tables R23-R24, R31-R33 name theirs
            continue
        home = c.get((policy, "heuristic", scale, obstacles))
        rows.append([_vs(scale), _yes(obstacles), CROSSPLAY_NAMES.get(policy, policy), _rate(home), opponent, _rate(r)])
    return markdown_table("scale | obstacles | red team | vs heuristic | worst opponent | its win rate", rows)


def _robust(t: Tables) -> tuple[dict[tuple, Any], list[str]]:
    """The cross-play rows without obstacles of every red team, and the scripted panel."""
    c = {k: r for k, r in _crossplay(t).items() if not k[3]}
    return c, scripted_panel({k[1] for k in c})


def _named_rate(name: str, r) -> str:
    return f"{name} {_rate(r)}"


@_block(
    "robust_transfer",
    "Table R23",
    "Robust swarms, leave-one-out (stage robust): h-MADDPG 3v3 trained against the scripted panel without one "
    "member (a fixed mix, or a league of the mix and snapshots of itself), then played by the cross-play stage "
    "against the member it never met, the heuristic, its worst training opponent and the paper's h-MADDPG "
    f"policies flying blue; goal: left-out member at least {ROBUST_LEFT_OUT:.0%} and heuristic at least "
    f"{ROBUST_HOME:.0%}",
    "tables/crossplay.csv",
)
def _robust_transfer(t: Tables) -> str:
    c, panel = _robust(t)
    rows = []
    labels = sorted({k[0] for k in c if (robust_label(k[0]) or (False, None))[1]}, key=lambda p: (p.count("league"), p))
    for label in labels:
        league, left = robust_label(label) or (False, None)
        for scale in sorted({k[2] for k in c if k[0] == label}):
            mine = {k[1]: r for k, r in c.items() if k[0] == label and k[2] == scale}
            trained = [o for o in panel if o != left and o in mine and o not in ("idle", "random")]
            worst = min(trained, key=lambda o: mine[o].mean) if trained else None
            paper = [r.mean for o, r in mine.items() if _paper_learned(o)]
            out, home = mine.get(left), mine.get("heuristic")
            met = out is not None and home is not None and out.mean >= ROBUST_LEFT_OUT and home.mean >= ROBUST_HOME
            rows.append(
                [
                    "league" if league else "fixed mix",
                    str(left),
                    _vs(scale),
                    str(max(r.seeds for r in mine.values())),
                    _rate(out),
                    _rate(home),
                    _named_rate(worst, mine[worst]) if worst else "-",
                    _pct(float(np.mean(paper))) if paper else "-",
                    _yes(met),
                ]
            )
    header = (
        "training | left out | scale | seeds | vs left out | vs heuristic | worst training opponent | "
        "vs paper h-MADDPG (mean) | goal met"
    )
    return markdown_table(header, rows)


@_block(
    "robust_panel",
    "Table R24",
    "Robust swarms against the whole panel (stages robust and scale_up): h-MADDPG trained against all six "
    "tactical members (a fixed mix, or a league of the mix and snapshots of itself) beside the paper's h-MADDPG, "
    "red's win rate against each scripted blue team (mean over seeds [95% CI]; one run: Wilson interval over the "
    f"episodes); goal for the league: every member at least {ROBUST_PANEL:.0%} and the heuristic at least "
    f"{ROBUST_HOME:.0%}",
    "tables/crossplay.csv",
)
def _robust_panel(t: Tables) -> str:
    c, panel = _robust(t)
    rows = []
    for scale in sorted({k[2] for k in c}):
        at = {k: r for k, r in c.items() if k[2] == scale}
        labels = [p for p in ("hmaddpg", "hmaddpg_panel", "hmaddpg_league_panel") if any(k[0] == p for k in at)]
        if labels == ["hmaddpg"] or not labels:
            continue
        for label in labels:
            mine = {k[1]: r for k, r in at.items() if k[0] == label}
            rates = [mine[o].mean for o in panel if o in mine]
            met = len(rates) == len(panel) and min(rates) >= ROBUST_PANEL and mine["heuristic"].mean >= ROBUST_HOME
            name = {"hmaddpg": "h-MADDPG (paper)", "hmaddpg_panel": "fixed mix", "hmaddpg_league_panel": "league"}
            rows.append(
                [_vs(scale), name[label], str(max(r.seeds for r in mine.values()))]
                + [_rate(mine.get(o)) if o in mine else "-" for o in panel]
                + [_pct(min(rates)) if rates else "-", _yes(met) if label == "hmaddpg_league_panel" else "-"]
            )
    header = ["scale", "training", "seeds"] + [f"vs {o}" for o in panel] + ["lowest", "goal met"]
    return markdown_table(header, rows)


def _league_3v3(t: Tables) -> dict[str, Any]:
    """The whole-panel league's cross-play record at 3v3 without obstacles, by opponent."""
    return {k[1]: r for k, r in _crossplay(t).items() if k[0] == "hmaddpg_league_panel" and k[2:] == (3, False)}


def _wilson_rate(rate: float, episodes: int) -> str:
    """One run's win rate with its Wilson 95% interval over the episodes."""
    low, high = wilson(rate, episodes)
    return f"{_pct(rate)} [{100 * low:.0f}, {100 * high:.0f}]"


@_block(
    "robust_ceiling",
    "Table R25",
    "Specialists (3v3, seed 0, 1M env steps, over the skills of the whole-panel run): each learner trained "
    "against one scripted member alone, evaluated against that member on the 100 fixed evaluation episodes; "
    "untrained (0 env steps), last evaluation [Wilson 95% interval over its episodes] and the mean of the last five "
    "evaluations; beside them, against the same member, the league trained on the whole panel (cross-play, 200 "
    "episodes a seed: mean over seeds [95% CI]) and the best red team of the scripted panel (400 episodes)",
    "studies/robust_ceiling.csv",
    "studies/scripted_matchups.csv",
    "tables/crossplay.csv",
)
def _robust_ceiling(t: Tables) -> str:
    d = t.frame("studies/robust_ceiling.csv").sort_values("env_steps", kind="stable")
    league = _league_3v3(t)
    scripted = t.frame("studies/scripted_matchups.csv")
    best = scripted.loc[scripted.groupby("blue")["win_rate"].idxmax()].set_index("blue")
    names = {"hmaddpg": "h-MADDPG", "maddpg": "MADDPG"}
    rows = []
    for _, run in d.groupby("run", sort=False):
        first, last = run.iloc[0], run.iloc[-1]
        top = best.loc[last.opponent] if last.opponent in best.index else None
        rows.append(
            [
                names.get(last.algo, last.algo),
                last.opponent,
                last.variant.replace("_", " "),
                _pct(first.win_rate) if first.env_steps == 0 else "-",
                _wilson_rate(float(last.win_rate), int(last.episodes)),
                _pct(run.win_rate.tail(5).mean()),
                _pct(last.draw_rate),
                _rate(league.get(last.opponent)),
                f"{top.red} {_pct(top.win_rate)}" if top is not None else "-",
            ]
        )
    header = (
        "learner | trained against | variant | untrained | last evaluation | last five (mean) | draws (last) | "
        "league, whole panel | best scripted red"
    )
    return markdown_table(header, rows)


@_block(
    "robust_mix",
    "Table R27",
    "What the training mix buys (3v3, seed 0, 1M env steps, over the skills of the whole-panel run): h-MADDPG "
    "trained against one member, two, or the panel with the heuristic drawn half the time, each final policy "
    "against every tactical member of the panel (200 episodes on the panel's reference stream: win rate [Wilson "
    "95% interval]); beside them, the league trained on the whole panel (cross-play, mean over seeds [95% CI])",
    "studies/robust_mix.csv",
    "tables/crossplay.csv",
)
def _robust_mix(t: Tables) -> str:
    d = t.frame("studies/robust_mix.csv")
    panel = list(dict.fromkeys(d.opponent))
    league = _league_3v3(t)
    rows = []
    for training, run in d.groupby("training", sort=False):
        rate = run.set_index("opponent")
        cells = [_wilson_rate(float(rate.win_rate[o]), int(rate.episodes[o])) for o in panel]
        rows.append([training, *cells, _pct(float(rate.win_rate.min()))])
    if league:
        rows.append(
            ["league of the panel (Table R24)", *[_rate(league.get(o)) for o in panel]]
            + [_pct(min(league[o].mean for o in panel if o in league))]
        )
    return markdown_table(["trained against", *[f"vs {o}" for o in panel], "lowest"], rows)


@_block(
    "scripted_formations",
    "Table R28",
    "Two hand-written formations flying red at 3v3 (no training): for each tactic, the best of its grid of "
    "settings against each tactical member of the panel (each setting 400 episodes on the panel's reference "
    "stream; the best setting differs from column to column, so a row is an upper bound no single setting "
    "reaches), beside the pursuit mirror",
    "studies/scripted_formations.csv",
)
def _scripted_formations(t: Tables) -> str:
    d = t.frame("studies/scripted_formations.csv")
    panel = list(dict.fromkeys(d.blue))
    rows = []
    for tactic, runs in d.groupby("tactic", sort=False):
        best = runs.groupby("blue").win_rate.max()
        settings = runs.params.fillna("").nunique()
        rows.append([tactic, str(settings), *[_pct(float(best[o])) for o in panel]])
    return markdown_table(["red team", "settings", *[f"vs {o}" for o in panel]], rows)


SCALE_UP_ROWS = ("hmaddpg", "hmaddpg_league_panel", "expert_macro", "random_macro", "heuristic", "pursuit")
SCALE_UP_NAMES = {**CROSSPLAY_NAMES, "hmaddpg": "h-MADDPG (paper)", "hmaddpg_league_panel": "h-MADDPG, league"}


@_block(
    "scale_up",
    "Table R26",
    "Past 10 vs 10 (stage scale_up), beside the paper's largest scale: red's win rate against the heuristic, "
    "its mean over the other tactical panel members (pursuit, evade, flank, hold, swarm) and its worst of them, "
    "and its mean against the published policies of the scale flying blue (cross-play without obstacles, "
    "200 episodes a pair; mean over seeds [95% CI], one run: Wilson interval over the episodes)",
    "tables/crossplay.csv",
)
def _scale_up(t: Tables) -> str:
    scripted = scripted_panel({k[1] for k in _crossplay(t) if not k[3]})
    tactical = [o for o in scripted if o != "heuristic" and o not in UNTACTICAL]

    def scales(there: list[int]) -> list[int]:  # the paper's largest beside every larger one
        beyond = [s for s in there if s > max(SCALES)]
        return [s for s in there if s == max(SCALES)] + beyond if beyond else []

    rows = []
    for scale, policy, mine in _red_teams(t, lambda at: [p for p in SCALE_UP_ROWS if p in at], scales):
        members = [o for o in tactical if o in mine]
        worst = min(members, key=lambda o: mine[o].mean) if members else None
        learned = [r.mean for o, r in mine.items() if o not in scripted]
        rows.append(
            [
                _vs(scale),
                SCALE_UP_NAMES.get(policy, policy),
                str(max(r.seeds for r in mine.values())),
                _rate(mine.get("heuristic")),
                _pct(float(np.mean([mine[o].mean for o in members]))) if members else "-",
                _named_rate(worst, mine[worst]) if worst else "-",
                _pct(float(np.mean(learned))) if learned else "-",
            ]
        )
    header = "scale | red team | seeds | vs heuristic | tactical members (mean) | worst member | vs learned (mean)"
    return markdown_table(header, rows)


@_block(
    "policies",
    "Table R22",
    "The published policies: where each was trained, and its run's last evaluation beside the published run's "
    "(the same config and key; bit-identical only on the kind of CPU the published runs were made on)",
    "tables/policies.csv",
    "runs.parquet",
)
def _policies(t: Tables) -> str:
    index = t.frame("tables/policies.csv")
    runs = t.frame("runs.parquet")
    last = runs.sort_values("env_steps").groupby("run_key").tail(1).set_index("run_key")
    rows = []
    for r in index.sort_values(["stage", "run"]).itertuples(index=False):
        published = last["win_rate"].get(r.run_key)
        same = "-" if published is None else _yes(published == r.final_win_rate)
        rows.append([f"{r.stage}/{r.run}", f"`{r.sha256[:12]}`", r.cpu, _num(r.final_win_rate), _num(published), same])
    header = "run | policy (SHA-256) | trained on | last evaluation | published run's | equal"
    return markdown_table(header, rows)
