"""`python -m pipeline crashes`: how the trained learners' red UAVs are lost with obstacles.

The paper explains h-MADDPG's drop at 10v10 with obstacles by crowding: "some UAVs inevitably
collide with obstacles". This measures it. For every finished learner run of the profile's
graph with obstacles (`--profile`, `--set` as for `reproduce`), it loads the run's final
weights (`final.pt`), plays its greedy policy on the same 100 evaluation episodes the run was
evaluated on, and counts per episode the red and blue UAVs lost, and how many of them flew into
an obstacle. The replayed win rate must equal the run's last evaluation (same weights, same
episodes): a mismatch is an error, not a row. The macro references with obstacles (the expert
and random rules over the seed's skills, and over the scripted low level) are replayed the same
way against their recorded tables, which separates what the skills cost from what the learned
high level adds. Writes

    results/tables/crashes.csv   one row per run (a reference: per low level): algorithm,
                                 scale, seed, win rate, red and blue UAVs lost and crashed
                                 per episode
    results/tables/crashes.md    per (algorithm, scale): means over seeds, Student-t 95% CI

With `--merge` the rows of the published crashes.csv whose run the cache does not hold are
kept (the paper profile is published a part at a time: README, "Reproduce the paper").
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np
import pandas as pd

from . import HIERARCHICAL, make_learner
from . import checkpoint as ckpt
from .evaluate import evaluate, evaluate_macro
from .hmaddpg import high_view
from .hrun import low_level_of
from .train import TrainConfig


def replay(run_dir: Path) -> dict:
    """The final greedy policy of the run in `run_dir` on its evaluation episodes."""
    cfg = TrainConfig.from_dict(json.loads((run_dir / "config.json").read_text()))
    final = ckpt.load(run_dir / "final.pt")
    h = cfg.hierarchy
    options = {"smdp_discount": h.smdp_discount} if cfg.algo in HIERARCHICAL else {}
    learner = make_learner(cfg.algo, cfg.learner, cfg.env, cfg.seed, **options)
    learner.load_state_dict(final["learner"])
    n = cfg.env.n_per_team
    crashed, count = _crash_counter(n)
    if cfg.algo in HIERARCHICAL:
        stats = evaluate_macro(cfg.env, lambda v: learner.act(high_view(v), explore=False), low_level_of(h.skills, h.obstacle_guard),
                               cfg.eval_episodes, interval=h.interval, fire_interrupt=h.fire_interrupt, on_step=count)
    else:
        stats = evaluate(cfg.env, lambda v: learner.act(v, explore=False), cfg.eval_episodes, on_step=count)
    _check(run_dir, "final.pt", stats, final["table"][-1])
    return _row(cfg.algo, n, cfg.seed, final["env_steps"], cfg.eval_episodes, stats, crashed, run_dir)


def replay_reference(run_dir: Path) -> list[dict]:
    """A macro reference run: its policy over the seed's skills and over the scripted low level."""
    from pipeline.env import SwarmConfig
    from pipeline.macro import REFERENCES, scripted_low_level

    from .skills import load_skills

    spec = json.loads((run_dir / "spec.json").read_text())
    config, name = spec["config"], spec["config"]["policy"]
    env = SwarmConfig.from_dict(config["env"])
    skills = load_skills(run_dir.parent / spec["inputs"]["skills"] / "skills.pt")
    rows = []
    for low, recorded, label in ((skills, "metrics.parquet", name),
                                 (scripted_low_level, "scripted.parquet", f"{name} (scripted low level)")):
        crashed, count = _crash_counter(env.n_per_team)
        stats = evaluate_macro(env, lambda v: REFERENCES[name](env, v.swarm, v.macro_mask), low,
                               int(config["eval_episodes"]), interval=int(config["interval"]),
                               fire_interrupt=bool(config["fire_interrupt"]), on_step=count)
        _check(run_dir, recorded, stats, pd.read_parquet(run_dir / recorded).iloc[0])
        rows.append(_row(label, env.n_per_team, spec["seed"], 0, int(config["eval_episodes"]), stats, crashed, run_dir))
    return rows


def _crash_counter(n: int):
    """(totals [red, blue], on_step callback adding each step's crashes to them)."""
    crashed = np.zeros(2)

    def count(out) -> None:                                    # standing arenas crash nobody
        crashed[:] += out.transition.crashed[:, :n].sum(), out.transition.crashed[:, n:].sum()
    return crashed, count


def _check(run_dir: Path, recorded: str, stats: dict, want) -> None:
    if stats["win_rate"] != want["win_rate"] or stats["losses"] != want["losses"]:
        raise ValueError(f"{run_dir}: the replay gives win rate {stats['win_rate']} and {stats['losses']} red "
                         f"losses, {recorded}'s last evaluation {want['win_rate']} and {want['losses']}")


def _row(algorithm: str, n: int, seed: int, env_steps: int, episodes: int, stats: dict, crashed, run_dir: Path) -> dict:
    return {"algorithm": algorithm, "scale": n, "seed": seed, "env_steps": env_steps, "episodes": episodes,
            "win_rate": stats["win_rate"], "red_lost": stats["losses"], "red_crashed": float(crashed[0]) / episodes,
            "blue_lost": stats["kills"], "blue_crashed": float(crashed[1]) / episodes, "run_key": run_dir.name}


def crash_table(results: Path, keys) -> pd.DataFrame:
    from pipeline.report.finals import finished_runs

    rows = []
    for run_dir in finished_runs(results, keys):
        spec = json.loads((run_dir / "spec.json").read_text())
        if not spec["config"]["env"]["obstacles"]:
            continue
        if spec["fn"].endswith(":evaluate_reference"):
            rows += replay_reference(run_dir)
        else:
            rows.append(replay(run_dir))
    if not rows:
        return pd.DataFrame()
    return pd.DataFrame(rows).sort_values(["scale", "algorithm", "seed"], kind="stable", ignore_index=True)


def to_markdown(df: pd.DataFrame) -> str:
    from pipeline.report import stats

    def cell(values, rate: bool = False) -> str:
        # counts are bounded below only; a rate by [0, 1]
        mean, low, high, _ = stats.t_interval(np.asarray(values, float), bounds=(0.0, 1.0 if rate else np.inf))
        return f"{mean:.2f} [{low:.2f}, {high:.2f}]"

    lines = ["# How red UAVs are lost with obstacles (`python -m pipeline crashes`)", "",
             "Final greedy policy of each run on its 100 evaluation episodes; per episode, mean over "
             "seeds [Student-t 95% CI].", "",
             "| scale | algorithm | seeds | win rate (last evaluation) | red lost | red crashed | share of red losses from crashes | blue lost | blue crashed |",
             "| --- | --- | --- | --- | --- | --- | --- | --- | --- |"]
    for (scale, algo), part in df.groupby(["scale", "algorithm"], sort=True):
        share = part.red_crashed.sum() / max(part.red_lost.sum(), 1e-12)
        lines.append(f"| {scale}v{scale} | {algo} | {len(part)} | {cell(part.win_rate, rate=True)} | {cell(part.red_lost)} | "
                     f"{cell(part.red_crashed)} | {share:.0%} | {cell(part.blue_lost)} | {cell(part.blue_crashed)} |")
    return "\n".join(lines) + "\n"


def merge_published(published: Path, df: pd.DataFrame) -> pd.DataFrame:
    """`df` plus the rows of the published table whose run key `df` does not hold."""
    try:
        old = pd.read_csv(published)
    except (OSError, ValueError) as err:
        raise ValueError(f"--merge: cannot read {published}: {err}") from None
    if list(old.columns) != list(df.columns):
        raise ValueError(f"--merge: {published} has columns {list(old.columns)}, expected {list(df.columns)}")
    kept = old[~old["run_key"].isin(set(df["run_key"]))]
    merged = pd.concat([kept, df], ignore_index=True) if len(kept) else df
    return merged.sort_values(["scale", "algorithm", "seed"], kind="stable", ignore_index=True)


def add_arguments(p: argparse.ArgumentParser) -> None:
    from pipeline.report.finals import add_graph_arguments
    add_graph_arguments(p)
    p.add_argument("--merge", action="store_true",
                   help="keep the published rows of the runs the cache does not hold")


def run(args: argparse.Namespace) -> int:
    from pipeline.report.finals import graph_of
    from pipeline.report.io import write_bytes

    results, keys = graph_of(args)
    try:
        df = crash_table(results, keys)
    except (ValueError, ckpt.CheckpointError) as err:
        raise SystemExit(f"error: {err}") from None
    if df.empty:
        raise SystemExit("error: no finished learner run with obstacles in this profile's graph")
    tables = results / "tables"
    if args.merge and (tables / "crashes.csv").exists():
        try:
            df = merge_published(tables / "crashes.csv", df)
        except ValueError as err:
            raise SystemExit(f"error: {err}") from None
    write_bytes(tables / "crashes.csv", df.to_csv(index=False, float_format="%.4f").encode())
    write_bytes(tables / "crashes.md", to_markdown(df).encode())
    print(to_markdown(df), end="")
    return 0
