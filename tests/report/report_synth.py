"""A synthetic results/ for the report tests: every figure's data, made up but plausible.

`synthetic_runs()` has 3 algorithms x 3 scales x 2 obstacle settings x 5 seeds x 10 evaluation
points of variant default, plus h-MADDPG's ablation and interval variants without obstacles;
`synthetic_references()` the expert and random policies per (scale, obstacles, seed).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd

from pipeline.report.table import REFERENCES_FILE, RUNS_FILE, validate, validate_references

SCALES = (3, 5, 10)
FINAL = {"hmaddpg": 0.85, "maddpg": 0.6, "iddpg": 0.7}
VARIANTS = {
    "no_action_mask": 0.7,
    "no_death_mask": 0.75,
    "concat_obs": 0.5,
    "interval_1": 0.55,
    "interval_3": 0.75,
    "interval_7": 0.8,
    "interval_10": 0.65,
}
STAGES = {
    "default": "train_high",
    "no_action_mask": "ablations",
    "no_death_mask": "ablations",
    "concat_obs": "ablations",
}


def _rates(rng, target: float, evals: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    k = np.arange(evals)
    win = np.clip(target * (1 - np.exp(-k / 3)) + rng.normal(0, 0.05, evals), 0, 1).round(2)
    draw = ((1 - win) * 0.3).round(2)
    return win, draw, 1 - win - draw


def _rows(rng, algorithm, scale, obstacles, variant, seed, target, evals, step):
    win, draw, loss = _rates(rng, target, evals)
    stage = (
        "obstacles" if obstacles else "baselines" if algorithm != "hmaddpg" else STAGES.get(variant, "interval_sweep")
    )
    return pd.DataFrame(
        {
            "stage": stage,
            "algorithm": algorithm,
            "scale": scale,
            "obstacles": obstacles,
            "variant": variant,
            "seed": seed,
            "env_steps": np.arange(evals, dtype=np.int64) * step,
            "win_rate": win,
            "draw_rate": draw,
            "loss_rate": loss,
            "mean_return": 3 * win - 1,
            "kills": scale * win,
            "losses": scale * (1 - win),
            "run_key": f"{algorithm}-{scale}-{int(obstacles)}-{variant}-{seed}",
        }
    )


def synthetic_runs(
    seeds: int = 5,
    evals: int = 10,
    step: int = 10_000,
    scales=SCALES,
    obstacles=(False, True),
    variants: bool = True,
    seed: int = 0,
) -> pd.DataFrame:
    rng = np.random.default_rng(seed)
    parts = []
    for obst in obstacles:
        for scale in scales:
            for algo, target in FINAL.items():
                for s in range(seeds):
                    parts.append(_rows(rng, algo, scale, obst, "default", s, target - 0.1 * obst, evals, step))
    if variants and False in obstacles:
        for variant, target in VARIANTS.items():
            for scale in scales:
                for s in range(seeds):
                    parts.append(_rows(rng, "hmaddpg", scale, False, variant, s, target, evals, step))
    return validate(pd.concat(parts, ignore_index=True))


def synthetic_references(seeds: int = 5, scales=SCALES, obstacles=(False, True), seed: int = 1) -> pd.DataFrame:
    rng = np.random.default_rng(seed)
    rows = []
    for obst in obstacles:
        for scale in scales:
            for algo, level in (("expert", 0.8), ("random", 0.1)):
                for s in range(seeds):
                    win = float(np.clip(level + rng.normal(0, 0.03), 0, 1).round(2))
                    draw = round((1 - win) * 0.5, 2)
                    rows.append(
                        {
                            "stage": "references",
                            "algorithm": algo,
                            "scale": scale,
                            "obstacles": obst,
                            "seed": s,
                            "win_rate": win,
                            "draw_rate": draw,
                            "loss_rate": 1 - win - draw,
                            "mean_return": 0.0,
                            "kills": 1.0,
                            "losses": 1.0,
                            "run_key": f"{algo}-{scale}-{int(obst)}-{s}",
                        }
                    )
    return validate_references(pd.DataFrame(rows))


def write_results(root: Path, runs: pd.DataFrame, refs: pd.DataFrame | None = None) -> Path:
    root.mkdir(parents=True, exist_ok=True)
    runs.to_parquet(root / RUNS_FILE, index=False)
    if refs is not None:
        refs.to_parquet(root / REFERENCES_FILE, index=False)
    return root
