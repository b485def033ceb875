"""`python -m pipeline masking`: how often h-MADDPG's high level wants a macro that is not available.

The paper masks the high level's logits to the available macros (section 4.4); the
no_action_mask ablation (Fig. 7) trains without it, and an unavailable choice then runs as
Cruise (`pipeline.hierarchy.runner`). This measures what the mask does. For every finished
h-MADDPG run of the profile's graph without obstacles at the default interval (train_high's
runs and the ablations; `--profile`, `--set` as for `reproduce`), it replays the final greedy
policy on the run's 100 evaluation episodes (checked against the run's last evaluation, see
`replay`) and, at every decision of a live red UAV in an unfinished episode, compares the
actor's unmasked argmax with the available macros. Writes

    results/tables/masking.csv   one row per run: stage, variant, scale, seed, win rate,
                                 decisions, and as shares of the decisions:
      wants_unavailable            the unmasked argmax is unavailable (with the mask: the
                                   decisions the mask changes)
      picks_unavailable            the macro the policy picks is unavailable, so Cruise runs
                                   instead (0 with the mask, = wants_unavailable without)
      wants_unavailable/<macro>    wants_unavailable split by the macro wanted
      available/<macro>            the macro is available
    results/tables/masking.md    per (scale, variant): means over seeds, Student-t 95% CI

With `--merge` the published rows of runs the cache does not hold are kept, as for `crashes`.
The command's options are in `pipeline.cli.masking`.
"""

from __future__ import annotations

import json
from collections.abc import Callable, Iterable
from pathlib import Path

import numpy as np
import pandas as pd
import torch

from pipeline.analysis.finals import finished_runs
from pipeline.analysis.replay import FinalRun, load_final, published_key, published_run
from pipeline.core.device import to_device, to_host
from pipeline.env.rollout import Decision
from pipeline.hierarchy import MACRO_NAMES, NUM_MACROS
from pipeline.report.stats import t_interval
from pipeline.report.table import labels_from_spec
from pipeline.zoo.policy import catalog

VARIANTS = ("default", "no_action_mask", "no_death_mask", "concat_obs")


def measure(run: FinalRun) -> dict[str, float]:
    """The shares of the module docstring for one hierarchical run (`load_final`)."""
    if not run.hierarchical:
        raise ValueError(f"{run.run_dir}: masking measures the macro choices of h-MADDPG, not {run.cfg.algo}")
    wants = np.zeros(NUM_MACROS, np.int64)  # unavailable argmax, by macro
    available = np.zeros(NUM_MACROS, np.int64)
    tally = {"decisions": 0, "picks_unavailable": 0}

    def count(decision: Decision) -> None:  # the decisions evaluate_macro counts
        mask = decision.view.macro_mask[decision.live] > 0  # [D, 5]
        want, pick = unmasked_argmax(run, decision.view)[decision.live], decision.choices[decision.live]
        unavailable = ~np.take_along_axis(mask, want[:, None], 1)[:, 0]
        wants[:] += np.bincount(want[unavailable], minlength=NUM_MACROS)
        available[:] += mask.sum(0)
        tally["decisions"] += int(decision.live.sum())
        tally["picks_unavailable"] += int((~np.take_along_axis(mask, pick[:, None], 1)[:, 0]).sum())

    stats = run.play(on_decision=count)
    d = max(tally["decisions"], 1)
    return {
        "win_rate": stats["win_rate"],
        "decisions": tally["decisions"],
        "wants_unavailable": wants.sum() / d,
        "picks_unavailable": tally["picks_unavailable"] / d,
        **{f"wants_unavailable/{name}": wants[k] / d for k, name in enumerate(MACRO_NAMES)},
        **{f"available/{name}": available[k] / d for k, name in enumerate(MACRO_NAMES)},
    }


def unmasked_argmax(run: FinalRun, view) -> np.ndarray:
    """[E, n] the macro the high level's actor rates highest, available or not."""
    with torch.no_grad():
        obs = to_device(torch.from_numpy(np.ascontiguousarray(view.obs, np.float32)), run.learner.device)
        raw = to_host(run.learner.actor(obs))
    return raw.argmax(-1)


def masking_table(results: Path, keys, each: Callable[[list[Path]], Iterable[Path]] = iter) -> pd.DataFrame:
    """A row per finished run of `keys` it applies to; `each` hands out the runs (a progress
    bar's wrapper)."""
    rows = []
    for run_dir in each(finished_runs(results, keys)):
        spec = json.loads((run_dir / "spec.json").read_text())
        labels = labels_from_spec(spec)
        if labels.algorithm != "hmaddpg" or labels.obstacles or labels.variant not in VARIANTS:
            continue
        rows.append(_row(labels.stage, labels.variant, labels.scale, labels.seed, load_final(run_dir), run_dir.name))
    return _table(rows)


def published_masking_table(profile: str, each: Callable[[list], Iterable] = iter) -> pd.DataFrame:
    """`masking_table` from the published h-MADDPG policies of `profile` without obstacles
    (`pipeline.zoo.catalog`): what a clone without the cache can measure. Each replay is
    checked against the final win rate the policy's source records."""
    rows = []
    for entry in each([e for e in catalog(profile) if e.algo == "hmaddpg" and not e.obstacles]):
        variant = entry.label.removeprefix("hmaddpg").removeprefix("_") or "default"
        if variant in VARIANTS:
            run = published_run(entry)
            rows.append(
                _row(entry.source.get("stage", ""), variant, entry.scale, entry.seed, run, published_key(entry))
            )
    return _table(rows)


def _row(stage: str, variant: str, scale: int, seed: int, run: FinalRun, run_key: str) -> dict:
    return {
        "stage": stage,
        "variant": variant,
        "scale": scale,
        "seed": seed,
        "env_steps": run.final["env_steps"],
        "episodes": run.cfg.eval_episodes,
        **measure(run),
        "run_key": run_key,
    }


def _table(rows: list[dict]) -> pd.DataFrame:
    if not rows:
        return pd.DataFrame()
    return pd.DataFrame(rows).sort_values(["scale", "variant", "seed"], kind="stable", ignore_index=True)


def to_markdown(df: pd.DataFrame) -> str:
    def cell(values) -> str:
        mean, low, high, _ = t_interval(np.asarray(values, float), bounds=(0.0, 1.0))
        return f"{mean:.1%} [{low:.1%}, {high:.1%}]"

    lines = [
        "# How often the high level wants an unavailable macro (`python -m pipeline masking`)",
        "",
        "Final greedy policy of each h-MADDPG run (no obstacles) on its 100 evaluation episodes; shares "
        "of the live red UAVs' macro decisions, mean over seeds [Student-t 95% CI]. Wants: the actor's "
        "unmasked argmax is unavailable. Picks: the macro chosen is unavailable and Cruise runs instead.",
        "",
        "| scale | variant | seeds | win rate (last evaluation) | wants unavailable | picks unavailable | "
        "of which Fire | of which Chase | of which Escape | of which Support | Fire available |",
        "| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |",
    ]
    for (scale, variant), part in df.groupby(["scale", "variant"], sort=True):
        total = max(part["wants_unavailable"].sum(), 1e-12)
        split = " | ".join(
            f"{part[f'wants_unavailable/{m}'].sum() / total:.0%}" for m in ("fire", "chase", "escape", "support")
        )
        lines.append(
            f"| {scale}v{scale} | {variant} | {len(part)} | {cell(part.win_rate)} | "
            f"{cell(part.wants_unavailable)} | {cell(part.picks_unavailable)} | {split} | "
            f"{cell(part['available/fire'])} |"
        )
    return "\n".join(lines) + "\n"
