"""The report's numbers as markdown: the generated blocks of results/REPORT.md, results/TABLES.md
and README.md, written from the committed tables under results/ (`python -m pipeline figures`).

A document marks each generated table

    <!-- table: NAME -->
    (written here from BLOCKS[NAME]; an edit inside the markers is overwritten)
    <!-- /table -->

Everything outside the markers is prose. The prose cites tables by label ("Table R4") and
types no result of its own, so a rerun that changes a committed table changes the report with
it, and prose and numbers cannot drift apart: `write_report` rewrites the blocks, and
`check_report` (run by tests/test_repository.py) lists what is stale, what the prose cites that
no block holds, result numbers typed into REPORT.md's prose, and files under results/ that
WRITERS, the index of which command writes which file, does not name.

Each block is a pure function of `Tables` (the committed CSV, parquet and log files of one
results folder, each read once); the caption under it names its source files and the command
that writes each, from WRITERS. Rendering is deterministic, so a second run changes no byte.
"""

from __future__ import annotations

import fnmatch
import os
import re
import statistics
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable

import numpy as np
import pandas as pd

from pipeline.env import SCALES
from pipeline.report.io import write_text
from pipeline.report.stats import final_scores, t_interval
from pipeline.report.table import ReportError

BEGIN = "<!-- table: {name} -->"
END = "<!-- /table -->"
BLOCK_RE = re.compile(r"<!-- table: (?P<name>[a-z0-9_]+) -->\n(?P<body>.*?)<!-- /table -->", re.DOTALL)
MARKER_RE = re.compile(r"<!-- (?:table: [a-z0-9_]+|/table) -->")
CITATION_RE = re.compile(r"\bTable (R?\d+)\b")
# A result typed into REPORT.md's prose: a percentage, a decimal, a difference in points or a
# count of runs ("8 of the 30"). Protocol numbers (1M env steps, seed 20000, n = 5) are not.
PROSE_NUMBER_RE = re.compile(r"\d%|\d\.\d|\d+ points?\b|\b\d+ of (?:the |its |their )?\d+\b")

# Documents whose blocks are kept up to date, relative to the results folder.
DOCUMENTS = ("REPORT.md", "TABLES.md", "../README.md")
PROSE_CHECKED = ("REPORT.md",)

LEARNERS = ("hmaddpg", "maddpg", "iddpg")
NAMES = {
    "hmaddpg": "h-MADDPG",
    "maddpg": "MADDPG",
    "iddpg": "i-DDPG",
    "expert": "expert macros",
    "random": "random macros",
    "expert (scripted low level)": "expert macros, scripted low level",
    "random (scripted low level)": "random macros, scripted low level",
}
VARIANTS = {
    "default": "h-MADDPG (both masks)",
    "no_action_mask": "no action masking",
    "no_death_mask": "no death masking",
    "concat_obs": "concatenated observations",
}
INTERVALS = (1, 3, 5, 7, 10)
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

# Which command writes each committed file under results/ (patterns relative to it; the first
# match wins). TABLES.md lists it; a file no pattern matches is reported by `check_report`.
WRITERS: tuple[tuple[str, str], ...] = (
    ("REPORT.md", "prose by hand; its tables: `python -m pipeline figures`"),
    ("TABLES.md", "prose by hand; its index: `python -m pipeline figures`"),
    ("runs.parquet", "`python -m pipeline reproduce` (figures stage), or `python -m pipeline finals --tables --merge`"),
    (
        "references.parquet",
        "`python -m pipeline reproduce` (figures stage), or `python -m pipeline finals --tables --merge`",
    ),
    ("figures/fig*", "`python -m pipeline figures`"),
    ("tables/table1.*", "`python -m pipeline figures`"),
    ("tables/aggregate.*", "`python -m pipeline figures`"),
    ("tables/skill_quality.csv", "`python -m pipeline reproduce` (figures stage, from the skills runs)"),
    ("tables/calibration.csv", "`python -m pipeline calibrate --out results/tables/calibration.csv`"),
    (
        "tables/finals_hmaddpg_logit_reg_1e-3.*",
        "`python -m pipeline finals --set learner.logit_reg=0.001`, its finals.csv/.md renamed (the cache it read is gone)",
    ),
    ("tables/finals.*", "`python -m pipeline finals --tables --merge`"),
    ("tables/crashes.*", "`python -m pipeline crashes --merge`"),
    ("tables/masking.*", "`python -m pipeline masking --merge`"),
    ("studies/README.md", "by hand: what each study is, its command and its CPU time"),
    ("studies/_common.py", "the studies' shared helpers (run a pipeline command, budgets)"),
    ("studies/*.py", "a study's script, by hand: `.venv/bin/python results/studies/<name>.py` writes its table"),
    ("studies/*.csv", "`.venv/bin/python results/studies/<name>.py`"),
    ("logs/*", "`python -m pipeline reproduce` (one log per invocation that had work to do)"),
    (
        "recordings/examples/viewer.png",
        "`.venv/bin/python tests/record/web_viewer.py results/recordings/examples/viewer.png`",
    ),
    (
        "recordings/examples/pursuit_*.rrd",
        "`python -m pipeline record --scale 3 --obstacles --policy pursuit --out results/recordings/examples/<name>.rrd`",
    ),
    ("recordings/examples/hmaddpg_*.rrd", "`python -m pipeline reproduce` (a run's evaluation episode, copied)"),
    ("quick/runs.parquet", "`make reproduce PROFILE=quick RESULTS=results/quick`"),
    ("quick/references.parquet", "`make reproduce PROFILE=quick RESULTS=results/quick`"),
    ("quick/tables/skill_quality.csv", "`make reproduce PROFILE=quick RESULTS=results/quick`"),
    ("quick/figures/fig*", "`make figures RESULTS=results/quick`"),
    ("quick/tables/*", "`make figures RESULTS=results/quick`"),
    ("quick/logs/*", "`make reproduce PROFILE=quick RESULTS=results/quick`"),
    ("quick/recordings/figures/*", "`make reproduce PROFILE=quick RESULTS=results/quick` (figures stage)"),
)
# What the index covers: these folders, recursively, and the files directly in INDEXED_TOP.
INDEXED_DIRS = (
    "tables",
    "studies",
    "figures",
    "logs",
    "recordings/examples",
    "quick/tables",
    "quick/figures",
    "quick/logs",
    "quick/recordings/figures",
)
INDEXED_TOP = ("", "quick")
INDEX_LISTED = 16  # a pattern with more files is shown as the pattern and a count
NOT_INDEXED = ("studies/runs/*", "*/__pycache__/*", "*.pyc")  # a study's run folders and Python's cache


def writer_of(rel: str) -> str | None:
    """The command that writes `rel` (a path relative to the results folder), or None."""
    cmd = next((cmd for pattern, cmd in WRITERS if fnmatch.fnmatchcase(rel, pattern)), None)
    return None if cmd is None else cmd.replace("<name>", Path(rel).stem)


def indexed_files(results: Path) -> list[str]:
    """Every file the index covers that exists under `results`, as posix paths relative to it."""
    found = set()
    for top in INDEXED_TOP:
        if (results / top).is_dir():
            found |= {p.relative_to(results).as_posix() for p in (results / top).iterdir() if p.is_file()}
    for folder in INDEXED_DIRS:
        if (results / folder).is_dir():
            found |= {p.relative_to(results).as_posix() for p in (results / folder).rglob("*") if p.is_file()}
    return sorted(f for f in found if not any(fnmatch.fnmatchcase(f, p) for p in NOT_INDEXED))


class Tables:
    """The committed files of one results folder, each read once; a missing one is a ReportError
    that names the command that writes it."""

    def __init__(self, results: Path):
        self.results = Path(results)
        self._frames: dict[str, pd.DataFrame] = {}
        self._texts: dict[str, list[str]] = {}

    def path(self, rel: str) -> Path:
        path = self.results / rel
        if not path.is_file():
            raise ReportError(f"{path} does not exist (written by {writer_of(rel) or 'no known command'})")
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


BLOCKS: dict[str, Block] = {}


def _block(name: str, label: str, title: str, *sources: str):
    def register(fn: Callable[[Tables], str]) -> Callable[[Tables], str]:
        BLOCKS[name] = Block(label, title, sources, fn)
        return fn

    return register


# ---- formatting ---------------------------------------------------------------------------------


def _finite(x) -> bool:
    return x is not None and not (isinstance(x, float) and np.isnan(x)) and bool(np.isfinite(x))


def _pct(x) -> str:
    return f"{100 * x:.0f}%" if _finite(x) else "-"


def _ci(low, high) -> str:
    return f"[{100 * low:.0f}, {100 * high:.0f}]" if _finite(low) else ""


def _rate_ci(mean, low, high) -> str:
    return f"{_pct(mean)} {_ci(low, high)}".strip() if _finite(mean) else "no runs"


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


def _table(header: list[str], rows: list[list[Any]]) -> str:
    lines = ["| " + " | ".join(header) + " |", "| " + " | ".join("---" for _ in header) + " |"]
    lines += ["| " + " | ".join(str(c) for c in row) + " |" for row in rows]
    return "\n".join(lines)


def _per_seed(finals_row) -> str:
    """finals.csv's "0:0.83 / 1:0.87" as "0.83 / 0.87" (seeds in order)."""
    return " / ".join(part.split(":", 1)[1] for part in str(finals_row.per_seed).split(" / "))


def _finals(t: Tables, rel: str = "tables/finals.csv") -> dict[tuple, Any]:
    f = t.frame(rel)
    return {(r.algorithm, int(r.scale), bool(r.obstacles), r.variant): r for r in f.itertuples(index=False)}


def _table1(t: Tables, rel: str = "tables/table1.csv") -> dict[tuple, Any]:
    return {(r.algorithm, int(r.scale), bool(r.obstacles)): r for r in t.frame(rel).itertuples(index=False)}


# ---- the blocks ---------------------------------------------------------------------------------


@_block(
    "table1",
    "Table 1",
    "Final win rates (paper profile, 5 seeds): ours with the Student-t 95% interval over "
    "seeds, the paper's in parentheses",
    "tables/table1.csv",
)
def _table1_block(t: Tables) -> str:
    rows = []
    for obstacles in (False, True):
        t1 = _table1(t)
        for scale in SCALES:
            cells = []
            for algo in LEARNERS + ("expert", "random"):
                r = t1.get((algo, scale, obstacles))
                cell = _rate_ci(r.win_rate_mean, r.ci95_low, r.ci95_high) if r is not None else "no runs"
                if r is not None and _finite(r.paper_win_rate):
                    cell += f" ({_pct(r.paper_win_rate)})"
                cells.append(cell)
            rows.append([f"{scale}v{scale}", "yes" if obstacles else "no"] + cells)
    return _table(
        [
            "scale",
            "obstacles",
            "h-MADDPG (paper)",
            "MADDPG (paper)",
            "i-DDPG (paper)",
            "expert macros",
            "random macros",
        ],
        rows,
    )


@_block(
    "calibration",
    "Table R1",
    "Scripted red teams against the blue heuristic (1,000 episodes per row, seed 20000) beside DESIGN.md's prototype",
    "tables/calibration.csv",
)
def _calibration(t: Tables) -> str:
    c = t.frame("tables/calibration.csv")
    rows = [
        [
            r.red_policy,
            f"{r.n_per_team}v{r.n_per_team}",
            "yes" if r.obstacles else "no",
            _pct1(r.win_rate),
            _pct1(r.draw_rate),
            _pct1(r.loss_rate),
            f"{r.mean_length:.0f}",
            _num(r.red_lost),
            _num(r.blue_lost),
            f"{r.red_crashed:.2f} / {r.blue_crashed:.2f}",
            DESIGN_PROTOTYPE.get((r.red_policy, int(r.n_per_team)), "") if not r.obstacles else "",
        ]
        for r in c.itertuples(index=False)
    ]
    half = float((1.96 * np.sqrt(c["win_rate"] * (1 - c["win_rate"]) / c["episodes"])).max())
    return (
        _table(
            [
                "red policy",
                "scale",
                "obstacles",
                "win",
                "draw",
                "loss",
                "mean length",
                "red lost",
                "blue lost",
                "crashes (red / blue)",
                "DESIGN.md prototype",
            ],
            rows,
        )
        + f"\n\nLargest 95% binomial half-width of a win rate here: {100 * half:.1f} points."
    )


def _pct1(x) -> str:
    return f"{100 * x:.1f}%"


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
    for scale in SCALES:
        for algo in LEARNERS + ("expert", "random"):
            f = finals.get((algo, scale, False, "default" if algo in LEARNERS else "reference"))
            r = t1.get((algo, scale, False))
            if f is None or r is None:
                continue
            inside = (
                "-"
                if not _finite(r.paper_win_rate)
                else "yes"
                if r.ci95_low <= r.paper_win_rate <= r.ci95_high
                else "no"
            )
            rows.append(
                [
                    f"{scale}v{scale}",
                    NAMES[algo],
                    _pct(r.paper_win_rate),
                    _rate_ci(r.win_rate_mean, r.ci95_low, r.ci95_high),
                    _per_seed(f),
                    inside,
                ]
            )
    met = [
        f"{s}v{s}"
        for s in SCALES
        if (r := t1.get(("hmaddpg", s, False))) is not None
        and r.win_rate_mean >= GOAL_RATE
        and (r.ci95_high - r.ci95_low) / 2 <= GOAL_HALF_WIDTH
    ]
    return (
        _table(["scale", "algorithm", "paper", "ours [95% CI]", "per seed", "paper inside our CI"], rows)
        + f"\n\nThe goal for h-MADDPG, a final win rate of at least {GOAL_RATE:.0%} with a CI half-width of at "
        f"most {100 * GOAL_HALF_WIDTH:.0f} points at every scale, is met at: {', '.join(met) or 'no scale'}."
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
    return _table(
        ["setting", "IQM h-MADDPG", "IQM MADDPG", "IQM i-DDPG", "P(h-MADDPG > i-DDPG)", "P(h-MADDPG > MADDPG)"], rows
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
        for algo in ("maddpg", "iddpg"):
            for scale in SCALES:
                try:
                    win, draw, loss = (scores[v].loc[(algo, scale, obstacles)] for v in scores)
                except KeyError:
                    continue
                n_draw = int((draw >= DRAW_COLLAPSE).sum())
                collapsed, total = collapsed + n_draw, total + len(draw)
                rows.append(
                    [
                        NAMES[algo],
                        f"{scale}v{scale}",
                        "yes" if obstacles else "no",
                        " / ".join(_num(x) for x in win),
                        " / ".join(_num(x) for x in draw),
                        ", ".join(str(s) for s in draw.index[draw >= DRAW_COLLAPSE]) or "none",
                        _num(loss.mean()),
                    ]
                )
        counts.append(f"{collapsed} of {total} {'with' if obstacles else 'without'} obstacles")
    return (
        _table(
            [
                "algorithm",
                "scale",
                "obstacles",
                "final win rate per seed",
                "final draw rate per seed",
                f"seeds with >= {DRAW_COLLAPSE:.0%} draws",
                "mean final loss rate",
            ],
            rows,
        )
        + f"\n\nRuns ending with at least {DRAW_COLLAPSE:.0%} draws: {', '.join(counts)}."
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
                [
                    f"{scale}v{scale}",
                    "yes" if obstacles else "no",
                    " / ".join(_steps(v) if _finite(v) else "never" for v in first.values()),
                    _steps(max(reached)) if reached else "-",
                    str(len(first) - len(reached)),
                ]
            )
    return _table(["scale", "obstacles", "first at the mark, per seed", "latest", "seeds that never reach it"], rows)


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
    rows = []
    for scale in SCALES:
        a, b = old.get(("hmaddpg", scale, False, "default")), new.get(("hmaddpg", scale, False, "default"))
        if a is None or b is None:
            continue
        rows.append(
            [
                f"{scale}v{scale}",
                _rate_ci(a.mean, a.ci95_low, a.ci95_high),
                _per_seed(a),
                _rate_ci(b.mean, b.ci95_low, b.ci95_high),
                _per_seed(b),
                _points(b.mean - a.mean),
            ]
        )
    return _table(
        ["scale", "1e-3 [95% CI]", "1e-3 per seed", "1e-2 [95% CI]", "1e-2 per seed", "change (points)"], rows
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
    rows = []
    for scale, part in last.groupby("scale", sort=True):
        table = part.set_index(["seed", "logit_reg"])
        for seed in sorted(part["seed"].unique()):
            rows.append(
                [f"{scale}v{scale}", str(seed)]
                + [
                    _num(table.loc[(seed, reg), col]) if (seed, reg) in table.index else "-"
                    for col in ("train_win_rate", "win_rate", "escape_share")
                    for reg in regs
                ]
            )
        rows.append(
            [f"{scale}v{scale}", "mean"]
            + [
                _num(part.loc[part["logit_reg"] == reg, col].mean())
                for col in ("train_win_rate", "win_rate", "escape_share")
                for reg in regs
            ]
        )
    header = ["scale", "seed"] + [
        f"{what} {reg:g}" for what in ("training win", "evaluation win", "Escape share") for reg in regs
    ]
    return _table(header, rows)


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
    for scale in SCALES:
        for algo in LEARNERS + ("expert", "random"):
            w, wo = t1.get((algo, scale, True)), t1.get((algo, scale, False))
            if w is None or wo is None:
                continue
            f = finals.get((algo, scale, True, "default" if algo in LEARNERS else "reference"))
            rows.append(
                [
                    f"{scale}v{scale}",
                    NAMES[algo],
                    _rate_ci(w.win_rate_mean, w.ci95_low, w.ci95_high),
                    _per_seed(f) if f is not None and algo == "hmaddpg" else "",
                    _rate_ci(wo.win_rate_mean, wo.ci95_low, wo.ci95_high),
                    _points(w.win_rate_mean - wo.win_rate_mean),
                ]
            )
    return _table(
        ["scale", "algorithm", "with obstacles [95% CI]", "per seed", "without [95% CI]", "change (points)"], rows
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
            [
                f"{scale}v{scale}",
                NAMES.get(algo, algo),
                str(len(part)),
                _num(part["win_rate"].mean()),
                _num_ci(part["red_crashed"]),
                _pct(crashed / scale),
                _pct(crashed / lost) if lost else "-",
                _num(part["blue_crashed"].mean()),
            ]
        )
    diff = [
        [
            f"{s}v{s}",
            _num(means.get(("hmaddpg", s))),
            _num(means.get(("expert", s))),
            _num(means.get(("expert (scripted low level)", s))),
            _num(means.get(("hmaddpg", s), np.nan) - means.get(("expert", s), np.nan)),
        ]
        for s in SCALES
    ]
    return (
        _table(
            [
                "scale",
                "policy",
                "seeds",
                "win rate",
                "red crashed [95% CI]",
                "of the team",
                "of red losses",
                "blue crashed",
            ],
            rows,
        )
        + "\n\nThe skills' share and the high level's: red crashes per episode\n\n"
        + _table(
            [
                "scale",
                "h-MADDPG",
                "expert macros over the same skills",
                "expert macros, scripted low level",
                "h-MADDPG minus expert over the skills",
            ],
            diff,
        )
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
            [
                f"over {trained}",
                f"over {over}",
                " / ".join(str(s) for s in part["seed"]),
                _num(part["train_win_rate_final"].mean(), 3),
                f"{_num(part['calib_win_rate'].mean())} ({' / '.join(_num(x) for x in part['calib_win_rate'])})",
                _num(part["calib_red_crashes_per_episode"].mean(), 3),
                _num(part["calib_red_lost_per_episode"].mean()),
            ]
        )
    return _table(
        [
            "high level trained",
            "evaluated",
            "seeds",
            "training win rate",
            "calibration win rate (per seed)",
            "red crashes",
            "red lost",
        ],
        rows,
    )


def _variant_finals(t: Tables, variants: dict[str, str]) -> list[list[str]]:
    finals = _finals(t)
    rows = []
    for scale in SCALES:
        base = finals.get(("hmaddpg", scale, False, "default"))
        for variant, name in variants.items():
            f = finals.get(("hmaddpg", scale, False, variant))
            if f is None or base is None:
                continue
            own = variant == "default"
            outside = "-" if own else "yes" if not base.ci95_low <= f.mean <= base.ci95_high else "no"
            overlap = "-" if own else "yes" if f.ci95_low <= base.ci95_high and base.ci95_low <= f.ci95_high else "no"
            rows.append(
                [
                    f"{scale}v{scale}",
                    name,
                    _rate_ci(f.mean, f.ci95_low, f.ci95_high),
                    _per_seed(f),
                    "-" if own else _points(f.mean - base.mean),
                    outside,
                    overlap,
                ]
            )
    return rows


@_block(
    "ablations", "Table R11", "Ablations without obstacles (Fig. 7-8): final win rates, 5 seeds", "tables/finals.csv"
)
def _ablations(t: Tables) -> str:
    return _table(
        [
            "scale",
            "variant",
            "final [95% CI]",
            "per seed",
            "change vs default (points)",
            "mean outside default's CI",
            "CIs overlap",
        ],
        _variant_finals(t, VARIANTS),
    )


def _curves(t: Tables, variants: dict[str, str]) -> str:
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
    rows = []
    for scale in SCALES:
        for variant, name in variants.items():
            if (scale, variant) not in ends["draw_rate"].index:
                continue
            rows.append(
                [f"{scale}v{scale}", name]
                + [_num(at.get((scale, variant, s), np.nan)) for s in CURVE_POINTS]
                + [_num(ends[v][(scale, variant)]) for v in ("draw_rate", "loss_rate")]
            )
    return _table(
        ["scale", "variant"]
        + [f"win rate at {_steps(s)}" for s in CURVE_POINTS]
        + ["final draw rate", "final loss rate"],
        rows,
    )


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
        of = {
            k: part[f"wants_unavailable/{k}"].mean() / wants.mean() if wants.mean() else np.nan
            for k in ("fire", "chase", "escape", "support")
        }
        rows.append(
            [
                f"{scale}v{scale}",
                VARIANTS.get(variant, variant),
                " / ".join(str(s) for s in part["seed"]),
                _num_ci(wants),
                " / ".join(_num(x) for x in wants),
                _num(part["picks_unavailable"].mean()),
                " / ".join(_num(x) for x in part["wants_unavailable/fire"]),
                _num(part["available/fire"].mean()),
            ]
            + [_pct(of[k]) for k in of]
        )
    return _table(
        [
            "scale",
            "variant",
            "seeds",
            "wants unavailable [95% CI]",
            "per seed",
            "picks unavailable",
            "Fire without a target, per seed",
            "Fire available",
            "of which Fire",
            "Chase",
            "Escape",
            "Support",
        ],
        rows,
    )


INTERVAL_VARIANTS = {
    ("default" if n == 5 else f"interval_{n}"): (f"n = {n} (default)" if n == 5 else f"n = {n}") for n in INTERVALS
}


@_block(
    "interval_sweep",
    "Table R14",
    "The macro action interval (Fig. 9): final win rates, 5 seeds, no obstacles",
    "tables/finals.csv",
)
def _interval_sweep(t: Tables) -> str:
    rows, finals, best = _variant_finals(t, INTERVAL_VARIANTS), _finals(t), {}
    for scale in SCALES:
        means = {
            name: finals[("hmaddpg", scale, False, v)].mean
            for v, name in INTERVAL_VARIANTS.items()
            if ("hmaddpg", scale, False, v) in finals
        }
        if means:
            best[scale] = max(means, key=lambda name: means[name])
    return (
        _table(
            [
                "scale",
                "interval",
                "final [95% CI]",
                "per seed",
                "change vs n = 5 (points)",
                "mean outside n = 5's CI",
                "CIs overlap",
            ],
            rows,
        )
        + "\n\nHighest final mean: "
        + "; ".join(f"{s}v{s} {name}" for s, name in best.items())
        + "."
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


DONE_RE = re.compile(r"\] done  (?P<stage>[a-z_]+)/(?P<name>\S+?)(?:_s\d+)? in (?P<seconds>[0-9.]+)s")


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
        [stage, name, str(len(s)), f"{statistics.median(s) / 60:.1f}", f"{min(s) / 60:.1f}", f"{max(s) / 60:.1f}"]
        for (stage, name), s in sorted(seconds.items())
    ]
    return _table(["stage", "run (all seeds)", "runs logged", "median min", "shortest", "longest"], rows)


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
        for macro in part["macro"].drop_duplicates():
            rows.append(
                [macro, "yes" if obstacles else "no"]
                + [
                    _num(table.loc[(macro, low), "r_int"], 3) if (macro, low) in table.index else "-"
                    for low in ("pretrained", "scripted", "random")
                ]
                + [_num(table.loc[(macro, "pretrained"), "died"]) if (macro, "pretrained") in table.index else "-"]
            )
    return _table(["macro", "obstacles", "pretrained", "scripted", "random", "died (pretrained)"], rows)


@_block(
    "quick",
    "Table R18",
    "The quick profile (5 seeds, 50k env steps, 20 evaluation episodes: indicative, not the replication), no obstacles",
    "quick/tables/table1.csv",
)
def _quick(t: Tables) -> str:
    t1 = _table1(t, "quick/tables/table1.csv")
    rows = [
        [f"{s}v{s}"]
        + [
            _rate_ci(r.win_rate_mean, r.ci95_low, r.ci95_high) if r is not None else "no runs"
            for r in (t1.get((a, s, False)) for a in LEARNERS + ("expert", "random"))
        ]
        for s in SCALES
    ]
    return _table(["scale", "h-MADDPG", "MADDPG", "i-DDPG", "expert macros", "random macros"], rows)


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
                [
                    study,
                    run,
                    NAMES.get(algo, algo),
                    f"{n}v{n}",
                    str(seed),
                    f"{int(last.env_steps):,}",
                    _num(last.win_rate),
                    _num(last.draw_rate),
                    f"{late.min():.2f}-{late.max():.2f}" if len(late) > 1 else "-",
                ]
            )
    return _table(
        [
            "study",
            "run",
            "algorithm",
            "scale",
            "seed",
            "last evaluation (env steps)",
            "win rate",
            "draw rate",
            "win rate from 1M on",
        ],
        rows,
    )


@_block(
    "index",
    "Index",
    "Every committed file under results/ and the command that writes it",
)
def _index(t: Tables) -> str:
    groups: dict[tuple[str, str | None], list[str]] = {}  # (pattern, command) -> files
    for rel in indexed_files(t.results):
        pattern = next((p for p, _ in WRITERS if fnmatch.fnmatchcase(rel, p)), None)
        if pattern is not None:
            groups.setdefault((pattern, writer_of(rel)), []).append(rel)
    rows = [
        [
            ", ".join(f"`{f}`" for f in files) if len(files) <= INDEX_LISTED else f"`{pattern}` ({len(files)} files)",
            command,
        ]
        for (pattern, command), files in sorted(groups.items(), key=lambda kv: kv[1][0])
    ]
    return _table(["files (under results/)", "written by"], rows)


# ---- documents ----------------------------------------------------------------------------------


def render_block(name: str, tables: Tables, doc_dir: Path) -> str:
    """The text between a block's markers: label and title, the table, the caption naming the
    sources (linked relative to the document) and the commands that write them."""
    block = BLOCKS.get(name)
    if block is None:
        raise ReportError(f"unknown report block {name!r}; known: {', '.join(sorted(BLOCKS))}")
    body = block.render(tables)
    text = f"**{block.label}.** {block.title}.\n\n{body}\n"
    if block.sources:
        cites = []
        for source in block.sources:
            link = Path(os.path.relpath(tables.results / source, doc_dir)).as_posix()
            shown = f"`{link}`" if any(c in source for c in "*?[") else f"[`{link}`]({link})"
            cites.append(f"{shown}, written by {writer_of(source) or 'no known command'}")
        text += "\n*From " + "; ".join(cites) + ".*\n"
    return text


def render(text: str, tables: Tables, doc_dir: Path) -> str:
    """`text` with every marked block regenerated."""
    _check_markers(text)
    return BLOCK_RE.sub(
        lambda m: BEGIN.format(name=m["name"]) + "\n" + render_block(m["name"], tables, doc_dir) + END, text
    )


def _check_markers(text: str) -> None:
    if len(MARKER_RE.findall(text)) != 2 * len(BLOCK_RE.findall(text)):
        raise ReportError(
            "unbalanced report markers: every `<!-- table: NAME -->` line needs its own "
            f"`{END}` after it, with nothing nested"
        )


def documents(results: str | os.PathLike) -> list[Path]:
    """The documents of `results` that exist: its REPORT.md and TABLES.md, the README beside it."""
    results = Path(results)
    return [Path(os.path.normpath(results / d)) for d in DOCUMENTS if (results / d).is_file()]


def write_report(results: str | os.PathLike) -> list[Path]:
    """Regenerate the marked blocks of every document of `results` in place (each written
    atomically, and only when a block changed); returns the documents kept up to date."""
    tables = Tables(Path(results))
    out = []
    for doc in documents(results):
        text = doc.read_text()
        new = render(text, tables, doc.parent)
        if new != text:
            write_text(doc, new)
        out.append(doc)
    return out


def prose_numbers(text: str) -> list[str]:
    """Result numbers typed into the prose: outside the generated blocks, code and links."""
    prose = BLOCK_RE.sub("", text)
    prose = re.sub(r"```.*?```", "", prose, flags=re.DOTALL)
    prose = re.sub(r"`[^`\n]*`|\]\([^)]*\)|<!--.*?-->", "", prose, flags=re.DOTALL)
    prose = prose.replace("95% interval", "")  # the confidence level, a protocol constant
    found = []
    for line in prose.splitlines():
        if PROSE_NUMBER_RE.search(line):
            found.append(line.strip())
    return found


def check_report(results: str | os.PathLike) -> list[str]:
    """What is out of date, one line each (empty: nothing): blocks whose table changed, tables the
    prose cites that its document does not hold, result numbers in REPORT.md's prose, files the
    index does not name (when results/TABLES.md exists)."""
    results = Path(results)
    tables = Tables(results)
    problems = []
    for doc in documents(results):
        text = doc.read_text()
        shown = doc.name if doc.parent == results else os.path.relpath(doc, results.parent)
        held = set()
        try:
            _check_markers(text)
            for m in BLOCK_RE.finditer(text):
                held.add(BLOCKS[m["name"]].label if m["name"] in BLOCKS else m["name"])
                if render_block(m["name"], tables, doc.parent) != m["body"]:
                    problems.append(
                        f"{shown}: {BLOCKS[m['name']].label} ({m['name']}) is stale: run `python -m pipeline figures`"
                    )
        except ReportError as err:
            problems.append(f"{shown}: {err}")
        cited = {f"Table {c}" for c in CITATION_RE.findall(BLOCK_RE.sub("", text))}
        problems += [f"{shown}: the prose cites {c}, which no block of it holds" for c in sorted(cited - held)]
        if doc.name in PROSE_CHECKED and doc.parent == results:
            problems += [
                f"{shown}: a result typed into the prose (cite a table instead): {line}" for line in prose_numbers(text)
            ]
    if (results / "TABLES.md").is_file():
        problems += [
            f"results/{rel}: no entry in WRITERS (pipeline/report/markdown.py) says what writes it"
            for rel in indexed_files(results)
            if writer_of(rel) is None
        ]
    return problems
