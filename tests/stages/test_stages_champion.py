"""The champion module's declarations (stages/champion.py, issue 34): self-play with a share per
kind of member, exploiters consuming the champion's export runs, and the champion's cross-play
runs, which are the crossplay stage's own (no training: the graph only)."""

from __future__ import annotations

import pytest

from pipeline import zoo
from pipeline.engine import build_plan, get_profile, load_stages
from pipeline.training.config import LeagueConfig
from stages import champion, crossplay


@pytest.fixture(scope="module")
def plan():
    return build_plan(load_stages("stages.champion"), get_profile("paper"))


def test_selfplay_runs_fly_a_league_with_every_kind_of_member(plan):
    mine = {s.name: s for s in plan.runs.values() if s.stage == "selfplay"}
    assert len(mine) == 5 * 3 + 3  # 5 seeds at 3v3, 5v5, 10v10; 3 at 20v20
    run = mine["hmappo_3v3_selfplay_s1"]
    league = LeagueConfig.from_dict(run.config["league"])
    assert (league.scripted_share, league.latest_share, league.published_share) == (0.4, 0.2, 0.2)
    assert run.config["algo"] == "hmappo" and run.config["env"]["enemy"].startswith("mix:heuristic+pursuit")
    assert run.inputs["skills"].label == "robust/skills_panel_s1"
    members = league.members()
    entries = {e.sha256: e for e in zoo.catalog("paper")}
    chosen = [entries[m.removeprefix("policy:")] for m in members]
    assert {e.source["stage"] for e in chosen} <= set(champion.MEMBER_STAGES)
    assert all(e.scale == 3 and not e.obstacles and "_loo_" not in f"_{e.label}_" for e in chosen)
    labels = [(e.source["stage"], e.label) for e in chosen]
    assert len(labels) == len(set(labels)) and ("train_high", "hmaddpg") in labels  # one per team
    for e in chosen:  # the team's lowest seed
        team = [f.seed for f in entries.values() if f.source["stage"] == e.source["stage"] and f.label == e.label]
        assert e.seed == min(team)


def test_a_team_published_after_the_champion_joins_no_league():
    """The flat learners at 10v10 were published after the champion: its league (and so the
    keys of its published policies and exploiters) stays the one it trained with."""
    later = [e for e in zoo.catalog("paper") if e.scale == 10 and e.label in ("ippo_nodeath", "mappo_nodeath")]
    assert len(later) == 10
    members = champion.members(get_profile("paper"), 10)
    assert not any(e.sha256 in members for e in later) and len(members.split("+")) == 3


def test_exploiters_consume_the_champions_export_runs_and_the_control_its_published_files(plan):
    mine = {s.name: s for s in plan.runs.values() if s.stage == "exploit"}
    against = mine["hmaddpg_5v5_exploit_champion_s2"]
    exports = {k: v for k, v in against.inputs.items() if k.startswith("blue_")}
    assert sorted(exports) == [f"blue_s{s}" for s in range(5)]
    assert all(v.stage == "selfplay_policies" and v.inputs["run"].stage == "selfplay" for v in exports.values())
    assert against.config["blue"] == [f"input:{k}" for k in sorted(exports)]
    assert against.config["train"]["algo"] == "hmaddpg" and against.inputs["skills"].label == "robust/skills_panel_s2"
    flat = mine["mappo_nodeath_3v3_exploit_champion_s0"]
    assert flat.config["train"]["env"]["reward_death"] == 0.0 and "skills" not in flat.inputs
    control = mine["hmappo_3v3_exploit_hmaddpg_s0"]
    published = {e.sha256 for e in zoo.catalog("paper") if e.source["stage"] == "train_high" and e.scale == 3}
    assert {b.removeprefix("policy:") for b in control.config["blue"]} == published and len(published) == 5
    assert len([n for n in mine if n.endswith("_s0")]) == 3 * 2 * 4 - 3  # no 20v20 control: none published


def test_the_champions_cross_play_runs_are_the_crossplay_stages_own(plan):
    runs = champion.champion_runs(get_profile("paper"))
    theirs = {s.key() for s in crossplay.runs(get_profile("paper"))}
    assert all(s.key() in theirs and s.stage == "champion" for s in runs)
    shas = {e.sha256 for e in zoo.catalog("paper") if e.source.get("stage") == "selfplay"}
    assert {s.config["red"]["policy"] for s in runs} == shas
