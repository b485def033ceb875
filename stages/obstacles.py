"""obstacles: the three learners and the two references with two obstacle discs (Fig. 6).

Runs     {hmaddpg, maddpg, iddpg} x scales x seeds with SwarmConfig(obstacles=True);
         expert and random x scales x seeds with obstacles.
Consumes h-MADDPG and the references: the skills of the run's seed.
Writes   as train_high and baselines.
"""

from . import pretrain_skills
from ._common import REFERENCES, SCALES, TRAIN, Profile, RunSpec, Stage, learner_config, publish_recordings, run_name
from .baselines import baseline_run
from .train_high import reference_run


def hmaddpg_obstacles_run(profile: Profile, scale: int, seed: int) -> RunSpec:
    config = learner_config(profile, "hmaddpg", scale, obstacles=True)
    return STAGE.run(
        run_name("hmaddpg", scale, seed, "obstacles"),
        TRAIN,
        config,
        seed,
        inputs={"skills": pretrain_skills.skills_run(profile, seed)},
    )


def runs(profile: Profile) -> list[RunSpec]:
    seeds = profile.seeds
    return (
        [hmaddpg_obstacles_run(profile, scale, seed) for scale in SCALES for seed in seeds]
        + [
            baseline_run(STAGE, profile, algo, scale, seed, obstacles=True)
            for algo in ("maddpg", "iddpg")
            for scale in SCALES
            for seed in seeds
        ]
        + [
            reference_run(STAGE, profile, policy, scale, seed, obstacles=True)
            for policy in REFERENCES
            for scale in SCALES
            for seed in seeds
        ]
    )


STAGE = Stage("obstacles", "1", runs, after=publish_recordings, doc=__doc__.splitlines()[0])
