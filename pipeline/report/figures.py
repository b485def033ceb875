"""The paper's figures from results/ alone (DESIGN.md section 7; paper section 5).

    fig3  win rate vs env steps, h-MADDPG / MADDPG / i-DDPG, 3v3 | 5v5 | 10v10, no obstacles
    fig4  macro labels of the red agents in one 3v3 h-MADDPG episode at t = 7, 21, 35
    fig5  the initial 3v3 scene with obstacles (seed FIG5_SEED: a picture of the scenario,
          drawn by the simulator, not a result)
    fig6  fig3 with obstacles
    fig7  h-MADDPG with / without action masking / death masking
    fig8  h-MADDPG with the agent-specific global state / the concatenated observations
    fig9  h-MADDPG with macro interval n in {1, 3, 5, 7, 10}

Every curve is the mean over seeds of the window-3 trailing moving average with its Student-t
95% band (`stats.curves`); the expert and random macro policies of the same scale and obstacle
setting are dashed horizontal lines (their mean over reference seeds). Panels per scale side by
side. Each figure is a `matplotlib.figure.Figure` on an Agg canvas (no pyplot state), saved as
a metadata-free PNG at a fixed dpi with a CSV of the plotted numbers beside it, so the same
table gives byte-identical files. A figure without data says so in its panels and adds one
warning line; it is never skipped and never an error.
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

import numpy as np
import pandas as pd
from matplotlib import colormaps
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from matplotlib.lines import Line2D
from matplotlib.ticker import FuncFormatter

from pipeline.env import SCALES, SwarmBatch, SwarmConfig
from pipeline.env.render import TEAM_COLORS, draw_arena
from pipeline.report import stats
from pipeline.report.io import save_png, write_csv
from pipeline.report.recording import EpisodeFrames, find_fig4_recording, read_episode
from pipeline.report.table import interval_of

FIG4_TIMES = (7, 21, 35)
FIG5_SEED = 0
INTERVALS = (1, 3, 5, 7, 10)
PANEL_SIZE = (4.0, 3.3)  # inches per panel
ALGORITHM_STYLE = {"hmaddpg": ("h-MADDPG", "#d62728"), "maddpg": ("MADDPG", "#1f77b4"), "iddpg": ("i-DDPG", "#2ca02c")}
REFERENCES = {"expert": ("expert macro rules", "black"), "random": ("random macros", "0.45")}
CURVE_CSV = ["algorithm", "scale", "env_steps", "mean", "ci_low", "ci_high", "seeds"]
VARIANT_CSV = ["algorithm", "variant", "scale", "env_steps", "mean", "ci_low", "ci_high", "seeds"]


@dataclass(frozen=True)
class Series:
    """One curve family: rows of the runs table, drawn in one colour on every panel."""

    label: str
    color: str
    algorithm: str
    variant: str  # the variant as written to the CSV
    select: Callable[[pd.DataFrame], pd.DataFrame]


@dataclass
class Built:
    """What building the figures wrote and what it had to say."""

    paths: list[Path] = field(default_factory=list)
    warnings: list[str] = field(default_factory=list)


def _variant_rows(algorithm: str, variants: tuple[str, ...]) -> Callable[[pd.DataFrame], pd.DataFrame]:
    def select(df: pd.DataFrame) -> pd.DataFrame:
        return df[(df["algorithm"] == algorithm) & df["variant"].isin(variants)]

    return select


def _interval_rows(n: int) -> Callable[[pd.DataFrame], pd.DataFrame]:
    """h-MADDPG rows of macro interval n: variant interval_n, or default when n is 5 (an
    explicit interval_5 wins over default for a seed that has both)."""

    def select(df: pd.DataFrame) -> pd.DataFrame:
        part = df[(df["algorithm"] == "hmaddpg") & (df["variant"].map(interval_of) == n)]
        if part.empty:
            return part
        explicit = part[part["variant"] != "default"]
        return pd.concat([explicit, part[(part["variant"] == "default") & ~part["seed"].isin(explicit["seed"])]])

    return select


def fig3_series() -> list[Series]:
    return [
        Series(label, color, algo, "default", _variant_rows(algo, ("default",)))
        for algo, (label, color) in ALGORITHM_STYLE.items()
    ]


def _hmaddpg(label: str, color: str, variant: str) -> Series:
    return Series(label, color, "hmaddpg", variant, _variant_rows("hmaddpg", (variant,)))


def fig7_series() -> list[Series]:
    return [
        _hmaddpg("h-MADDPG (both masks)", "#d62728", "default"),
        _hmaddpg("no action masking", "#9467bd", "no_action_mask"),
        _hmaddpg("no death masking", "#8c564b", "no_death_mask"),
    ]


def fig8_series() -> list[Series]:
    return [
        _hmaddpg("agent-specific global state", "#d62728", "default"),
        _hmaddpg("concatenated observations", "#17becf", "concat_obs"),
    ]


def fig9_series(runs: pd.DataFrame) -> list[Series]:
    present = {interval_of(v) for v in runs.loc[runs["algorithm"] == "hmaddpg", "variant"].unique()}
    ns = sorted(set(INTERVALS) | {n for n in present if n is not None})
    colors = _viridis(len(ns))
    return [Series(f"n = {n}", colors[k], "hmaddpg", f"interval_{n}", _interval_rows(n)) for k, n in enumerate(ns)]


def _viridis(k: int) -> list[str]:
    cmap = colormaps["viridis"]
    return [
        "#%02x%02x%02x" % tuple(int(round(255 * c)) for c in cmap(x)[:3])
        for x in (np.linspace(0.0, 0.85, k) if k > 1 else [0.0])
    ]


# ---- the curve figures -------------------------------------------------------------------


def _figure(ncols: int, nrows: int = 1, bottom: float = 0.28, top: float = 0.84) -> tuple[Figure, list]:
    fig = Figure(figsize=(PANEL_SIZE[0] * ncols, PANEL_SIZE[1] * nrows + 0.6))
    FigureCanvasAgg(fig)
    axes = fig.subplots(nrows, ncols, squeeze=False).ravel().tolist()
    fig.subplots_adjust(left=0.06 if ncols > 1 else 0.15, right=0.98, bottom=bottom, top=top, wspace=0.22)
    return fig, axes


def _steps_label(v: float, _pos=None) -> str:
    if v == 0:
        return "0"
    for div, unit in ((1e6, "M"), (1e3, "k")):
        if abs(v) >= div:
            return f"{v / div:.4g}{unit}"
    return f"{v:.4g}"


def _no_data(ax, text: str) -> None:
    ax.text(0.5, 0.5, text, transform=ax.transAxes, ha="center", va="center", fontsize=9, color="0.4", wrap=True)


def _reference_levels(refs: pd.DataFrame | None, obstacles: bool) -> pd.DataFrame:
    """algorithm, scale, mean, ci_low, ci_high, seeds of the reference policies."""
    cols = ["algorithm", "scale", "mean", "ci_low", "ci_high", "seeds"]
    if refs is None or refs.empty:
        return pd.DataFrame(columns=cols)
    part = refs[refs["obstacles"] == obstacles]
    rows = [
        (a, int(s), *stats.t_interval(p["win_rate"].to_numpy()))
        for (a, s), p in part.groupby(["algorithm", "scale"], sort=True)
    ]
    return pd.DataFrame(rows, columns=cols)


def curve_figure(
    name: str,
    title: str,
    runs: pd.DataFrame,
    refs: pd.DataFrame | None,
    obstacles: bool,
    series: list[Series],
    variant_csv: bool,
) -> tuple[Figure, pd.DataFrame, list[str]]:
    """Win rate vs env steps, one panel per scale, one curve per series, reference lines."""
    subset = runs[runs["obstacles"] == obstacles]
    scales = sorted(set(SCALES) | set(int(s) for s in subset["scale"].unique()))
    levels = _reference_levels(refs, obstacles)
    setting = "with obstacles" if obstacles else "without obstacles"
    fig, axes = _figure(len(scales))
    rows, drawn = [], set()
    for ax, scale in zip(axes, scales):
        here = subset[subset["scale"] == scale]
        panel_rows, panel_drawn = _curve_panel(ax, scale, here, series, levels[levels["scale"] == scale], setting)
        rows += panel_rows
        drawn |= panel_drawn
    axes[0].set_ylabel("win rate", fontsize=9)
    _curve_legend(fig, series, drawn, levels)
    fig.suptitle(title, fontsize=11)
    return fig, _curve_table(rows, variant_csv), _absent_warnings(name, setting, series, drawn)


def _curve_panel(
    ax, scale: int, here: pd.DataFrame, series: list[Series], levels: pd.DataFrame, setting: str
) -> tuple[list[dict], set[str]]:
    """One scale's panel: each series' mean curve and band, then the reference lines at their
    levels; returns its CSV rows and the labels of the series it drew."""
    rows, drawn, xmax = [], set(), 0
    for s in series:
        c = stats.curves(s.select(here), [])
        if c.empty:
            continue
        drawn.add(s.label)
        x = c["env_steps"].to_numpy(float)
        xmax = max(xmax, x.max())
        ax.plot(x, c["mean"], color=s.color, linewidth=1.4, label=s.label, zorder=3)
        low, high = c["ci_low"].to_numpy(float), c["ci_high"].to_numpy(float)
        ax.fill_between(x, low, high, color=s.color, alpha=0.2, linewidth=0, zorder=2)
        rows += [_csv_row(s.algorithm, s.variant, scale, r.env_steps, r) for r in c.itertuples(index=False)]
    for r in levels.itertuples(index=False):
        label, color = REFERENCES[r.algorithm]
        ax.axhline(r.mean, color=color, linestyle="--", linewidth=1.0, label=label, zorder=2.5)
        rows.append(_csv_row(r.algorithm, "", scale, pd.NA, r))
    _style_panel(ax, scale, xmax, setting)
    return rows, drawn


def _csv_row(algorithm: str, variant: str, scale: int, env_steps, r) -> dict:
    """A plotted number: a curve's point (or a reference level, without env steps) and its band."""
    return {
        "algorithm": algorithm,
        "variant": variant,
        "scale": scale,
        "env_steps": env_steps,
        "mean": r.mean,
        "ci_low": r.ci_low,
        "ci_high": r.ci_high,
        "seeds": r.seeds,
    }


def _style_panel(ax, scale: int, xmax: float, setting: str) -> None:
    if xmax == 0:
        _no_data(ax, f"no {scale}v{scale} runs {setting} yet")
        ax.set_xticks([])
    _style_rate_axes(ax, xmax, f"{scale} vs. {scale}")


def _style_rate_axes(ax, xmax: float, title: str) -> None:
    """A rate in [0, 1] against env steps up to `xmax`, as every curve panel draws it."""
    ax.set_xlim(0, xmax if xmax > 0 else 1)
    ax.set_ylim(0, 1)
    ax.xaxis.set_major_formatter(FuncFormatter(_steps_label))
    ax.set_title(title, fontsize=10)
    ax.set_xlabel("environment steps", fontsize=9)
    ax.tick_params(labelsize=8)
    ax.grid(True, color="0.9", linewidth=0.6)


def _curve_legend(fig: Figure, series: list[Series], drawn: set[str], levels: pd.DataFrame) -> None:
    """Every series (marked "(no runs)" where no panel drew it), then the reference policies."""
    handles = [Line2D([], [], color=s.color, linewidth=1.6) for s in series]
    labels = [s.label if s.label in drawn else f"{s.label} (no runs)" for s in series]
    for algo in sorted(set(levels["algorithm"])):
        label, color = REFERENCES[algo]
        handles.append(Line2D([], [], color=color, linestyle="--", linewidth=1.0))
        labels.append(label)
    fig.legend(handles, labels, loc="lower center", ncol=min(len(labels), 6), fontsize=8, frameon=False)


RATES = (("win_rate", "win rate"), ("draw_rate", "draw rate"), ("loss_rate", "loss rate"))


def runs_figure(runs: list[tuple[str, pd.DataFrame]]) -> Figure:
    """Win, draw and loss rates against env steps of single runs (`python -m pipeline plot`):
    one panel per rate, one curve per (label, evaluation table), in the curve figures' style;
    the points are the run's own evaluations, unsmoothed."""
    fig, axes = _figure(len(RATES), bottom=0.32 if len(runs) > 3 else 0.28)
    colors = _viridis(len(runs))
    xmax = max(float(table["env_steps"].max()) for _, table in runs)
    for ax, (column, title) in zip(axes, RATES):
        for color, (label, table) in zip(colors, runs):
            # unclipped: a rate of exactly 0 or 1 lies on the frame and would be hidden under it
            ax.plot(
                table["env_steps"], table[column], color=color, linewidth=1.4, marker=".", label=label, clip_on=False
            )
        _style_rate_axes(ax, xmax, title)
    axes[0].set_ylabel("rate over the evaluation episodes", fontsize=9)
    handles = [Line2D([], [], color=color, linewidth=1.6) for color in colors]
    fig.legend(
        handles, [label for label, _ in runs], loc="lower center", ncol=min(len(runs), 4), fontsize=8, frameon=False
    )
    return fig


def _curve_table(rows: list[dict], variant_csv: bool) -> pd.DataFrame:
    table = pd.DataFrame(rows, columns=VARIANT_CSV)
    table["env_steps"] = table["env_steps"].astype("Int64")
    table["seeds"] = table["seeds"].astype("Int64")
    return table if variant_csv else table[CURVE_CSV]


def _absent_warnings(name: str, setting: str, series: list[Series], drawn: set[str]) -> list[str]:
    absent = [s.label for s in series if s.label not in drawn]
    if not absent:
        return []
    told = "the figure says so" if len(absent) == len(series) else "the figure leaves them out"
    return [f"{name}: no runs {setting} for {', '.join(absent)} in runs.parquet; {told}"]


# ---- arena figures -----------------------------------------------------------------------


def _zoom(points: np.ndarray, arena_half: float, margin: float = 700.0, least: float = 1200.0):
    """A square view (cx, cy, half) around `points` [P, 2], inside the arena."""
    lo, hi = points.min(0), points.max(0)
    centre = (lo + hi) / 2
    half = min(max(float((hi - lo).max()) / 2 + margin, least), arena_half)
    centre = np.clip(centre, -arena_half + half, arena_half - half)
    return float(centre[0]), float(centre[1]), half


def _team_legend(fig: Figure) -> None:
    handles = [
        Line2D([], [], marker="o", linestyle="", color=TEAM_COLORS[0]),
        Line2D([], [], marker="o", linestyle="", color=TEAM_COLORS[1]),
        Line2D([], [], marker="x", linestyle="", color="0.4"),
        Line2D([], [], marker="o", linestyle="", markersize=10, color="0.55"),
    ]
    fig.legend(
        handles,
        ["red team", "blue team (heuristic)", "destroyed", "obstacle"],
        loc="lower center",
        ncol=4,
        fontsize=8,
        frameon=False,
    )


def fig4(episode: EpisodeFrames | None, source: str = "") -> tuple[Figure, pd.DataFrame, list[str]]:
    """Three panels of one 3v3 episode at t = 7, 21, 35 with each red agent's macro label.
    `source`: the recording's path (shown when the episode is None: it could not be read)."""
    fig, axes = _figure(len(FIG4_TIMES), bottom=0.14, top=0.86)
    fig.set_size_inches(PANEL_SIZE[0] * len(FIG4_TIMES), PANEL_SIZE[0] + 0.6)
    cols = ["t", "frame", "team", "index", "x", "y", "heading_deg", "alive", "label"]
    rows = []
    if episode is None:
        for ax, t in zip(axes, FIG4_TIMES):
            _no_data(
                ax,
                f"cannot read the recording\n{Path(source).name}"
                if source
                else "no 3v3 h-MADDPG episode\nrecording under results/ yet",
            )
            ax.set_title(f"({'abc'[FIG4_TIMES.index(t)]}) t = {t}", fontsize=10)
            ax.set_xticks([])
            ax.set_yticks([])
        fig.suptitle("Fig. 4: macro actions selected in one 3 vs. 3 episode", fontsize=11)
        why = (
            []
            if source
            else [
                "fig4: no 3v3 h-MADDPG episode recording found under results/ "
                "(see pipeline/report/recording.py); the figure says so"
            ]
        )
        return fig, pd.DataFrame(columns=cols), why
    cfg, n = episode.cfg, episode.cfg.n_per_team
    frames = [min(t, episode.frames - 1) for t in FIG4_TIMES]
    cx, cy, half = _zoom(episode.pos[frames].reshape(-1, 2), cfg.arena_half)
    for k, (ax, t, f) in enumerate(zip(axes, FIG4_TIMES, frames)):
        snap = episode.snapshot(f)
        draw_arena(ax, snap, cfg, labels=list(episode.labels[f]))
        ax.set_xlim(cx - half, cx + half)
        ax.set_ylim(cy - half, cy + half)
        note = "" if f == t else f" (episode ended at t = {f})"
        ax.set_title(f"({'abc'[k]}) t = {t}{note}", fontsize=10)
        for m in range(2 * n):
            team, i = ("red", m) if m < n else ("blue", m - n)
            rows.append(
                {
                    "t": t,
                    "frame": f,
                    "team": team,
                    "index": i,
                    "x": snap["pos"][m, 0],
                    "y": snap["pos"][m, 1],
                    "heading_deg": float(np.degrees(snap["heading"][m])),
                    "alive": bool(snap["alive"][m]),
                    "label": episode.labels[f][i] if team == "red" else "",
                }
            )
    _team_legend(fig)
    fig.suptitle(
        f"Fig. 4: macro actions selected in one 3 vs. 3 episode ({episode.name or Path(source).name})", fontsize=11
    )
    return fig, pd.DataFrame(rows, columns=cols), []


def fig5(seed: int = FIG5_SEED) -> tuple[Figure, pd.DataFrame, list[str]]:
    """The initial 3v3 scene with obstacles, from the simulator under a fixed seed."""

    cfg = SwarmConfig(n_per_team=3, obstacles=True)
    sim = SwarmBatch(cfg, num_envs=1, seed=seed, autoreset=False)
    sim.reset()
    snap = sim.snapshot(0)
    fig, (ax,) = _figure(1, bottom=0.14, top=0.9)
    fig.set_size_inches(PANEL_SIZE[0] * 1.4, PANEL_SIZE[0] * 1.4 + 0.4)
    draw_arena(ax, snap, cfg, labels=[f"red_{i}" for i in range(cfg.n_per_team)])
    obst = snap["obstacles"]
    pts = np.concatenate([snap["pos"], obst[:, :2] - obst[:, 2:3], obst[:, :2] + obst[:, 2:3]])
    cx, cy, half = _zoom(pts, cfg.arena_half, margin=400.0)
    ax.set_xlim(cx - half, cx + half)
    ax.set_ylim(cy - half, cy + half)
    ax.set_xlabel("x (m)", fontsize=8)
    ax.set_ylabel("y (m)", fontsize=8)
    ax.set_title(f"Fig. 5: initial 3 vs. 3 scene with obstacles (seed {seed}, t = 0)", fontsize=10)
    _team_legend(fig)
    rows = [
        {
            "kind": "uav",
            "team": "red" if m < cfg.n_per_team else "blue",
            "index": m % cfg.n_per_team,
            "x": snap["pos"][m, 0],
            "y": snap["pos"][m, 1],
            "heading_deg": float(np.degrees(snap["heading"][m])),
            "radius": cfg.uav_radius,
        }
        for m in range(cfg.n_agents)
    ]
    rows += [
        {"kind": "obstacle", "team": "", "index": k, "x": x, "y": y, "heading_deg": np.nan, "radius": r}
        for k, (x, y, r) in enumerate(obst)
    ]
    return fig, pd.DataFrame(rows), []


# ---- all of them -------------------------------------------------------------------------


def _curve_specs(runs: pd.DataFrame) -> dict[str, tuple[str, bool, list[Series], bool]]:
    """The win-rate figures: name -> (title, with obstacles, series, CSV with a variant column)."""
    return {
        "fig3": ("Fig. 3: win rate vs. environment steps, no obstacles", False, fig3_series(), False),
        "fig6": ("Fig. 6: win rate vs. environment steps, with obstacles", True, fig3_series(), False),
        "fig7": ("Fig. 7: action masking and death masking (h-MADDPG, no obstacles)", False, fig7_series(), True),
        "fig8": (
            "Fig. 8: agent-specific global state vs. concatenated observations (h-MADDPG, no obstacles)",
            False,
            fig8_series(),
            True,
        ),
        "fig9": ("Fig. 9: macro action interval n (h-MADDPG, no obstacles)", False, fig9_series(runs), True),
    }


def build_figures(
    runs: pd.DataFrame,
    refs: pd.DataFrame | None,
    out_dir: str | os.PathLike,
    results: str | os.PathLike | None = None,
    fig4_recording: str | os.PathLike | None = None,
) -> Built:
    """Write fig3 .. fig9 (.png + .csv) into `out_dir`. `results` is where Fig. 4 looks for
    its recording (recording.py), unless `fig4_recording` names one."""
    out_dir = Path(out_dir)
    built = Built()
    if refs is None:
        built.warnings.append("references.parquet is missing: the win-rate figures have no expert/random lines")

    def save(name: str, made) -> None:
        fig, table, warnings = made
        built.paths.append(save_png(out_dir / f"{name}.png", fig))
        built.paths.append(write_csv(out_dir / f"{name}.csv", table))
        built.warnings.extend(warnings)

    curves = _curve_specs(runs)

    def save_curve(name: str) -> None:
        title, obstacles, series, variant_csv = curves[name]
        save(name, curve_figure(name, title, runs, refs, obstacles, series, variant_csv))

    save_curve("fig3")
    save("fig4", _fig4_from(runs, results, fig4_recording, built.warnings))
    save("fig5", fig5())
    for name in ("fig6", "fig7", "fig8", "fig9"):
        save_curve(name)
    return built


def _fig4_from(
    runs: pd.DataFrame,
    results: str | os.PathLike | None,
    recording: str | os.PathLike | None,
    warnings: list[str],
) -> tuple[Figure, pd.DataFrame, list[str]]:
    """Fig. 4 from `recording`, or from the one recording.py finds under `results`; one that
    cannot be read adds a line to `warnings`."""
    if recording is None and results is not None:
        recording = find_fig4_recording(results, runs)
    episode = None
    if recording is not None:
        try:
            episode = read_episode(recording)
        except Exception as err:  # a damaged recording costs Fig. 4 its panels, not the report
            warnings.append(f"fig4: cannot read {recording} ({type(err).__name__}: {err})")
    return fig4(episode, str(recording or ""))
