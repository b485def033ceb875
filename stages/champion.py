"""champion: a swarm that no short rule and no trained exploiter beats (issue 34): self-play,
exploiters and the champion's cross-play, kept apart from the replication.

selfplay   per scale and seed (5 seeds, 3 at 20v20): h-MAPPO over the panel's skills (robust's
           skills_panel runs) against a league (`LEAGUE`, pipeline.training.league): the
           scripted panel mix, its latest self, the published policies of the scale and its
           own snapshots, one drawn per arena episode. The published members are one policy
           (the lowest seed) of every published team of the scale that trained against the
           heuristic or the whole panel (the leave-one-out ablations and this module's own
           teams left out) when the champion was trained, the teams named in `MEMBER_TEAMS`
           and their files read from the policy stores, as cross-play reads them. At Table 1's budget (the profile's env_steps). Greedy
           evaluations against the panel mix.
exploit    per scale, target and exploiter (3 seeds): a best response trained from scratch
           against the target's seeds flying blue as one mix (`mix:policy:...`), 1M env steps
           at the paper profile: h-MAPPO and h-MADDPG over the panel's skills, and MAPPO
           without the death penalty (the best flat learner of issue 36, Table R29). Targets:
           the champion (its export runs are the runs' declared inputs, so the graph does not
           depend on which files happen to be present) and, as the control, the paper's
           h-MADDPG (its published policies, by SHA-256). A run's final evaluation against
           its target is its net score (win rate minus loss rate); the champion's
           exploitability at a scale is the best exploiter's mean over its seeds.
champion   the champion's seeds as red teams of cross-play (the crossplay stage's runs, the
           same keys: the cache shares them) against every opponent of the scale, planned
           after `exploit_policies` (`plans_after`), so the exploiters fly blue too.
Writes     `selfplay_policies` and `exploit_policies` export every learner run into
           results/policies/selfplay/ and results/policies/exploit/; the champion's after hook
           writes results/tables/exploit.csv and results/tables/champion.csv (pipeline.report.
           champion) from every done run of the module (this command's and earlier ones').
           Published a part at a time: `python -m pipeline reproduce --stages-module
           stages.champion [--runs PATTERN]`.
"""

from __future__ import annotations

from pipeline import zoo
from pipeline.engine import cache
from pipeline.env import SCALES
from pipeline.report.champion import write_tables
from pipeline.training.config import LeagueConfig

from . import crossplay, policies, robust
from ._common import EXPLOIT, TRAIN, Profile, RunSpec, Stage, StageContext, learner_config, run_name

CHAMPION = "hmappo"
ALL_SCALES = (*SCALES, 20)
FEW = {20: 3}
"""Seeds per scale where fewer than the profile's (20v20 runs take the longest)."""
EXPLOIT_SEEDS = 3
EXPLOITERS: dict[str, tuple[str, dict]] = {
    "hmappo": ("hmappo", {}),
    "hmaddpg": ("hmaddpg", {}),
    "mappo_nodeath": ("mappo", {"reward_death": 0.0}),
}
"""Exploiter tag -> (learner, scenario changes)."""
MEMBER_STAGES = ("train_high", "robust", "scale_up", "modern")
"""The stages whose published teams fly in the champion's league."""
_MODERN_3V3 = ("hmappo", "hmappo_x10", "ippo", "ippo_nodeath", "mappo", "mappo_nodeath")
MEMBER_TEAMS: dict[int, tuple[tuple[str, str], ...]] = {
    3: (*(("modern", t) for t in _MODERN_3V3), ("robust", "hmaddpg_league_panel"), ("robust", "hmaddpg_panel"), ("train_high", "hmaddpg")),
    5: (("modern", "hmappo"), ("modern", "ippo_nodeath"), ("modern", "mappo_nodeath"), ("robust", "hmaddpg_league_panel"), ("train_high", "hmaddpg")),
    10: (("modern", "hmappo"), ("robust", "hmaddpg_league_panel"), ("train_high", "hmaddpg")),
    20: (("scale_up", "hmaddpg"), ("scale_up", "hmaddpg_league_panel")),
}  # fmt: skip
"""The (stage, label) of every published team that flies in the champion's league at each
scale: those of `MEMBER_STAGES` that trained against the heuristic or the whole panel when the
champion was trained, frozen, so that a team published later (the flat learners at 10v10) joins
no published champion's league: the stage's graph does not depend on which policy files
happen to be present, and its published keys stand."""
SHARES = {"scripted_share": 0.4, "latest_share": 0.2, "published_share": 0.2}
"""The league's shares per kind of member [ours]; the snapshots get the rest (0.2)."""
CONTROL = "hmaddpg"
"""The control target: the paper's h-MADDPG (train_high's published policies)."""


def seeds(profile: Profile, scale: int) -> list[int]:
    return profile.seeds[: FEW.get(scale, len(profile.seeds))]


def members(profile: Profile, scale: int) -> str:
    """The league's published members at `scale` (module docstring), joined as the config names them."""
    chosen: dict[tuple[str, str], zoo.Entry] = {}
    teams = set(MEMBER_TEAMS.get(scale, ()))
    for e in zoo.catalog(profile.name):
        stage = str(e.source.get("stage"))
        if e.scale != scale or e.obstacles or (stage, e.label) not in teams:
            continue
        if (stage, e.label) not in chosen or e.seed < chosen[(stage, e.label)].seed:
            chosen[(stage, e.label)] = e
    return "+".join(f"policy:{chosen[k].sha256}" for k in sorted(chosen))


def league(profile: Profile, scale: int, steps: int) -> LeagueConfig:
    """The champion's league at `scale` (without published members where none are published,
    their share going to the snapshots)."""
    published = members(profile, scale)
    return LeagueConfig(
        snapshot_every=max(1, steps // 10),
        scripted_share=SHARES["scripted_share"],
        latest_share=SHARES["latest_share"],
        published_share=SHARES["published_share"] if published else 0.0,
        published=published,
    )


def selfplay_run(profile: Profile, scale: int, seed: int) -> RunSpec:
    enemy = robust.mix(robust.PANEL)
    config = learner_config(profile, CHAMPION, scale, env={"enemy": enemy})
    config["league"] = league(profile, scale, config["steps"]).to_dict()
    skills = robust.skills_run(profile, seed, "panel", enemy)
    return SELFPLAY.run(run_name(CHAMPION, scale, seed, "selfplay"), TRAIN, config, seed, inputs={"skills": skills})


def selfplay_runs(profile: Profile) -> list[RunSpec]:
    return [selfplay_run(profile, n, s) for n in ALL_SCALES for s in seeds(profile, n)]


def exploit_run(profile: Profile, scale: int, seed: int, tag: str, target: str) -> RunSpec:
    """A best response of exploiter `tag` against `target` ("champion" or "hmaddpg")."""
    algo, env = EXPLOITERS[tag]
    train = learner_config(profile, algo, scale, env=env)
    inputs: dict[str, RunSpec] = {}
    if algo in ("hmappo", "hmaddpg"):
        inputs["skills"] = robust.skills_run(profile, seed, "panel", robust.mix(robust.PANEL))
    if target == "champion":
        exports = {
            f"blue_s{s}": policies.export_run(POLICIES, profile, selfplay_run(profile, scale, s))
            for s in seeds(profile, scale)
        }
        inputs.update(exports)
        blue = [f"input:{name}" for name in exports]
    else:
        blue = [f"policy:{e.sha256}" for e in control_targets(profile, scale)]
    name = run_name(tag, scale, seed, "exploit", target)
    return EXPLOIT_STAGE.run(name, EXPLOIT, {"train": train, "blue": blue}, seed, inputs=inputs)


def control_targets(profile: Profile, scale: int) -> list[zoo.Entry]:
    """The control's published policies at `scale` (train_high's h-MADDPG, by seed)."""
    found = [
        e
        for e in zoo.catalog(profile.name)
        if e.source.get("stage") == "train_high" and e.label == CONTROL and e.scale == scale and not e.obstacles
    ]
    return sorted(found, key=lambda e: e.seed)


def exploit_runs(profile: Profile) -> list[RunSpec]:
    few = profile.seeds[:EXPLOIT_SEEDS]
    out = [exploit_run(profile, n, s, tag, "champion") for n in ALL_SCALES for tag in EXPLOITERS for s in few]
    out += [
        exploit_run(profile, n, s, tag, CONTROL)
        for n in ALL_SCALES
        if control_targets(profile, n)
        for tag in EXPLOITERS
        for s in few
    ]
    return out


def champion_runs(profile: Profile) -> list[RunSpec]:
    """The cross-play runs of the published champion's seeds (crossplay's own specs)."""
    mine = {e.sha256 for e in zoo.catalog(profile.name) if e.source.get("stage") == SELFPLAY.name}
    chosen = [spec for spec in crossplay.runs(profile) if spec.config["red"].get("policy") in mine]
    return [CHAMPION_STAGE.run(s.name, s.fn, s.config, s.seed) for s in chosen]  # the same keys


def after(ctx: StageContext) -> None:
    """exploit.csv and champion.csv from every done run of the module (the exploit and the
    champion stages' hook)."""

    def done(specs: list[RunSpec]) -> list[RunSpec]:
        return [s for s in specs if cache.status(s, ctx.results) == "done"]

    exploiters = [(s.name, cache.run_dir(ctx.results, s)) for s in done(exploit_runs(ctx.profile))]
    champions = [cache.run_dir(ctx.results, s) for s in done(champion_runs(ctx.profile))]
    write_tables(exploiters, champions, ctx.results)


SELFPLAY = Stage("selfplay", "1", selfplay_runs, doc="selfplay: h-MAPPO against the panel, itself and the published")
POLICIES = policies.exports("selfplay_policies", (SELFPLAY,))
EXPLOIT_STAGE = Stage(
    "exploit", "1", exploit_runs, after=after, doc="exploit: best responses to the champion and the paper's h-MADDPG"
)
EXPLOIT_POLICIES = policies.exports("exploit_policies", (EXPLOIT_STAGE,))
CHAMPION_STAGE = Stage(
    "champion",
    "1",
    champion_runs,
    after=after,
    doc="champion: the champion's seeds in cross-play, and the exploit and champion tables",
    plans_after=("selfplay_policies", "exploit_policies"),
)
ALL = [*robust.ALL, SELFPLAY, POLICIES, EXPLOIT_STAGE, EXPLOIT_POLICIES, CHAMPION_STAGE]
