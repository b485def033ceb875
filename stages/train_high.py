"""train_high: h-MADDPG at 3v3, 5v5 and 10v10 without obstacles (Fig. 3, Table 1), with the
expert and random macro references on the same evaluation episodes.

Runs     h-MADDPG x scales x seeds (interval 5, every trick on: the paper's setting);
         expert and random x scales x seeds, each over its seed's skills.
Consumes the skills of the run's seed (pretrain_skills).
Writes   eval.parquet (learning curve), final.pt, eval_episode.rrd (macro labels), curves.rrd;
         references: metrics.parquet (one row), scripted.parquet, eval_episode.rrd.
"""

from . import pretrain_skills
from ._common import (
    REFERENCE,
    REFERENCES,
    SCALES,
    TRAIN,
    Profile,
    RunSpec,
    Stage,
    learner_config,
    publish_recordings,
    reference_config,
    run_name,
)


def hmaddpg_run(profile: Profile, scale: int, seed: int) -> RunSpec:
    """The default h-MADDPG run: interval_sweep's n = 5 point is this run."""
    config = learner_config(profile, "hmaddpg", scale)
    return STAGE.run(
        run_name("hmaddpg", scale, seed),
        TRAIN,
        config,
        seed,
        inputs={"skills": pretrain_skills.skills_run(profile, seed)},
    )


def reference_run(stage: Stage, profile: Profile, policy: str, scale: int, seed: int, obstacles: bool) -> RunSpec:
    config = reference_config(profile, policy, scale, obstacles)
    tags = ("obstacles",) if obstacles else ()
    return stage.run(
        run_name(policy, scale, seed, *tags),
        REFERENCE,
        config,
        seed,
        inputs={"skills": pretrain_skills.skills_run(profile, seed)},
    )


def runs(profile: Profile) -> list[RunSpec]:
    return [hmaddpg_run(profile, scale, seed) for scale in SCALES for seed in profile.seeds] + [
        reference_run(STAGE, profile, policy, scale, seed, obstacles=False)
        for policy in REFERENCES
        for scale in SCALES
        for seed in profile.seeds
    ]


STAGE = Stage("train_high", "1", runs, after=publish_recordings, doc=__doc__.splitlines()[0])
