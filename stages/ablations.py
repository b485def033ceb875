"""ablations: h-MADDPG without action masking, without death masking, and with the
concatenated local observations as the critic's state (Fig. 7, Fig. 8), no obstacles.

Runs     3 variants x scales x seeds, budget sweep_env_steps; the full h-MADDPG they are
         compared with is train_high's run.
Consumes the skills of the run's seed.
Writes   as train_high.
"""

from . import pretrain_skills
from ._common import SCALES, TRAIN, Profile, RunSpec, Stage, learner_config, publish_recordings, run_name

# variant name (the report's) -> the one switch it changes
VARIANTS: dict[str, dict] = {
    "no_action_mask": {"learner": {"action_mask": False}},
    "no_death_mask": {"learner": {"death_mask": False}},
    "concat_obs": {"env": {"state_mode": "concat"}},
}


def ablation_run(profile: Profile, variant: str, scale: int, seed: int) -> RunSpec:
    config = learner_config(profile, "hmaddpg", scale, steps_budget="sweep_env_steps", **VARIANTS[variant])
    return STAGE.run(
        run_name("hmaddpg", scale, seed, variant),
        TRAIN,
        config,
        seed,
        inputs={"skills": pretrain_skills.skills_run(profile, seed)},
    )


def runs(profile: Profile) -> list[RunSpec]:
    return [
        ablation_run(profile, variant, scale, seed)
        for variant in VARIANTS
        for scale in SCALES
        for seed in profile.seeds
    ]


STAGE = Stage("ablations", "1", runs, after=publish_recordings, doc=__doc__.splitlines()[0])
