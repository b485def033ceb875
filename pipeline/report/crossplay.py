"""The cross-play table and heatmaps (stage `crossplay`): red teams x opponents at each scale.

    crossplay_seeds.csv   one row per (red team, training seed, opponent): the run's rates
    crossplay.csv         one row per (policy, opponent, scale, obstacles): win_rate_mean and
                          its 95% interval, Student-t over the seeds where a red team has
                          seeds (a learned policy, a macro reference over each seed's skills),
                          a Wilson score interval over the episodes where it has one run
    crossplay_worst.csv   each policy's worst opponent (lowest mean win rate) at each scale
    crossplay_<tag>.png   a heatmap per scale: policies down, opponents across, the rate in
                          each cell
    robust_transfer_<n>v<n>.png   per left-out panel member, the win rate against it of the
                          paper's h-MADDPG and of the robust stage's leave-one-out runs
    scale_up_<n>v<n>.png  past the paper's largest scale (stage scale_up): the win rate of each
                          red team against each tactical panel member, with its 95% interval

`python -m pipeline figures` redraws the figures from crossplay.csv alone (`draw_heatmaps`).
"""

from __future__ import annotations

import re
import math
from pathlib import Path
from typing import Callable

import numpy as np
import pandas as pd
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from pipeline.env import SCALES
from pipeline.report.io import save_png, with_published, write_csv
from pipeline.report.stats import CONFIDENCE, normal_quantile, t_interval

TABLE = "crossplay.csv"
SEEDS_TABLE = "crossplay_seeds.csv"
WORST_TABLE = "crossplay_worst.csv"
COLUMNS = ["policy", "opponent", "scale", "obstacles", "win_rate_mean", "ci95_low", "ci95_high", "seeds"]
EXTRA = ["draw_rate_mean", "loss_rate_mean", "episodes"]


def wilson(rate: float, n: int, confidence: float = CONFIDENCE) -> tuple[float, float]:
    """The Wilson score interval of a binomial rate over n trials."""
    if n <= 0:
        return float("nan"), float("nan")
    z = normal_quantile(0.5 + confidence / 2)
    centre = (rate + z * z / (2 * n)) / (1 + z * z / n)
    half = z * math.sqrt(rate * (1 - rate) / n + z * z / (4 * n * n)) / (1 + z * z / n)
    return max(0.0, centre - half), min(1.0, centre + half)


def aggregate(rows: pd.DataFrame) -> pd.DataFrame:
    """crossplay.csv from the runs' rows (module docstring)."""
    keys = ["policy", "opponent", "scale", "obstacles"]
    out = []
    for key, g in rows.groupby(keys, sort=True):
        mean, low, high, n = t_interval(g["win_rate"].to_numpy())
        if n == 1:
            low, high = wilson(mean, int(g["episodes"].iloc[0]))
        out.append(
            {
                **dict(zip(keys, key)),
                "win_rate_mean": mean,
                "ci95_low": low,
                "ci95_high": high,
                "seeds": n,
                "draw_rate_mean": float(g["draw_rate"].mean()),
                "loss_rate_mean": float(g["loss_rate"].mean()),
                "episodes": int(g["episodes"].iloc[0]),
            }
        )
    return pd.DataFrame(out, columns=COLUMNS + EXTRA)


def worst_case(table: pd.DataFrame) -> pd.DataFrame:
    """Each policy's lowest mean win rate at each scale, and the opponent it comes from
    (the first in name order on a tie)."""
    ordered = table.sort_values(["policy", "scale", "obstacles", "win_rate_mean", "opponent"])
    worst = ordered.groupby(["policy", "scale", "obstacles"], sort=True).head(1)
    return worst[COLUMNS].reset_index(drop=True)


def _order(labels: list[str], first: tuple[str, ...]) -> list[str]:
    return [x for x in first if x in labels] + sorted(x for x in labels if x not in first)


ROW_ORDER = ("hmaddpg", "maddpg", "iddpg", "expert_macro", "random_macro", "expert_macro_scripted",
             "random_macro_scripted", "heuristic", "pursuit")  # fmt: skip


def heatmap(table: pd.DataFrame, scale: int, obstacles: bool) -> Figure:
    """Policies (rows) x opponents (columns) of one scale, the mean win rate in each cell."""
    t = table[(table["scale"] == scale) & (table["obstacles"] == obstacles)]
    rows = _order(sorted(t["policy"].unique()), ROW_ORDER)
    scripted = sorted(o for o in t["opponent"].unique() if f"_{scale}v{scale}" not in o)
    cols = _order(scripted, ("heuristic",)) + sorted(o for o in t["opponent"].unique() if o not in scripted)
    grid = t.pivot(index="policy", columns="opponent", values="win_rate_mean").reindex(index=rows, columns=cols)
    setting = "with obstacles" if obstacles else "without obstacles"
    return grid_figure(grid, f"Cross-play win rate of red, {scale}v{scale} {setting}")


def grid_figure(
    grid: pd.DataFrame,
    title: str,
    cell: tuple[float, float] = (0.62, 0.42),
    text: Callable[[float], str] = "{:.2f}".format,
) -> Figure:
    """A win-rate grid (red teams down, blue opponents across, rates in [0, 1]) as a heatmap
    with each cell's rate written in it by `text`; `cell` is a cell's size in inches."""
    rows, cols = list(grid.index), list(grid.columns)
    fig = Figure(figsize=(1.0 + cell[0] * len(cols), 1.2 + cell[1] * len(rows)))
    FigureCanvasAgg(fig)
    ax = fig.subplots()
    ax.imshow(grid.to_numpy(np.float64), cmap="RdYlGn", vmin=0.0, vmax=1.0, aspect="auto")
    for i in range(len(rows)):
        for j in range(len(cols)):
            v = grid.iat[i, j]
            if np.isfinite(v):
                ax.text(j, i, text(v), ha="center", va="center", fontsize=7)
    ax.set_xticks(range(len(cols)), cols, rotation=60, ha="right", fontsize=7)
    ax.set_yticks(range(len(rows)), rows, fontsize=7)
    ax.set_xlabel("blue opponent")
    ax.set_ylabel("red team")
    ax.set_title(title, fontsize=9)
    fig.tight_layout()
    return fig


def heatmap_name(scale: int, obstacles: bool) -> str:
    return f"crossplay_{scale}v{scale}" + ("_obstacles" if obstacles else "") + ".png"


ROBUST_LABEL = re.compile(r"^hmaddpg(?P<league>_league)?_(?:loo_(?P<left_out>[a-z]+)|panel)$")
"""The policy labels of stages.robust and stages.scale_up: hmaddpg[_league]_loo_<member>, hmaddpg[_league]_panel."""
ROBUST_LEFT_OUT, ROBUST_PANEL, ROBUST_HOME = 0.70, 0.80, 0.85
"""Issue 23's goals for the league: the left-out member, every scripted panel member, the heuristic."""


def robust_label(label: str) -> tuple[bool, str | None] | None:
    """(league?, the left-out member or None for the whole panel) of a robust policy label, else None."""
    m = ROBUST_LABEL.match(label)
    return None if m is None else (m["league"] is not None, m["left_out"])


TRANSFER_BARS = (("hmaddpg", "paper (heuristic only)"), ("hmaddpg_loo", "fixed mix"), ("hmaddpg_league_loo", "league"))


def bar_chart(
    t: pd.DataFrame,
    members: list[str],
    bars: list[tuple[Callable[[str], str], str]],
    goal: tuple[float, str],
    xlabel: str,
    title: str,
    ncol: int,
) -> Figure:
    """Grouped bars of red's win rate [95% CI] from crossplay rows `t`: a group per blue
    opponent of `members`, a bar per (policy of the member, legend name) of `bars`."""
    fig = Figure(figsize=(max(5.0, 1.6 + 1.2 * len(members)), 3.8))
    FigureCanvasAgg(fig)
    ax = fig.subplots()
    width = 0.8 / len(bars)
    for k, (policy_for, name) in enumerate(bars):
        x, mean, err = [], [], []
        for i, member in enumerate(members):
            r = t[(t["policy"] == policy_for(member)) & (t["opponent"] == member)]
            if len(r):
                x.append(i + (k - (len(bars) - 1) / 2) * width)
                mean.append(float(r["win_rate_mean"].iloc[0]))
                err.append([mean[-1] - float(r["ci95_low"].iloc[0]), float(r["ci95_high"].iloc[0]) - mean[-1]])
        if x:
            ax.bar(x, mean, width, yerr=np.array(err).T, capsize=2, label=name)
    ax.axhline(goal[0], color="0.4", lw=0.8, ls="--", label=goal[1])
    ax.set_xticks(range(len(members)), members)
    ax.set_ylim(0.0, 1.0)
    ax.set_xlabel(xlabel)
    ax.set_ylabel("red win rate [95% CI]")
    ax.set_title(title, fontsize=9)
    ax.legend(fontsize=7, loc="upper center", bbox_to_anchor=(0.5, -0.2), ncol=ncol, frameon=False)
    fig.tight_layout()
    return fig


def _fixed(policy: str) -> Callable[[str], str]:
    """The same red team against every member."""
    return lambda member: policy


def _left_out(prefix: str) -> Callable[[str], str]:
    """The leave-one-out run that never met the member."""
    return lambda member: f"{prefix}_{member}"


def transfer_figure(table: pd.DataFrame, scale: int) -> Figure | None:
    """Win rate [95% CI] against each left-out panel member: the paper's h-MADDPG, which met
    none of them, beside the leave-one-out runs of the fixed mix and of the league; None
    without leave-one-out runs at `scale`."""
    t = table[(table["scale"] == scale) & ~table["obstacles"].astype(bool)]
    left = sorted({lab[1] for lab in map(robust_label, t["policy"].unique()) if lab is not None and lab[1]})
    if not left:
        return None
    bars = [(_fixed(prefix) if prefix == "hmaddpg" else _left_out(prefix), name) for prefix, name in TRANSFER_BARS]
    return bar_chart(
        t,
        left,
        bars,
        (ROBUST_LEFT_OUT, "goal"),
        "left-out blue opponent (never met in training)",
        f"Transfer to an unseen opponent, h-MADDPG {scale}v{scale}",
        ncol=4,
    )


SCALE_BARS = (
    ("hmaddpg", "h-MADDPG (paper: heuristic only)"),
    ("hmaddpg_league_panel", "h-MADDPG, league of the panel"),
    ("expert_macro", "expert macros"),
    ("random_macro", "random macros"),
    ("pursuit", "pursuit (scripted red)"),
)
UNTACTICAL = ("idle", "random")
"""Panel members that are sanity checks rather than tactics: left out of the scale figure and Table R26."""


def scripted_panel(opponents) -> list[str]:
    """The scripted opponents among `opponents`, the heuristic (the training opponent) first;
    learned opponents are named `<algo>_<n>v<n>_s<k>`."""
    names = sorted(o for o in opponents if not re.search(r"_\d+v\d+", o))
    return [o for o in ("heuristic",) if o in names] + [o for o in names if o != "heuristic"]


def scale_figure(table: pd.DataFrame, scale: int) -> Figure | None:
    """Past the paper's largest scale: red's win rate [95% CI] against each tactical panel
    member (the heuristic first), for the paper's h-MADDPG, the league, the macro references
    and the scripted pursuit red team; None at the paper's scales or without a learned red team."""
    t = table[(table["scale"] == scale) & ~table["obstacles"].astype(bool)]
    present = set(t["policy"])
    if scale <= max(SCALES) or not present & {"hmaddpg", "hmaddpg_league_panel"}:
        return None
    members = [o for o in scripted_panel(set(t["opponent"])) if o not in UNTACTICAL]
    bars = [(_fixed(p), name) for p, name in SCALE_BARS if p in present]
    title = f"Past 10 vs 10: red teams at {scale}v{scale}, no obstacles"
    return bar_chart(t, members, bars, (ROBUST_PANEL, "goal (league)"), "blue opponent", title, ncol=3)


def draw_heatmaps(results: Path) -> list[Path]:
    """Every heatmap from results/tables/crossplay.csv (none when it is absent)."""
    path = results / "tables" / TABLE
    if not path.exists():
        return []
    table = pd.read_csv(path)
    settings = sorted(set(zip(table["scale"].astype(int), table["obstacles"].astype(bool))))
    paths = [save_png(results / "figures" / heatmap_name(s, o), heatmap(table, s, o)) for s, o in settings]
    for scale in sorted({s for s, _ in settings}):
        for name, draw in (("robust_transfer", transfer_figure), ("scale_up", scale_figure)):
            fig = draw(table, scale)
            if fig is not None:
                paths.append(save_png(results / "figures" / f"{name}_{scale}v{scale}.png", fig))
    return paths


SETTING = ["scale", "obstacles"]
"""A cross-play setting: the rows of one scale and obstacle setting come from one set of runs."""


def build_crossplay(rows: pd.DataFrame, results: Path, keep_published: bool = False) -> list[Path]:
    """The three tables and the heatmaps from the runs' rows; with `keep_published`, the
    published rows of every setting that `rows` lacks stay as they are (a setting is
    published whole, from one set of runs: its opponents are the scale's published policies
    when it was planned, so a part can only replace whole settings)."""
    tables = results / "tables"
    table = aggregate(rows)
    if keep_published:
        rows = with_published(tables / SEEDS_TABLE, rows, SETTING)
        table = with_published(tables / TABLE, table, SETTING)
    rows = rows.sort_values([*SETTING, "policy", "seed", "opponent"]).reset_index(drop=True)
    table = table.sort_values(["policy", "opponent", *SETTING]).reset_index(drop=True)  # aggregate's order
    paths = [
        write_csv(tables / SEEDS_TABLE, rows),
        write_csv(tables / TABLE, table),
        write_csv(tables / WORST_TABLE, worst_case(table)),
    ]
    return paths + draw_heatmaps(results)
