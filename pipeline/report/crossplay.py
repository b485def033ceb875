"""The cross-play table and heatmaps (stage `crossplay`): red teams x opponents at each scale.

    crossplay_seeds.csv   one row per (red team, training seed, opponent): the run's rates
    crossplay.csv         one row per (policy, opponent, scale, obstacles): win_rate_mean and
                          its 95% interval, Student-t over the seeds where a red team has
                          seeds (a learned policy, a macro reference over each seed's skills),
                          a Wilson score interval over the episodes where it has one run
    crossplay_worst.csv   each policy's worst opponent (lowest mean win rate) at each scale
    crossplay_<tag>.png   a heatmap per scale: policies down, opponents across, the rate in
                          each cell

`python -m pipeline figures` redraws the heatmaps from crossplay.csv alone (`draw_heatmaps`).
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pandas as pd
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from scipy import stats as sps

from pipeline.report.io import save_png, write_csv
from pipeline.report.stats import CONFIDENCE, t_interval

TABLE = "crossplay.csv"
SEEDS_TABLE = "crossplay_seeds.csv"
WORST_TABLE = "crossplay_worst.csv"
COLUMNS = ["policy", "opponent", "scale", "obstacles", "win_rate_mean", "ci95_low", "ci95_high", "seeds"]
EXTRA = ["draw_rate_mean", "loss_rate_mean", "episodes"]


def wilson(rate: float, n: int, confidence: float = CONFIDENCE) -> tuple[float, float]:
    """The Wilson score interval of a binomial rate over n trials."""
    if n <= 0:
        return float("nan"), float("nan")
    z = float(sps.norm.ppf(0.5 + confidence / 2))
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
    fig = Figure(figsize=(1.0 + 0.62 * len(cols), 1.2 + 0.42 * len(rows)))
    FigureCanvasAgg(fig)
    ax = fig.subplots()
    ax.imshow(grid.to_numpy(np.float64), cmap="RdYlGn", vmin=0.0, vmax=1.0, aspect="auto")
    for i in range(len(rows)):
        for j in range(len(cols)):
            v = grid.iat[i, j]
            if np.isfinite(v):
                ax.text(j, i, f"{v:.2f}", ha="center", va="center", fontsize=7)
    ax.set_xticks(range(len(cols)), cols, rotation=60, ha="right", fontsize=7)
    ax.set_yticks(range(len(rows)), rows, fontsize=7)
    ax.set_xlabel("blue opponent")
    ax.set_ylabel("red team")
    setting = "with obstacles" if obstacles else "without obstacles"
    ax.set_title(f"Cross-play win rate of red, {scale}v{scale} {setting}", fontsize=9)
    fig.tight_layout()
    return fig


def heatmap_name(scale: int, obstacles: bool) -> str:
    return f"crossplay_{scale}v{scale}" + ("_obstacles" if obstacles else "") + ".png"


def draw_heatmaps(results: Path) -> list[Path]:
    """Every heatmap from results/tables/crossplay.csv (none when it is absent)."""
    path = results / "tables" / TABLE
    if not path.exists():
        return []
    table = pd.read_csv(path)
    settings = sorted(set(zip(table["scale"].astype(int), table["obstacles"].astype(bool))))
    return [save_png(results / "figures" / heatmap_name(s, o), heatmap(table, s, o)) for s, o in settings]


def build_crossplay(rows: pd.DataFrame, results: Path) -> list[Path]:
    """The three tables and the heatmaps from the runs' rows."""
    rows = rows.sort_values(["scale", "obstacles", "policy", "seed", "opponent"]).reset_index(drop=True)
    table = aggregate(rows)
    tables = results / "tables"
    paths = [
        write_csv(tables / SEEDS_TABLE, rows),
        write_csv(tables / TABLE, table),
        write_csv(tables / WORST_TABLE, worst_case(table)),
    ]
    return paths + draw_heatmaps(results)
