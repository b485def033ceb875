"""crossplay: every published policy and the references against the opponent panel, each at
its own scale (issue 22): how far the learned swarms generalise beyond the blue team they
trained against.

Runs     one per red team and scale: the published policies of this profile (pipeline.zoo,
         read from the policy stores, `<results>/policies/` first, when the stage is planned:
         the graph is a function of the published files, named by SHA-256, so it runs on a
         fresh clone without training, and in a command that runs the policies stage too it
         is planned once that stage has published them: `plans_after`);
         the expert and random macro references over each published h-MADDPG seed's skills
         and over the scripted low level; the scripted red teams heuristic and pursuit.
         Without obstacles, and with obstacles where obstacle policies are published.
Opponents every registered scripted team (the panel: docs/panel.md) and every published
         policy of the scale flying blue (mirrored, pipeline.env.mirror), one entry each.
Episodes `crossplay_episodes` fixed episodes of the scale's own stream (rng.crossplay_seed),
         of at most `crossplay_max_steps` steps (the scenario's own 200 but in smoke).
Writes   (after hook, from every run of the stage: a reproduce cut by `--runs` reads the
         others from the cache, and writes nothing rather than drop the rows of runs the cache
         lacks; an uncut one that cannot publish fails with the reason)
         results/tables/crossplay.csv (mean over seeds, Student-t 95% CI; Wilson over
         episodes for a red team without seeds), crossplay_seeds.csv (every run's
         rows), crossplay_worst.csv (each policy's worst opponent) and
         results/figures/crossplay_<scale>v<scale>[_obstacles].png (`pipeline figures` redraws
         them from the CSV).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import pandas as pd

from pipeline import zoo
from pipeline.engine import cache
from pipeline.engine.spec import NotPublished
from pipeline.env import ENEMY_POLICIES, SCALES, SwarmConfig
from pipeline.report.crossplay import build_crossplay

from ._common import REFERENCES, Profile, RunSpec, Stage, StageContext

CROSSPLAY = "stages.runs:crossplay"
RED_SCRIPTED = ("heuristic", "pursuit")


def _tag(scale: int, obstacles: bool) -> str:
    return f"{scale}v{scale}" + ("_obstacles" if obstacles else "")


def _reds(entries: list[zoo.Entry], scale: int, obstacles: bool) -> list[tuple[dict[str, Any], str, str, int]]:
    """(red entry, policy label, run name, seed) of every red team at one scale."""
    tag = _tag(scale, obstacles)
    reds: list[tuple[dict[str, Any], str, str, int]] = [
        ({"policy": e.sha256}, e.label, e.name, e.seed) for e in entries
    ]
    # the references fly the skills of the paper's h-MADDPG (the robust runs' own skills are theirs)
    skills = sorted({(e.seed, e.skills_sha256) for e in entries if e.skills_sha256 and e.label == "hmaddpg"})
    for macro in REFERENCES:
        reds += [
            ({"macro": macro, "skills": sha}, f"{macro}_macro", f"{macro}_macro_{tag}_s{s}", s) for s, sha in skills
        ]
        reds.append(({"macro": macro, "skills": None}, f"{macro}_macro_scripted", f"{macro}_macro_scripted_{tag}", 0))
    reds += [({"scripted": name}, name, f"{name}_{tag}", 0) for name in RED_SCRIPTED]
    return reds


def runs(profile: Profile) -> list[RunSpec]:
    entries = zoo.catalog(profile.name)
    panel = [{"label": name, "enemy": name} for name in sorted(ENEMY_POLICIES)]
    specs = []
    for scale in sorted(set(SCALES) | {e.scale for e in entries}):  # the paper's and any published
        for obstacles in (False, True):
            mine = [e for e in entries if e.scale == scale and e.obstacles == obstacles]
            if obstacles and not mine:
                continue
            env = SwarmConfig(n_per_team=scale, obstacles=obstacles).to_dict()
            opponents = panel + [{"label": e.name, "enemy": f"policy:{e.sha256}"} for e in mine]
            for red, label, name, seed in _reds(mine, scale, obstacles):
                base = {"red": red, "policy": label, "env": env, "opponents": opponents, "crossplay_episodes": 0}
                config = profile.apply(base, **{"env.max_steps": "crossplay_max_steps"})
                specs.append(STAGE.run(name, CROSSPLAY, config, seed))
    return specs


def after(ctx: StageContext) -> None:
    specs = runs(ctx.profile)
    chosen = {spec.key() for spec, _ in ctx.runs}  # done: the engine calls after() only then
    missing = [s.name for s in specs if s.key() not in chosen and cache.status(s, ctx.results) != "done"]
    if missing:
        shown = ", ".join(missing[:3]) + (f" and {len(missing) - 3} more" if len(missing) > 3 else "")
        raise NotPublished(
            f"tables not written: {len(missing)} of the stage's {len(specs)} runs are not done "
            f"({shown}); run the whole stage (`--stages crossplay`) to publish them"
        )
    tables([cache.run_dir(ctx.results, spec) for spec in specs], ctx.results)


def tables(run_dirs: list[Path], results: Path) -> None:
    """The cross-play tables and heatmaps from these runs' rows, in their order."""
    build_crossplay(pd.concat([pd.read_parquet(d / "crossplay.parquet") for d in run_dirs], ignore_index=True), results)


STAGE = Stage("crossplay", "1", runs, after=after, doc=__doc__.splitlines()[0], plans_after=("policies",))
