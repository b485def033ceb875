"""figures: the tidy tables of every learner and reference run, then Fig. 3-9 and Table 1.

Runs     one `collect` run consuming every run of train_high, baselines, obstacles,
         ablations and interval_sweep (and the skills runs, for their quality table): it
         writes runs.parquet, references.parquet and skill_quality.parquet.
Consumes everything above.
Writes   (after hook, every reproduce) results/runs.parquet, results/references.parquet,
         results/tables/skill_quality.csv, results/figures/fig3..fig9.png + .csv,
         results/tables/table1.{csv,md}, aggregate.{csv,md} (what `python -m pipeline
         figures` regenerates from results/ alone) and results/recordings/figures/
         fig4_episode.rrd, a copy of the episode Fig. 4 shows.
"""

from __future__ import annotations

import matplotlib
import pandas as pd

from pipeline.core.io import copy_atomic
from pipeline.report.figures import build_figures
from pipeline.report.io import write_text
from pipeline.report.recording import find_fig4_recording
from pipeline.report.table import load_references, load_runs
from pipeline.report.table1 import build_tables

from . import ablations, baselines, interval_sweep, obstacles, pretrain_skills, train_high
from ._common import COLLECT, Profile, RunSpec, Stage, StageContext

UPSTREAM = (pretrain_skills, train_high, baselines, obstacles, ablations, interval_sweep)
TABLES = ("runs.parquet", "references.parquet")


def runs(profile: Profile) -> list[RunSpec]:
    inputs: dict[str, RunSpec] = {}
    for module in UPSTREAM:
        for spec in module.STAGE.runs(profile):
            inputs.setdefault(f"{spec.stage}.{spec.name}", spec)
    return [STAGE.run("collect", COLLECT, profile.apply({"tables": list(TABLES)}), 0, inputs=inputs)]


def after(ctx: StageContext) -> None:

    matplotlib.use("Agg")

    ((spec, rdir),) = ctx.runs
    for name in TABLES:
        copy_atomic(rdir / name, ctx.results / name)
    quality = rdir / "skill_quality.parquet"
    if quality.exists():
        write_text(
            ctx.results / "tables" / "skill_quality.csv",
            pd.read_parquet(quality).to_csv(index=False, float_format="%.6g"),
        )
    runs_table, refs = load_runs(ctx.results), load_references(ctx.results)
    built = build_figures(runs_table, refs, ctx.results / "figures", results=ctx.results)
    build_tables(runs_table, refs, ctx.results / "tables")
    for warning in built.warnings:
        print(f"figures: warning: {warning}")
    episode = find_fig4_recording(ctx.results, runs_table)
    if episode is not None:  # the figures stage's own recording: Fig. 4's episode
        copy_atomic(episode, ctx.results / "recordings" / "figures" / "fig4_episode.rrd")


STAGE = Stage("figures", "1", runs, after=after, doc=__doc__.splitlines()[0])
