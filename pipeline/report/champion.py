"""The champion swarm (issue 34): how far self-play took h-MAPPO, and what its exploiters found.

Tables, written by the champion stage's after hook (`stages/champion.py`) from every done run
of the module; the published rows of the runs the cache does not hold stay, so a part published
alone (a scale, in a session whose cache holds only its own runs) keeps the others' rows:

    tables/exploit.csv         per target policy, scale and exploiter: seeds, net_mean,
                               ci95_low, ci95_high (net score, win rate minus loss rate, of the
                               exploiter flying red against the target's seeds flying blue as one
                               mix: each seed's mean of its last 3 evaluations, Student-t over
                               seeds), win_mean, loss_mean
    tables/champion_seeds.csv  the champion's cross-play rows (its seeds as red teams, the
                               rows of crossplay_seeds.csv those runs give)
    tables/champion.csv        per scale and opponent: the opponent's kind (scripted, published,
                               own: the champion's own seeds, exploiter), seeds, net_mean,
                               ci95_low, ci95_high, win_mean, loss_mean (mean over the
                               champion's seeds, Student-t)

A figure, drawn by `python -m pipeline figures` from those tables:

    figures/exploit.png        the exploiters' net scores against the champion and against the
                               paper's h-MADDPG, one panel per scale

and the report's Tables R32 (the champion's goals) and R33 (the exploiters), `CHAMPION_BLOCKS`.
The ratings (pipeline.report.ratings) read champion_seeds.csv beside crossplay_seeds.csv.
"""

from __future__ import annotations

import re
from pathlib import Path
from typing import Iterable

import numpy as np
import pandas as pd

from pipeline.env import ENEMY_POLICIES
from pipeline.report.blocks import Block, Tables, _vs, markdown_table
from pipeline.report.figures import _figure, _no_data
from pipeline.report.io import save_png, with_published, write_csv
from pipeline.report.stats import LAST_K, final_rates, t_interval

EXPLOIT_TABLE = "tables/exploit.csv"
CHAMPION_SEEDS = "tables/champion_seeds.csv"
CHAMPION_TABLE = "tables/champion.csv"
CROSSPLAY_SEEDS = "tables/crossplay_seeds.csv"
FIGURE = "figures/exploit.png"
NET = (-1.0, 1.0)
EXPLOIT_COLUMNS = [
    "policy",
    "scale",
    "exploiter",
    "seeds",
    "net_mean",
    "ci95_low",
    "ci95_high",
    "win_mean",
    "loss_mean",
]
CHAMPION_COLUMNS = ["scale", "opponent", "kind", "seeds", "net_mean", "ci95_low", "ci95_high", "win_mean", "loss_mean"]
CHAMPION_LABEL = "hmappo_selfplay"
"""The champion's team label (stages.champion: h-MAPPO, run names hmappo_<n>v<n>_selfplay_s<seed>)."""
OWN = re.compile(r"hmappo_\d+v\d+_selfplay_s\d+")
"""A champion seed's run name, flying blue."""
EXPLOIT_NAME = re.compile(r"(?P<exploiter>.+)_(?P<scale>\d+)v\d+_exploit_(?P<policy>.+)_s(?P<seed>\d+)")
GOALS = {"net": 0.10, "heuristic_win": 0.85, "exploitability": 0.20}
"""The issue's goals: net score against every panel member and published policy, win rate
against the heuristic, the best exploiter's net score at most."""


def kind_of(opponent: str) -> str:
    """scripted, own (the champion's seeds), exploiter or published."""
    if opponent in ENEMY_POLICIES:
        return "scripted"
    if OWN.fullmatch(opponent):
        return "own"
    return "exploiter" if "_exploit_" in opponent else "published"


def exploit_rows(runs: Iterable[tuple[str, Path]]) -> pd.DataFrame:
    """Each exploiter run's evaluations (name, run folder) as rows: policy, scale, exploiter,
    seed, env_steps, net, win_rate, loss_rate."""
    parts = []
    for name, run_dir in runs:
        m = EXPLOIT_NAME.fullmatch(name)
        if m is None:
            raise ValueError(f"{name}: not an exploiter run's name (<exploiter>_<n>v<n>_exploit_<target>_s<seed>)")
        table = pd.read_parquet(Path(run_dir) / "eval.parquet")
        rows = table[["env_steps", "win_rate", "loss_rate"]].copy()
        rows["net"] = rows.win_rate - rows.loss_rate
        for col, value in [("policy", m["policy"]), ("scale", int(m["scale"])), ("exploiter", m["exploiter"])]:
            rows[col] = value
        rows["seed"] = int(m["seed"])
        parts.append(rows)
    columns = ["policy", "scale", "exploiter", "seed", "env_steps", "net", "win_rate", "loss_rate"]
    return pd.concat(parts, ignore_index=True)[columns] if parts else pd.DataFrame(columns=columns)


def exploit_table(rows: pd.DataFrame) -> pd.DataFrame:
    keys = ["policy", "scale", "exploiter"]
    if rows.empty:
        return pd.DataFrame(columns=EXPLOIT_COLUMNS)
    net = final_rates(rows, keys, "net", bounds=NET)
    win = final_rates(rows, keys, "win_rate")[keys + ["mean"]].rename(columns={"mean": "win_mean"})
    loss = final_rates(rows, keys, "loss_rate")[keys + ["mean"]].rename(columns={"mean": "loss_mean"})
    out = net.merge(win, on=keys).merge(loss, on=keys)
    out = out.rename(columns={"mean": "net_mean", "ci_low": "ci95_low", "ci_high": "ci95_high"})
    return out[EXPLOIT_COLUMNS].sort_values(["scale", "policy", "exploiter"], kind="stable").reset_index(drop=True)


def champion_table(seeds: pd.DataFrame) -> pd.DataFrame:
    """champion.csv from the champion's cross-play rows."""
    rows = []
    for (scale, opponent), g in seeds.groupby(["scale", "opponent"], sort=True):
        net = (g.win_rate - g.loss_rate).to_numpy()
        mean, low, high, n = t_interval(net, bounds=NET)
        rows.append(
            {
                "scale": int(scale),
                "opponent": opponent,
                "kind": kind_of(str(opponent)),
                "seeds": n,
                "net_mean": mean,
                "ci95_low": low,
                "ci95_high": high,
                "win_mean": float(g.win_rate.mean()),
                "loss_mean": float(g.loss_rate.mean()),
            }
        )
    return pd.DataFrame(rows, columns=CHAMPION_COLUMNS)


EXPLOIT_KEYS = ["policy", "scale", "exploiter"]
SEED_KEYS = ["policy", "scale", "obstacles", "seed"]
"""A champion cross-play run's rows in champion_seeds.csv: the red team's label, scale and seed."""


def write_tables(exploiters: list[tuple[str, Path]], champions: list[Path], results: Path) -> list[Path]:
    """exploit.csv from (run name, folder) of the done exploiter runs; champion_seeds.csv and
    champion.csv from the folders of the champion's done cross-play runs. The published rows
    of what these runs do not cover stay (`with_published`): a scale published in one session
    keeps the scales of the others."""
    written = [results / EXPLOIT_TABLE]
    table = with_published(written[0], exploit_table(exploit_rows(exploiters)), EXPLOIT_KEYS)
    write_csv(written[0], table.sort_values(["scale", "policy", "exploiter"], kind="stable"))
    if champions:
        seeds = pd.concat([pd.read_parquet(d / "crossplay.parquet") for d in champions], ignore_index=True)
        seeds = with_published(results / CHAMPION_SEEDS, seeds, SEED_KEYS)
        seeds = seeds.sort_values(["scale", "obstacles", "seed"], kind="stable").reset_index(drop=True)
        written += [results / CHAMPION_SEEDS, results / CHAMPION_TABLE]
        write_csv(written[1], seeds)
        write_csv(written[2], champion_table(seeds))
    return written


# ---- the figure -------------------------------------------------------------------------------


def draw_figure(results: Path) -> list[Path]:
    """figures/exploit.png from exploit.csv (nothing before the stage wrote it): net score per
    exploiter, target beside target, one panel per scale."""
    if not (results / EXPLOIT_TABLE).is_file():
        return []
    table = pd.read_csv(results / EXPLOIT_TABLE)
    scales = sorted(table.scale.unique()) if not table.empty else []
    fig, axes = _figure(max(1, len(scales)))
    if not scales:
        _no_data(axes[0], "no exploiter run is done")
    targets = sorted(table.policy.unique()) if not table.empty else []
    for ax, scale in zip(axes, scales):
        part = table[table.scale == scale]
        exploiters = sorted(part.exploiter.unique())
        width = 0.8 / max(1, len(targets))
        for k, target in enumerate(targets):
            rows = part[part.policy == target].set_index("exploiter").reindex(exploiters)
            x = np.arange(len(exploiters)) + (k - (len(targets) - 1) / 2) * width
            err = np.vstack([rows.net_mean - rows.ci95_low, rows.ci95_high - rows.net_mean])
            ax.bar(x, rows.net_mean, width, yerr=err, capsize=3, label=f"vs {target}")
        ax.axhline(0.0, color="black", lw=0.8)
        ax.axhline(GOALS["exploitability"], color="grey", lw=0.8, ls="--")
        ax.set_xticks(np.arange(len(exploiters)), exploiters, rotation=20, fontsize=8)
        ax.set_ylim(-1.05, 1.05)
        ax.set_title(_vs(scale))
        ax.set_ylabel("exploiter's net score (win - loss)")
    if targets:
        axes[0].legend(fontsize=8, loc="lower left")
    return [save_png(results / FIGURE, fig)]


# ---- the report's blocks ----------------------------------------------------------------------


def _fmt(mean: float, low: float, high: float) -> str:
    return f"{mean:+.2f} [{low:+.2f}, {high:+.2f}]"


CONTROL = "hmaddpg"
"""The control target: the paper's h-MADDPG (stages.champion.CONTROL)."""
CONTROL_BAR = ("pursuit", "hold")
"""The scripted blue teams whose net score against the control target an exploiter must reach."""


def control_bar(crossplay_seeds: pd.DataFrame) -> pd.DataFrame:
    """scale, opponent, net: each `CONTROL_BAR` team's net score flying blue against the
    paper's h-MADDPG flying red (cross-play, mean over its seeds): what a scripted rule
    already gets against the control target, the bar its exploiters must reach."""
    rows = crossplay_seeds[
        (crossplay_seeds.policy == CONTROL)
        & ~crossplay_seeds.obstacles.astype(bool)
        & crossplay_seeds.opponent.isin(CONTROL_BAR)
    ]
    net = (rows.loss_rate - rows.win_rate).groupby([rows.scale, rows.opponent]).mean()
    return net.rename("net").reset_index()


def goals(
    champion: pd.DataFrame,
    exploit: pd.DataFrame,
    ratings: pd.DataFrame | None,
    bar: pd.DataFrame | None = None,
) -> pd.DataFrame:
    """Per scale: the champion's worst opponent among the panel and the published policies (its
    own seeds and the exploiters aside), its win rate against the heuristic, its exploitability
    (the best exploiter's net), whether the exploiters pass the control (the best one against
    the paper's h-MADDPG reaches the weaker of `control_bar`'s nets; None without a control)
    and its rating beside the scripted pursuit red team's."""
    rows = []
    for scale, part in champion.groupby("scale", sort=True):
        field = part[part.kind.isin(["scripted", "published"])]
        tactical = field[~field.opponent.isin(["random", "idle"])]
        worst = field.loc[field.net_mean.idxmin()] if not field.empty else None
        heur = part[part.opponent == "heuristic"]
        ex = exploit[(exploit.scale == scale) & (exploit.policy == "champion")]
        best = ex.loc[ex.net_mean.idxmax()] if not ex.empty else None
        row = {
            "scale": int(scale),
            "seeds": int(part.seeds.max()),
            "worst": None if worst is None else worst.opponent,
            "worst_net": np.nan if worst is None else worst.net_mean,
            "worst_low": np.nan if worst is None else worst.ci95_low,
            "worst_high": np.nan if worst is None else worst.ci95_high,
            "below_goal": int((tactical.net_mean < GOALS["net"]).sum()),
            "opponents": len(tactical),
            "heuristic_win": float(heur.win_mean.iloc[0]) if not heur.empty else np.nan,
            "exploiter": None if best is None else best.exploiter,
            "exploitability": np.nan if best is None else best.net_mean,
            "exploit_low": np.nan if best is None else best.ci95_low,
            "exploit_high": np.nan if best is None else best.ci95_high,
            "control": None,
            "control_net": np.nan,
            "control_bar": np.nan,
            "rating": np.nan,
            "pursuit_rating": np.nan,
        }
        control = exploit[(exploit.scale == scale) & (exploit.policy == CONTROL)]
        needed = bar[bar.scale == scale].net if bar is not None else pd.Series(dtype=float)
        if not control.empty and not needed.empty:
            best_net, bar_net = float(control.net_mean.max()), float(needed.min())
            row.update(control=best_net >= bar_net, control_net=best_net, control_bar=bar_net)
        if ratings is not None:
            r = ratings[(ratings.scale == scale) & ~ratings.obstacles.astype(bool)].set_index("team")
            row["rating"] = float(r.rating.get(CHAMPION_LABEL, np.nan))
            row["pursuit_rating"] = float(r.rating.get("pursuit", np.nan))
        rows.append(row)
    return pd.DataFrame(rows)


def _control_cell(r) -> str:
    if pd.isna(r.control):  # None, or NaN where it reads back from the frame
        return "no control done"
    verdict = "passed" if r.control else "failed"
    return f"{verdict}: {r.control_net:+.2f} against the bar {r.control_bar:+.2f}"


def _goals_block(t: Tables) -> str:
    champion, exploit = t.frame(CHAMPION_TABLE), t.frame(EXPLOIT_TABLE)
    ratings = t.frame("tables/ratings.csv")
    bar = control_bar(t.frame(CROSSPLAY_SEEDS))
    rows = []
    for r in goals(champion, exploit, ratings, bar).itertuples():
        exploit_cell = (
            "no exploiter done"
            if pd.isna(r.exploiter)  # None in a column of names reads back as NaN
            else (f"{_fmt(r.exploitability, r.exploit_low, r.exploit_high)} ({r.exploiter})")
        )
        rows.append(
            [
                _vs(r.scale),
                str(r.seeds),
                f"{r.worst}: {_fmt(r.worst_net, r.worst_low, r.worst_high)}",
                f"{r.below_goal} of {r.opponents}",
                f"{r.heuristic_win:.0%}",
                exploit_cell,
                _control_cell(r),
                f"{r.rating:+.0f} vs {r.pursuit_rating:+.0f}",
            ]
        )
    return markdown_table(
        "scale | champion seeds | worst opponent: net [95% CI] | opponents below net +0.10 | "
        "win rate vs heuristic | exploitability: best exploiter's net [95% CI] | "
        "exploiters' control: best net vs the paper's h-MADDPG, against the bar | rating vs pursuit's (Elo)",
        rows,
    )


def _exploit_block(t: Tables) -> str:
    bar = control_bar(t.frame(CROSSPLAY_SEEDS))
    exploit = t.frame(EXPLOIT_TABLE)
    rows = [
        [
            _vs(r.scale),
            r.policy,
            r.exploiter,
            str(r.seeds),
            _fmt(r.net_mean, r.ci95_low, r.ci95_high),
            f"{r.win_mean:.0%} / {r.loss_mean:.0%}",
        ]
        for r in exploit.itertuples()
    ]
    scales = set(exploit[exploit.policy == CONTROL].scale)
    rows += [
        [_vs(int(r.scale)), f"{CONTROL} (the bar)", f"{r.opponent}, scripted, flying blue", "-", f"{r.net:+.2f}", "-"]
        for r in bar[bar.scale.isin(scales)].itertuples()
    ]
    return markdown_table("scale | target | exploiter | seeds | exploiter's net score [95% CI] | win / loss", rows)


CHAMPION_BLOCKS = {
    "champion_goals": Block(
        "Table R32",
        "The champion (h-MAPPO self-play) against the issue's goals, per scale",
        (CHAMPION_TABLE, EXPLOIT_TABLE, "tables/ratings.csv", CROSSPLAY_SEEDS),
        _goals_block,
    ),
    "exploiters": Block(
        "Table R33",
        f"Exploiters trained against the champion and against the paper's h-MADDPG (final {LAST_K} evaluations)",
        (EXPLOIT_TABLE, CROSSPLAY_SEEDS),
        _exploit_block,
    ),
}
