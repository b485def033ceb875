"""modern: the PPO family beside the paper's learners (issue 36): IPPO, MAPPO and h-MAPPO
against the heuristic at 3v3, 5v5 and 10v10, kept apart from the replication.

Runs     per learner (ippo, mappo, hmappo), scale and seed (5 seeds): a run at Table 1's budget
         (the profile's env_steps, counted as Table 1 counts them: primitive arena-steps),
         against the heuristic without obstacles, with the paper's reward; h-MAPPO over the
         seed's skills (pretrain_skills), with h-MADDPG's interval, fire interrupt and eq. 7
         discount. The flat learners also with the death penalty off (`_nodeath`,
         env.reward_death=0: the baseline study's variant, results/studies/baseline_collapse.py).
         The same at the second budget (`LONG` times Table 1's, `_x10`), with h-MADDPG beside
         them there (new keys: train_high's runs are Table 1's).
Consumes the skills of pretrain_skills (h-MAPPO, and h-MADDPG at the second budget).
Writes   as train_high; `modern_policies` exports every learner run into
         results/policies/modern/, where the crossplay stage finds them; the figures command
         writes results/tables/modern.csv and its curves from results/runs (issue 36).
         Published a part at a time, so not in the registry of `make reproduce`: `python -m
         pipeline reproduce --stages-module stages.modern [--runs PATTERN]`.
"""

from __future__ import annotations

from pipeline.engine import cache
from pipeline.env import SCALES
from pipeline.report.modern import write_tables

from . import policies, pretrain_skills
from ._common import TRAIN, Profile, RunSpec, Stage, StageContext, learner_config, publish_recordings, run_name

LEARNERS = ("ippo", "mappo", "hmappo")
FLAT = ("ippo", "mappo")
VARIANTS: dict[str, dict] = {"": {}, "nodeath": {"reward_death": 0.0}}
"""Tag -> scenario changes; "" is the paper's reward. The flat learners run both."""


LONG = 10
"""The second budget, in units of Table 1's (the paper profile: 10M env steps), evaluated
every LONG evaluation intervals (40 evaluations a run, as at 1M). The longest at which one
10v10 run takes at most about two hours on one core: the bench's rows (`make bench`, part
modern) project h-MADDPG, the slowest learner at 10v10, at about 18M without evaluations; the
published h-MADDPG 10v10 runs took 608-828 s per 1M env steps with theirs (logs/paper/)."""


def modern_run(profile: Profile, algo: str, scale: int, seed: int, variant: str = "", long: bool = False) -> RunSpec:
    """One run against the heuristic at Table 1's budget, or with `long` the second budget
    (the hierarchical learners over the seed's skills)."""
    config = learner_config(profile, algo, scale, env=VARIANTS[variant])
    tags: tuple[str, ...] = (variant,) if variant else ()
    if long:
        config = {**config, "steps": LONG * config["steps"], "eval_every": LONG * config["eval_every"]}
        tags += (f"x{LONG}",)
    inputs = {"skills": pretrain_skills.skills_run(profile, seed)} if algo in ("hmappo", "hmaddpg") else {}
    return STAGE.run(run_name(algo, scale, seed, *tags), TRAIN, config, seed, inputs=inputs)


def runs(profile: Profile) -> list[RunSpec]:
    seeds = profile.seeds
    paper = [modern_run(profile, a, n, s) for n in SCALES for a in LEARNERS for s in seeds]
    variants = [modern_run(profile, a, n, s, v) for v in VARIANTS if v for n in SCALES for a in FLAT for s in seeds]
    long = [modern_run(profile, a, n, s, long=True) for n in SCALES for a in (*LEARNERS, "hmaddpg") for s in seeds]
    long += [
        modern_run(profile, a, n, s, v, long=True) for v in VARIANTS if v for n in SCALES for a in FLAT for s in seeds
    ]
    return paper + variants + long


def after(ctx: StageContext) -> None:
    """The recordings, and modern.csv with its curves from every run of the stage that is done
    (this command's and earlier ones', so a part published alone keeps the others' rows)."""
    publish_recordings(ctx)
    done = [spec for spec in runs(ctx.profile) if cache.status(spec, ctx.results) == "done"]
    write_tables([(spec.config, spec.seed, cache.run_dir(ctx.results, spec)) for spec in done], ctx.results)


STAGE = Stage("modern", "1", runs, after=after, doc=__doc__.splitlines()[0])
POLICIES = policies.exports("modern_policies", (STAGE,))
ALL = [STAGE, POLICIES]
