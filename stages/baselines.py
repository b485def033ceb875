"""baselines: i-DDPG and MADDPG on primitive actions at 3v3, 5v5 and 10v10 without obstacles
(Fig. 3, Table 1).

Runs     {maddpg, iddpg} x scales x seeds, the paper's hyperparameters and tricks.
Consumes nothing.
Writes   eval.parquet, final.pt, eval_episode.rrd, curves.rrd.
"""

from ._common import SCALES, TRAIN, Profile, RunSpec, Stage, learner_config, publish_recordings, run_name


def baseline_run(stage: Stage, profile: Profile, algo: str, scale: int, seed: int, obstacles: bool) -> RunSpec:
    config = learner_config(profile, algo, scale, obstacles=obstacles)
    tags = ("obstacles",) if obstacles else ()
    return stage.run(run_name(algo, scale, seed, *tags), TRAIN, config, seed)


def runs(profile: Profile) -> list[RunSpec]:
    return [
        baseline_run(STAGE, profile, algo, scale, seed, obstacles=False)
        for algo in ("maddpg", "iddpg")
        for scale in SCALES
        for seed in profile.seeds
    ]


STAGE = Stage("baselines", "1", runs, after=publish_recordings, doc=__doc__.splitlines()[0])
