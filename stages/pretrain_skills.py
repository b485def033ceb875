"""pretrain_skills: the five low-level skills, once per seed (bottom-up, Algorithm 1 line 1).

Runs     one per seed: PretrainConfig defaults (3v3 with obstacles; the skills see the
         scale-free intrinsic observation, so every scale flies the same skills), budgets
         skill_env_steps, max_steps and (for the quality report) eval_episodes.
Consumes nothing.
Writes   skills.pt, pretrain.parquet (learning log), skill_quality.parquet, eval_episode.rrd
         (the expert macro policy flying the skills); recordings published under
         results/recordings/pretrain_skills/.
"""

from ._common import PRETRAIN, Profile, RunSpec, Stage, publish_recordings, skills_config


def skills_run(profile: Profile, seed: int) -> RunSpec:
    """The skills of `seed`: every h-MADDPG run and reference of that seed consumes this run."""
    return STAGE.run(f"skills_s{seed}", PRETRAIN, skills_config(profile), seed)


def runs(profile: Profile) -> list[RunSpec]:
    return [skills_run(profile, seed) for seed in profile.seeds]


STAGE = Stage("pretrain_skills", "1", runs, after=publish_recordings, doc=__doc__.splitlines()[0])
