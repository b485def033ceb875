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
Writes   (after hook, from the runs of every scale and obstacle setting whose runs are all
         done: a reproduce cut by `--runs` reads the others from the cache; a setting with a
         run the cache lacks keeps its published rows, named in a note, so the stage publishes
         a setting at a time and never mixes two plans' rows in one; nothing is written when no
         setting is whole, and an uncut reproduce that cannot publish fails with the reason)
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
from pipeline.engine.memo import MEMO_DIR
from pipeline.engine.spec import NotPublished
from pipeline.env import ENEMY_POLICIES, SCALES, SwarmConfig
from pipeline.report.crossplay import build_crossplay

from ._common import REFERENCES, Profile, RunSpec, Stage, StageContext
from .runs import remember_crossplay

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


def _setting(spec: RunSpec) -> tuple[int, bool]:
    env = spec.config["env"]
    return int(env["n_per_team"]), bool(env["obstacles"])


def after(ctx: StageContext) -> str | None:
    """The tables from every setting (scale and obstacles) whose runs are all done; the
    published rows of the others stay (a note names them). Nothing is written when no
    setting is whole."""
    specs = runs(ctx.profile)
    chosen = {spec.key() for spec, _ in ctx.runs}  # done: the engine calls after() only then
    done = {s.key() for s in specs if s.key() in chosen or cache.status(s, ctx.results) == "done"}
    memo_dir = cache.cache_root(ctx.results) / MEMO_DIR
    for spec in specs:  # the pairs of runs played without the memo, for the runs re-keyed later
        if spec.key() in done:
            remember_crossplay(cache.run_dir(ctx.results, spec), memo_dir)
    settings: dict[tuple[int, bool], list[RunSpec]] = {}
    for spec in specs:
        settings.setdefault(_setting(spec), []).append(spec)
    missing = {setting: [s.name for s in group if s.key() not in done] for setting, group in settings.items()}
    whole = [setting for setting in settings if not missing[setting]]
    if not whole:
        lost = [name for names in missing.values() for name in names]
        raise NotPublished(
            f"tables not written: {_missing(lost, len(specs))}; run the whole stage (`--stages crossplay`) to publish them"
        )
    kept = [
        f"{_tag(*setting)} ({_missing(missing[setting], len(settings[setting]))})"
        for setting in settings
        if missing[setting]
    ]
    run_dirs = [cache.run_dir(ctx.results, s) for setting in whole for s in settings[setting]]
    tables(run_dirs, ctx.results, keep_published=bool(kept))
    return f"published {', '.join(_tag(*s) for s in whole)}; kept as published: {'; '.join(kept)}" if kept else None


def _missing(names: list[str], total: int) -> str:
    shown = ", ".join(names[:3]) + (f" and {len(names) - 3} more" if len(names) > 3 else "")
    return f"{len(names)} of {total} runs not done ({shown})"


def tables(run_dirs: list[Path], results: Path, keep_published: bool = False) -> None:
    """The cross-play tables and heatmaps from these runs' rows, in their order (with
    `keep_published`, the published rows of the settings these runs do not cover stay)."""
    rows = pd.concat([pd.read_parquet(d / "crossplay.parquet") for d in run_dirs], ignore_index=True)
    build_crossplay(rows, results, keep_published=keep_published)


STAGE = Stage("crossplay", "1", runs, after=after, doc=__doc__.splitlines()[0], plans_after=("policies",))
