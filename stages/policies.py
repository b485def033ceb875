"""policies: every learner run of train_high, baselines and obstacles exported as a published
policy (pipeline.zoo): its final greedy actor, its config and, for h-MADDPG, its skills.

Runs     one export per learner run (a separate run that consumes it, so the learner runs and
         their keys are as published).
Consumes the learner run.
Writes   (after hook) <results>/policies/<stage>/<run>/policy.pt and, once per skills file,
         <results>/policies/skills/<sha256>.pt, loadable with torch.load(weights_only=True);
         <results>/tables/policies.csv, the index of every policy under <results>/policies.
"""

from __future__ import annotations

import pandas as pd

from pipeline.core.io import copy_atomic
from pipeline.report.io import write_csv
from pipeline.zoo.policy import POLICY_FILE, SKILLS_DIR, catalog_of

from . import baselines, obstacles, train_high
from ._common import LEARNER_RUNS, Profile, RunSpec, Stage, StageContext

EXPORT = "stages.runs:export_policy"
SOURCES = (train_high, baselines, obstacles)


def export_run(stage: Stage, profile: Profile, learner: RunSpec) -> RunSpec:
    """The export of one learner run, named `<its stage>.<its name>`."""
    config = {"profile": profile.name, "stage": learner.stage, "run": learner.name}
    return stage.run(f"{learner.stage}.{learner.name}", EXPORT, config, learner.seed, inputs={"run": learner})


def exports(name: str, sources: tuple[Stage, ...]) -> Stage:
    """A stage exporting every learner run of `sources` (this one, and the extensions' own,
    `stages.robust`), publishing as this one does."""

    def runs(profile: Profile) -> list[RunSpec]:
        learners = [spec for stage in sources for spec in stage.runs(profile) if spec.fn in LEARNER_RUNS]
        return [export_run(stage, profile, spec) for spec in learners]

    stage = Stage(name, "1", runs, after=publish, doc=__doc__.splitlines()[0])
    return stage


def publish(ctx: StageContext) -> None:
    """Copy each export into <results>/policies/ (a copy: the cache stays the owner)."""
    out = ctx.results / "policies"
    for spec, rdir in ctx.runs:
        copy_atomic(rdir / POLICY_FILE, out / spec.config["stage"] / spec.config["run"] / POLICY_FILE)
        for skills in sorted((rdir / SKILLS_DIR).glob("*.pt")):
            if not (out / SKILLS_DIR / skills.name).exists():
                copy_atomic(skills, out / SKILLS_DIR / skills.name)
    write_csv(ctx.results / "tables" / "policies.csv", index(out))


def index(store) -> pd.DataFrame:
    """One row per policy file of a store: where it came from and its run's final evaluation."""
    rows = [
        {
            "stage": e.source.get("stage"),
            "run": e.source.get("run"),
            "run_key": e.source.get("run_key"),
            "profile": e.source.get("profile"),
            "sha256": e.sha256,
            "skills_sha256": e.skills_sha256 or "",
            "env_steps": e.source.get("env_steps"),
            **{f"final_{k}": v for k, v in e.source.get("final", {}).items()},
            "cpu": e.source.get("cpu"),
            "path": e.path.relative_to(store).as_posix(),
        }
        for e in catalog_of(store)
    ]
    return pd.DataFrame(rows)


STAGE = exports("policies", tuple(module.STAGE for module in SOURCES))
