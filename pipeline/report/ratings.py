"""Ratings (issue 34): one number per team on one scale, fitted over every pair of cross-play.

A team is a cross-play label with its seeds pooled: a scripted tactic (red or blue, the same
rating on both sides), a learned stage's policies (`hmaddpg`, `hmaddpg_league_panel`, ...;
a published policy flying blue, `hmaddpg_3v3_s0`, is the team `hmaddpg`), a macro reference.
Blue-only panel members (evade, flank, ...) are rated from their blue games alone.

The model is Davidson's (1970) Bradley-Terry model with ties and a side term: in a game of red
team i against blue team j

    P(red wins) : P(draw) : P(blue wins) = exp(r_i + h) : nu * exp((r_i + h + r_j) / 2) : exp(r_j)

so h is red's advantage (the start lines differ) and nu sets how often evenly matched teams
draw (P(draw) = nu / (2 + nu) for r_i + h = r_j). It is fitted per scale (and obstacle
setting) by maximum likelihood over every (red team, blue team) cell of
tables/crossplay_seeds.csv, mirror matches included, with a weak normal prior on the ratings
(`PRIOR_SD`) that only matters for a team that never won or drew, whose likelihood has no
maximum; such a team is written without a rating. Ratings are shown on Elo's scale, 400 / ln 10
points per unit of r (400 points: ten wins for every loss between two teams, draws aside),
with the heuristic, the paper's training opponent, at 0.

Intervals are 95% percentile intervals of a bootstrap (`REPLICATES`, seed `BOOTSTRAP_SEED`, so
a rerun writes the same bytes) over seeds and episodes: each replicate resamples every team's
seeds with replacement (a seed drawn twice counts its games twice, on both sides), then every
cell's 200 episodes from its own win / draw / loss rates.

Written by `python -m pipeline figures` from tables/crossplay_seeds.csv alone:

    tables/ratings.csv         team, scale, obstacles, rating, ci95_low, ci95_high, games
                               (episodes the team played, either side), sides (red, blue or
                               both)
    tables/ratings_model.csv   per scale and obstacle setting: teams, games, the side term h in
                               Elo points and the draw parameter nu, each with its interval
    figures/ratings.png        the ratings with their intervals, one panel per scale
    figures/crossplay_grouped_<n>v<n>.png   red teams x blue teams grouped by label (mean win
                               rate over seeds): the cross-play matrix at a readable width

and the report's Table R31 (`RATING_BLOCKS`).
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from scipy.optimize import minimize

from pipeline.report.blocks import CROSSPLAY_NAMES, Block, Tables, learner_name, markdown_table
from pipeline.report.crossplay import (
    ROW_ORDER,
    SEEDS_TABLE,
    UNTACTICAL,
    _order,
    grid_figure,
    robust_label,
    scripted_panel,
)
from pipeline.report.io import save_png, write_csv

TABLE = "tables/ratings.csv"
MODEL_TABLE = "tables/ratings_model.csv"
FIGURE = "figures/ratings.png"
COLUMNS = ["team", "scale", "obstacles", "rating", "ci95_low", "ci95_high", "games", "sides"]
MODEL_COLUMNS = ["scale", "obstacles", "teams", "games", "side", "side_ci95_low", "side_ci95_high"] + [
    "draw",
    "draw_ci95_low",
    "draw_ci95_high",
]
ELO = 400 / math.log(10)
ANCHOR = "heuristic"
PRIOR_SD = 10.0  # in units of r (about 1,700 Elo points): far wider than any fitted gap
REPLICATES = 200
BOOTSTRAP_SEED = 34  # the number


def grouped_name(scale: int) -> str:
    return f"figures/crossplay_grouped_{scale}v{scale}.png"


# ---- teams and games ----------------------------------------------------------------------------

LEARNED_RE = re.compile(r"_\d+v\d+")  # a published policy's run name holds its scale
SEED_RE = re.compile(r"_s(?P<seed>\d+)$")


def blue_team(opponent: str, scale: int) -> tuple[str, int]:
    """(team label, seed) of a blue opponent: a published policy's run name loses its scale,
    obstacles and seed as `pipeline.zoo.policy_label` does (without loading torch); a scripted
    member is its own label, with the one seed its red rows carry."""
    if not LEARNED_RE.search(opponent):
        return opponent, 0
    m = SEED_RE.search(opponent)
    label = opponent.replace(f"_{scale}v{scale}", "").replace("_obstacles", "")
    return SEED_RE.sub("", label), int(m["seed"]) if m else 0


@dataclass(frozen=True)
class Games:
    """The cells of one scale's cross-play: a (red team, red seed, blue team, blue seed) each.

    teams: the team labels, sorted; the arrays below index them, shape [C] unless noted
    """

    teams: tuple[str, ...]
    red: np.ndarray  # [C] red team
    blue: np.ndarray  # [C] blue team
    red_seed: np.ndarray  # [C] index of red's seed among its team's seeds
    blue_seed: np.ndarray  # [C]
    counts: np.ndarray  # [C, 3] red's wins, draws, losses
    seeds: tuple[int, ...]  # [K] how many seeds each team has


def games_of(rows: pd.DataFrame, scale: int) -> Games:
    """The cells of crossplay_seeds.csv rows of one scale (and obstacle setting)."""
    blue = [blue_team(o, scale) for o in rows["opponent"]]
    red_keys = list(zip(rows["policy"], rows["seed"].astype(int)))
    teams = tuple(sorted({t for t, _ in red_keys} | {t for t, _ in blue}))
    seeds = {t: sorted({s for u, s in red_keys + blue if u == t}) for t in teams}
    index = {t: k for k, t in enumerate(teams)}
    n = rows["episodes"].to_numpy(np.int64)
    wins = np.rint(rows["win_rate"].to_numpy() * n).astype(np.int64)
    draws = np.rint(rows["draw_rate"].to_numpy() * n).astype(np.int64)
    return Games(
        teams,
        np.array([index[t] for t, _ in red_keys], dtype=np.int64),
        np.array([index[t] for t, _ in blue], dtype=np.int64),
        np.array([seeds[t].index(s) for t, s in red_keys], dtype=np.int64),
        np.array([seeds[t].index(s) for t, s in blue], dtype=np.int64),
        np.stack([wins, draws, n - wins - draws], axis=1),
        tuple(len(seeds[t]) for t in teams),
    )


# ---- the model ----------------------------------------------------------------------------------


def _objective(theta: np.ndarray, red: np.ndarray, blue: np.ndarray, counts: np.ndarray, scale: float):
    """Negative log-likelihood (plus the prior) of theta = [r_1..r_K, h, log nu], and its gradient,
    divided by `scale` (the number of games) so the optimiser's tolerances do not depend on it."""
    k = len(theta) - 2
    r, h, log_nu = theta[:k], theta[k], theta[k + 1]
    s = np.stack([r[red] + h, log_nu + 0.5 * (r[red] + h + r[blue]), r[blue]], axis=1)  # win, draw, loss
    top = s.max(axis=1, keepdims=True)
    lse = top[:, 0] + np.log(np.exp(s - top).sum(axis=1))
    n = counts.sum(axis=1)
    ll = float((counts * s).sum() - (n * lse).sum())
    g = counts - n[:, None] * np.exp(s - lse[:, None])  # d ll / d s
    red_part = g[:, 0] + 0.5 * g[:, 1]
    grad_r = np.bincount(red, red_part, k) + np.bincount(blue, g[:, 2] + 0.5 * g[:, 1], k)
    grad = np.concatenate([grad_r - r / PRIOR_SD**2, [red_part.sum(), g[:, 1].sum()]])
    return (-ll + 0.5 * float(r @ r) / PRIOR_SD**2) / scale, -grad / scale


def fit(red: np.ndarray, blue: np.ndarray, counts: np.ndarray, k: int, start: np.ndarray | None = None) -> np.ndarray:
    """The maximum of the posterior: theta = [r_1..r_K, h, log nu] (r in natural units, mean 0:
    the likelihood does not move under a shift of every r, so the prior centres them)."""
    pairs = red * k + blue  # one row per (red team, blue team): the likelihood needs only the sums
    used, inverse = np.unique(pairs, return_inverse=True)
    summed = np.stack([np.bincount(inverse, counts[:, c], len(used)) for c in range(3)], axis=1)
    x0 = np.zeros(k + 2) if start is None else start
    res = minimize(
        _objective,
        x0,
        args=(used // k, used % k, summed, max(float(summed.sum()), 1.0)),
        jac=True,
        method="L-BFGS-B",
        options={"maxiter": 5000, "ftol": 1e-15, "gtol": 1e-10},
    )
    return res.x


def _resample(games: Games, rng: np.random.Generator) -> np.ndarray:
    """One bootstrap replicate's counts [C, 3]: seeds resampled within each team, then each
    cell's episodes from its own rates (a cell drawn w times plays w times its episodes)."""
    weight = np.concatenate([rng.multinomial(n, np.full(n, 1.0 / n)) for n in games.seeds])
    first = np.cumsum((0,) + games.seeds[:-1])  # where each team's seeds start in `weight`
    w = weight[first[games.red] + games.red_seed] * weight[first[games.blue] + games.blue_seed]
    n = games.counts.sum(axis=1)
    return rng.multinomial(n * w, games.counts / n[:, None])


@dataclass(frozen=True)
class Fit:
    teams: tuple[str, ...]
    theta: np.ndarray  # [K + 2] the point estimate
    replicates: np.ndarray  # [B, K + 2] the bootstrap's


def fit_with_intervals(games: Games, replicates: int = REPLICATES, seed: int = BOOTSTRAP_SEED) -> Fit:
    k = len(games.teams)
    theta = fit(games.red, games.blue, games.counts, k)
    rng = np.random.default_rng(seed)
    boot = [fit(games.red, games.blue, _resample(games, rng), k, start=theta) for _ in range(replicates)]
    return Fit(games.teams, theta, np.array(boot).reshape(replicates, k + 2))


def _elo(theta: np.ndarray, anchor: int) -> np.ndarray:
    """Ratings [..., K] in Elo points with the anchor team at 0."""
    r = theta[..., :-2]
    return ELO * (r - r[..., anchor : anchor + 1])


def _interval(samples: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    low, high = np.percentile(samples, [2.5, 97.5], axis=0)
    return low, high


def rating_tables(rows: pd.DataFrame, replicates: int = REPLICATES) -> tuple[pd.DataFrame, pd.DataFrame]:
    """ratings.csv and ratings_model.csv (module docstring) from crossplay_seeds.csv's rows."""
    out, model = [], []
    for (scale, obstacles), part in rows.groupby(["scale", "obstacles"], sort=True):
        games = games_of(part, int(scale))
        f = fit_with_intervals(games, replicates)
        anchor = games.teams.index(ANCHOR) if ANCHOR in games.teams else 0
        rating, boot = _elo(f.theta, anchor), _elo(f.replicates, anchor)
        low, high = _interval(boot)
        for t, team in enumerate(games.teams):
            mine = (games.red == t) | (games.blue == t)
            scored = games.counts[games.red == t, :2].sum() + games.counts[games.blue == t, 1:].sum() > 0
            on_red, on_blue = bool((games.red == t).any()), bool((games.blue == t).any())
            finite = [round(float(x), 1) if scored else np.nan for x in (rating[t], low[t], high[t])]
            out.append(
                [team, int(scale), bool(obstacles), *finite, int(games.counts[mine].sum())]
                + ["both" if on_red and on_blue else "red" if on_red else "blue"]
            )
        side_low, side_high = _interval(ELO * f.replicates[:, -2])
        draw_low, draw_high = _interval(np.exp(f.replicates[:, -1]))
        model.append(
            [int(scale), bool(obstacles), len(games.teams), int(games.counts.sum())]
            + [round(float(x), 1) for x in (ELO * f.theta[-2], side_low, side_high)]
            + [round(float(x), 3) for x in (np.exp(f.theta[-1]), draw_low, draw_high)]
        )
    table = pd.DataFrame(out, columns=COLUMNS)
    table = table.sort_values(["scale", "obstacles", "rating", "team"], ascending=[True, True, False, True])
    return table.reset_index(drop=True), pd.DataFrame(model, columns=MODEL_COLUMNS)


CHAMPION_SEEDS = "champion_seeds.csv"
"""The champion's own cross-play rows (pipeline.report.champion), rated beside the others'."""
ROW_KEYS = ["policy", "seed", "opponent", "scale", "obstacles"]


def rating_rows(results: Path) -> pd.DataFrame | None:
    """crossplay_seeds.csv and the champion's rows it lacks (None without the first)."""
    path = results / "tables" / SEEDS_TABLE
    if not path.is_file():
        return None
    rows = pd.read_csv(path)
    extra = results / "tables" / CHAMPION_SEEDS
    if extra.is_file():
        more = pd.read_csv(extra)
        known = rows[ROW_KEYS].astype(str).agg("|".join, axis=1)
        more = more[~more[ROW_KEYS].astype(str).agg("|".join, axis=1).isin(set(known))]
        rows = pd.concat([rows, more], ignore_index=True)
    return rows


def write_ratings(results: Path) -> list[Path]:
    """ratings.csv and ratings_model.csv from tables/crossplay_seeds.csv and the champion's
    rows (tables/champion_seeds.csv, where written); nothing without the first."""
    rows = rating_rows(results)
    if rows is None:
        return []
    table, model = rating_tables(rows)
    return [write_csv(results / TABLE, table), write_csv(results / MODEL_TABLE, model)]


# ---- names --------------------------------------------------------------------------------------

SHORT = {
    "hmaddpg": "h-MADDPG (paper)",
    "expert_macro": "expert macros",
    "random_macro": "random macros",
    "expert_macro_scripted": "expert macros, scripted LL",
    "random_macro_scripted": "random macros, scripted LL",
    "hmappo_selfplay": "champion (h-MAPPO)",
}


EXPLOITER_LABEL = re.compile(r"(?P<learner>.+)_exploit_(?P<target>[a-z]+)")
"""An exploiter's team label (stages.champion: <exploiter tag>_exploit_<target>)."""
EXPLOITED_NAMES = {"champion": "the champion", "hmaddpg": "the paper's h-MADDPG"}


def team_name(team: str, short: bool = False) -> str:
    """A team's name in the figures (`short`) and in Table R31."""
    robust = robust_label(team)
    if robust is not None:
        league, left_out = robust
        kind = "league" if league else "fixed mix"
        rest = f"without {left_out}" if left_out else "whole panel"
        return f"{kind}, {rest}" if short else f"h-MADDPG, {kind} ({rest})"
    if short:
        return SHORT.get(team, team)
    if _kind(team) == "scripted":
        return f"{team} (scripted)"
    exploiter = EXPLOITER_LABEL.fullmatch(team)
    if exploiter is not None:
        algo, _, variant = exploiter["learner"].partition("_")  # the tag: learner[_variant]
        learner = learner_name(algo, variant or "default")
        return f"{learner}, exploiter of {EXPLOITED_NAMES.get(exploiter['target'], exploiter['target'])}"
    return {**CROSSPLAY_NAMES, "hmaddpg": "h-MADDPG (paper)", "hmappo_selfplay": "champion: h-MAPPO, self-play"}.get(
        team, team
    )


def _kind(team: str) -> str:
    if team.startswith(("hmaddpg", "maddpg", "iddpg", "ippo", "mappo", "hmappo")):
        return "learned"
    return "macro reference" if "macro" in team else "scripted"


# ---- figures ------------------------------------------------------------------------------------

COLORS = {"learned": "#1f77b4", "macro reference": "#ff7f0e", "scripted": "0.35"}


def _ratings_panel(ax, part: pd.DataFrame, title: str) -> None:
    part = part[~part["team"].isin(UNTACTICAL)].dropna(subset=["rating"])
    part = part.sort_values(["rating", "team"], ascending=[True, False])
    y = np.arange(len(part))
    for kind, color in COLORS.items():
        mine = (part["team"].map(_kind) == kind).to_numpy()
        if mine.any():
            p = part[mine]
            err = np.stack([p["rating"] - p["ci95_low"], p["ci95_high"] - p["rating"]])
            ax.errorbar(p["rating"], y[mine], xerr=err, fmt="o", ms=3, color=color, capsize=2, lw=1, label=kind)
    ax.axvline(0.0, color="0.6", lw=0.8, ls="--")
    ax.set_yticks(y, [team_name(t, short=True) for t in part["team"]], fontsize=7)
    ax.set_ylim(-0.7, len(part) - 0.3)
    ax.tick_params(axis="x", labelsize=7)
    ax.grid(axis="x", color="0.9", lw=0.6)
    ax.set_title(title, fontsize=9)


def ratings_figure(table: pd.DataFrame) -> Figure:
    """One panel per scale (the first, with the most teams, down the left; the others stacked on
    the right), teams sorted by rating, a dot and its 95% bootstrap interval each; idle and
    random, a thousand points and more below the rest, are left out so the others can be read."""
    settings = sorted(set(zip(table["scale"].astype(int), table["obstacles"].astype(bool))))
    fig = Figure(figsize=(10.5, 10.0))
    FigureCanvasAgg(fig)
    right = max(len(settings) - 1, 1)
    grid = fig.add_gridspec(right, 2)
    axes = [fig.add_subplot(grid[:, 0])] + [fig.add_subplot(grid[i, 1]) for i in range(len(settings) - 1)]
    for ax, (scale, obstacles) in zip(axes, settings):
        part = table[(table["scale"] == scale) & (table["obstacles"] == obstacles)]
        _ratings_panel(ax, part, f"{scale}v{scale}" + (" with obstacles" if obstacles else ""))
    axes[-1].set_xlabel("rating (Elo points, heuristic = 0) [95% bootstrap interval]", fontsize=8)
    axes[0].set_xlabel("rating (Elo points, heuristic = 0) [95% bootstrap interval]", fontsize=8)
    axes[0].legend(fontsize=7, loc="lower right")
    fig.suptitle("Ratings over all of cross-play (Bradley-Terry with ties and a side term, seeds pooled)", fontsize=10)
    fig.tight_layout()
    return fig


def grouped_grid(rows: pd.DataFrame, scale: int) -> pd.DataFrame:
    """Red teams (down) x blue teams (across) of one scale without obstacles: the mean win rate
    over every seed of both (a learned stage's policies flying blue are one column)."""
    part = rows[(rows["scale"] == scale) & ~rows["obstacles"].astype(bool)].copy()
    part["blue"] = [blue_team(o, scale)[0] for o in part["opponent"]]
    grid = part.groupby(["policy", "blue"])["win_rate"].mean().unstack()
    scripted = scripted_panel(set(part["opponent"]))
    learned = _order(sorted(set(grid.columns) - set(scripted)), ROW_ORDER)
    grid = grid.reindex(index=_order(list(grid.index), ROW_ORDER), columns=scripted + learned)
    return grid.rename(index=lambda t: team_name(t, short=True), columns=lambda t: team_name(t, short=True))


def grouped_figure(rows: pd.DataFrame, scale: int) -> Figure:
    grid = grouped_grid(rows, scale)
    title = f"Cross-play at {scale}v{scale}\nred's win rate in %, mean over seeds"
    fig = grid_figure(grid, title, cell=(0.34, 0.3), text=lambda v: f"{100 * v:.0f}")
    scripted = len(scripted_panel(set(rows.loc[rows["scale"] == scale, "opponent"])))
    ax = fig.axes[0]
    ax.axvline(scripted - 0.5, color="black", lw=1.5)  # the scripted panel | the learned teams
    ax.set_xlabel("blue team (seeds pooled)")
    fig.tight_layout()
    return fig


def draw_figures(results: Path) -> list[Path]:
    """figures/ratings.png from tables/ratings.csv, and the grouped cross-play figures from
    tables/crossplay_seeds.csv (each where its table is)."""
    paths = []
    if (results / TABLE).is_file():
        paths.append(save_png(results / FIGURE, ratings_figure(pd.read_csv(results / TABLE))))
    seeds = results / "tables" / SEEDS_TABLE
    if seeds.is_file():
        rows = pd.read_csv(seeds)
        for scale in sorted(set(rows.loc[~rows["obstacles"].astype(bool), "scale"].astype(int))):
            paths.append(save_png(results / grouped_name(scale), grouped_figure(rows, scale)))
    return paths


# ---- the report's table -------------------------------------------------------------------------

TOP = 5
NAMED = ("pursuit", "heuristic", "hmaddpg", "hmappo_selfplay")
"""Shown at every scale beside the top teams: the scripted pursuit red team (the one to beat),
the anchor, the paper's h-MADDPG and the champion (where rated)."""


def _signed(x: float) -> str:
    return f"{round(x) + 0.0:+.0f}" if np.isfinite(x) else "-"  # + 0.0: no "-0"


def _with_interval(x: float, low: float, high: float, fmt=_signed) -> str:
    return f"{fmt(x)} [{fmt(low)}, {fmt(high)}]"


def _ratings(t: Tables) -> str:
    table = t.frame(TABLE)
    rows = []
    for (scale, obstacles), part in table.groupby(["scale", "obstacles"], sort=True):
        part = part.reset_index(drop=True)  # ratings.csv is sorted best first
        rated = part["rating"].dropna()
        for r in part[(part.index < TOP) | part["team"].isin(NAMED)].itertuples(index=False):
            rank = f"{int((rated > r.rating).sum()) + 1} of {len(rated)}" if np.isfinite(r.rating) else "-"
            rows.append(
                [f"{scale}v{scale}" + (" obstacles" if obstacles else ""), rank, team_name(r.team)]
                + [_with_interval(r.rating, r.ci95_low, r.ci95_high), f"{r.games:,}", r.sides]
            )
    header = "scale | rank | team | rating [95% CI] | games | plays"
    model = []
    for m in t.frame(MODEL_TABLE).itertuples(index=False):
        model.append(
            [f"{m.scale}v{m.scale}" + (" obstacles" if m.obstacles else ""), str(m.teams), f"{m.games:,}"]
            + [_with_interval(m.side, m.side_ci95_low, m.side_ci95_high)]
            + [_with_interval(m.draw, m.draw_ci95_low, m.draw_ci95_high, "{:.2f}".format)]
        )
    model_header = "scale | teams | games | side term h, Elo points [95% CI] | draw parameter nu [95% CI]"
    return markdown_table(header, rows) + "\n\n" + markdown_table(model_header, model)


RATING_BLOCKS: dict[str, Block] = {
    "ratings": Block(
        "Table R31",
        "Ratings over all of cross-play (Davidson's Bradley-Terry model with ties and a side term h, fitted by "
        "maximum likelihood (a weak prior keeps it finite) per scale over every red-blue pair, mirror matches "
        "included, seeds pooled per team): "
        f"the top {TOP} teams at each scale, the scripted pursuit red team, the heuristic (the anchor, at 0), "
        "the paper's h-MADDPG and the champion where it is rated, in Elo points (400 / ln 10 per unit; 400 points: ten wins for every loss, draws "
        f"aside), with 95% percentile intervals of a bootstrap over seeds and episodes ({REPLICATES} replicates); "
        "games: episodes the team played on either side; below, per scale, red's side term and the draw "
        "parameter (evenly matched teams draw nu / (2 + nu) of their games)",
        (TABLE, MODEL_TABLE),
        _ratings,
    ),
}
