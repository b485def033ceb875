"""interval_sweep: h-MADDPG with the macro interval n in {1, 3, 5, 7, 10} (Fig. 9), no obstacles.

Runs     n in {1, 3, 7, 10} x scales x seeds, budget sweep_env_steps; n = 5 is train_high's
         run (the same key: computed once).
Consumes the skills of the run's seed (pretrained with n = 5: the skills are the same
         whatever the high level's interval, as in the paper).
Writes   as train_high.
"""

from . import pretrain_skills, train_high
from ._common import SCALES, TRAIN, Profile, RunSpec, Stage, learner_config, publish_recordings, run_name

INTERVALS = (1, 3, 5, 7, 10)


def interval_run(profile: Profile, n: int, scale: int, seed: int) -> RunSpec:
    if n == 5:
        return train_high.hmaddpg_run(profile, scale, seed)
    config = learner_config(profile, "hmaddpg", scale, steps_budget="sweep_env_steps", hierarchy={"interval": n})
    return STAGE.run(
        run_name("hmaddpg", scale, seed, f"n{n}"),
        TRAIN,
        config,
        seed,
        inputs={"skills": pretrain_skills.skills_run(profile, seed)},
    )


def runs(profile: Profile) -> list[RunSpec]:
    return [interval_run(profile, n, scale, seed) for n in INTERVALS for scale in SCALES for seed in profile.seeds]


STAGE = Stage("interval_sweep", "1", runs, after=publish_recordings, doc=__doc__.splitlines()[0])
