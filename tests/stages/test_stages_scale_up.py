"""The scale_up stage's declarations (stages/scale_up.py): 20v20 h-MADDPG, its league and the references."""

from __future__ import annotations

from pipeline.engine import build_plan, get_profile, load_stages


def test_scale_up_graph():
    p = build_plan(load_stages("stages.scale_up"), get_profile("paper"))
    mine = {s.label: s for s in p.runs.values() if s.stage == "scale_up"}
    assert len(mine) == 3 * 4  # 3 seeds: h-MADDPG, its league, expert, random
    paper, league = mine["scale_up/hmaddpg_20v20_s2"], mine["scale_up/hmaddpg_20v20_league_panel_s2"]
    assert paper.config["env"]["n_per_team"] == 20 and paper.config["learner"]["buffer_size"] == 500_000
    assert paper.inputs["skills"].label == "pretrain_skills/skills_s2" and "league" not in paper.config
    assert (
        league.inputs["skills"].label == "robust/skills_panel_s2"
        and league.config["league"]["snapshot_every"] == 100_000
    )
    assert mine["scale_up/expert_20v20_s0"].config["env"]["n_per_team"] == 20
    paper_skills = build_plan(load_stages("stages"), get_profile("paper")).runs
    assert paper.inputs["skills"].key() in paper_skills  # the published skills, not a new run
