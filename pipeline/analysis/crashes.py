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
`replay.merge_published`). The command's options are in `pipeline.cli.crashes`.
"""

from __future__ import annotations

import json
from collections.abc import Callable, Iterable
from pathlib import Path

import numpy as np
import pandas as pd

from pipeline.analysis.finals import finished_runs
from pipeline.analysis.replay import check_replay, load_final, published_key, published_run
from pipeline.env import SwarmConfig
from pipeline.env.rollout import play
from pipeline.hierarchy import REFERENCES, scripted_low_level
from pipeline.hierarchy.skills import load_skills
from pipeline.report.stats import t_interval
from pipeline.training.evaluate import macro_evaluation_batch
from pipeline.zoo.policy import catalog


def replay(run_dir: Path) -> dict:
    """The final greedy policy of the run in `run_dir` on its evaluation episodes."""
    run = load_final(run_dir)
    stats = run.play()
    return _row(
        run.cfg.algo,
        run.cfg.env.n_per_team,
        run.cfg.seed,
        run.final["env_steps"],
        run.cfg.eval_episodes,
        stats,
        run_dir.name,
    )


def replay_reference(run_dir: Path) -> list[dict]:
    """A macro reference run: its policy over the seed's skills and over the scripted low level."""
    spec = json.loads((run_dir / "spec.json").read_text())
    config, name = spec["config"], spec["config"]["policy"]
    env = SwarmConfig.from_dict(config["env"])
    episodes = int(config["eval_episodes"])
    skills = load_skills(run_dir.parent / spec["inputs"]["skills"] / "skills.pt")
    rows = []
    for low, recorded, label in (
        (skills, "metrics.parquet", name),
        (scripted_low_level, "scripted.parquet", f"{name} (scripted low level)"),
    ):
        sim = macro_evaluation_batch(
            env, episodes, interval=int(config["interval"]), fire_interrupt=bool(config["fire_interrupt"])
        )
        stats = play(sim, lambda v: REFERENCES[name](env, v.swarm, v.macro_mask), low_level=low)
        check_replay(run_dir, recorded, stats, pd.read_parquet(run_dir / recorded).iloc[0])
        rows.append(_row(label, env.n_per_team, spec["seed"], 0, episodes, stats, run_dir.name))
    return rows


def _row(algorithm: str, n: int, seed: int, env_steps: int, episodes: int, stats: dict, run_key: str) -> dict:
    return {
        "algorithm": algorithm,
        "scale": n,
        "seed": seed,
        "env_steps": env_steps,
        "episodes": episodes,
        "win_rate": stats["win_rate"],
        "red_lost": stats["losses"],
        "red_crashed": stats["red_crashed"],
        "blue_lost": stats["kills"],
        "blue_crashed": stats["blue_crashed"],
        "run_key": run_key,
    }


def crash_table(results: Path, keys, each: Callable[[list[Path]], Iterable[Path]] = iter) -> pd.DataFrame:
    """A row per finished run of `keys` it applies to; `each` hands out the runs (a progress
    bar's wrapper)."""
    rows = []
    for run_dir in each(finished_runs(results, keys)):
        spec = json.loads((run_dir / "spec.json").read_text())
        if not spec["config"]["env"]["obstacles"]:
            continue
        if spec["fn"].endswith(":evaluate_reference"):
            rows += replay_reference(run_dir)
        else:
            rows.append(replay(run_dir))
    return _table(rows)


def published_crash_table(profile: str, each: Callable[[list], Iterable] = iter) -> pd.DataFrame:
    """`crash_table` from the published policies of `profile` with obstacles (`pipeline.zoo.catalog`):
    what a clone without the cache can measure. Each replay is checked against the final win rate
    the policy's source records; the macro references are not published, so they have no rows."""
    rows = []
    for entry in each([e for e in catalog(profile) if e.obstacles]):
        run = published_run(entry)
        steps, episodes = run.final["env_steps"], run.cfg.eval_episodes
        rows.append(_row(entry.label, entry.scale, entry.seed, steps, episodes, run.play(), published_key(entry)))
    return _table(rows)


def _table(rows: list[dict]) -> pd.DataFrame:
    if not rows:
        return pd.DataFrame()
    return pd.DataFrame(rows).sort_values(["scale", "algorithm", "seed"], kind="stable", ignore_index=True)


def to_markdown(df: pd.DataFrame) -> str:
    def cell(values, rate: bool = False) -> str:
        # counts are bounded below only; a rate by [0, 1]
        mean, low, high, _ = t_interval(np.asarray(values, float), bounds=(0.0, 1.0 if rate else np.inf))
        return f"{mean:.2f} [{low:.2f}, {high:.2f}]"

    lines = [
        "# How red UAVs are lost with obstacles (`python -m pipeline crashes`)",
        "",
        "Final greedy policy of each run on its 100 evaluation episodes; per episode, mean over "
        "seeds [Student-t 95% CI].",
        "",
        "| scale | algorithm | seeds | win rate (last evaluation) | red lost | red crashed | share of red losses from crashes | blue lost | blue crashed |",
        "| --- | --- | --- | --- | --- | --- | --- | --- | --- |",
    ]
    for (scale, algo), part in df.groupby(["scale", "algorithm"], sort=True):
        share = part.red_crashed.sum() / max(part.red_lost.sum(), 1e-12)
        lines.append(
            f"| {scale}v{scale} | {algo} | {len(part)} | {cell(part.win_rate, rate=True)} | {cell(part.red_lost)} | "
            f"{cell(part.red_crashed)} | {share:.0%} | {cell(part.blue_lost)} | {cell(part.blue_crashed)} |"
        )
    return "\n".join(lines) + "\n"
