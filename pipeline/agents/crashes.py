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
kept (the paper profile is published a part at a time: README, "Reproduce the paper"; see
`replay.publish_table`).
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np
import pandas as pd

from .evaluate import evaluate_macro
from .replay import add_replay_arguments, check_replay, load_final, publish_table


def replay(run_dir: Path) -> dict:
    """The final greedy policy of the run in `run_dir` on its evaluation episodes."""
    run = load_final(run_dir)
    n = run.cfg.env.n_per_team
    crashed, count = _crash_counter(n)
    stats = run.play(on_step=count)
    return _row(run.cfg.algo, n, run.cfg.seed, run.final["env_steps"], run.cfg.eval_episodes, stats, crashed, run_dir)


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
        check_replay(run_dir, recorded, stats, pd.read_parquet(run_dir / recorded).iloc[0])
        rows.append(_row(label, env.n_per_team, spec["seed"], 0, int(config["eval_episodes"]), stats, crashed, run_dir))
    return rows


def _crash_counter(n: int):
    """(totals [red, blue], on_step callback adding each step's crashes to them)."""
    crashed = np.zeros(2)

    def count(out) -> None:                                    # standing arenas crash nobody
        crashed[:] += out.transition.crashed[:, :n].sum(), out.transition.crashed[:, n:].sum()
    return crashed, count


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


def add_arguments(p: argparse.ArgumentParser) -> None:
    add_replay_arguments(p)


def run(args: argparse.Namespace) -> int:
    return publish_table(args, "crashes", crash_table, to_markdown, by=("scale", "algorithm", "seed"),
                         empty="no finished learner run with obstacles in this profile's graph")
