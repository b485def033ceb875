"""The robust stage's declarations (stages/robust.py): leave-one-out populations of the panel."""

from __future__ import annotations

from pipeline.engine import build_plan, get_profile, load_stages
from pipeline.env import SwarmConfig
from pipeline.training.pretrain import PretrainConfig, pretrain
from stages.robust import PANEL


def test_leave_one_out_graph():
    p = build_plan(load_stages("stages.robust"), get_profile("paper"))
    runs = {s.label: s for s in p.runs.values() if s.stage == "robust"}
    loo = 3 * len(PANEL)  # 3 seeds, each member left out
    skills = loo + 5  # and the whole panel's, 5 seeds
    assert len(runs) == skills + 2 * loo + 3 + 3 * 5  # mix and league LOO, the panel's mix, its league at 3 scales
    run = runs["robust/hmaddpg_3v3_loo_flank_s2"]
    members = run.config["env"]["enemy"].removeprefix("mix:").split("+")
    assert sorted(members) == sorted(m for m in PANEL if m != "flank")
    skills = run.inputs["skills"]
    assert skills.label == "robust/skills_loo_flank_s2" and skills.config["env"]["enemy"] == run.config["env"]["enemy"]
    assert run.config["steps"] == 1_000_000 and run.seed == 2
    assert runs["robust/hmaddpg_3v3_panel_s0"].config["env"]["enemy"] == "mix:" + "+".join(PANEL)
    assert "league" not in run.config  # the fixed mix: the paper's loop, its config dict unchanged
    exports = [s for s in p.runs.values() if s.stage == "robust_policies"]
    assert len(exports) == 2 * 3 * len(PANEL) + 3 + 3 * 5  # every learner run is published
    assert {e.inputs["run"].stage for e in exports} == {"robust"}


def test_league_runs_share_the_population_skills_and_snapshot_ten_times():
    p = build_plan(load_stages("stages.robust"), get_profile("paper"))
    runs = {s.label: s for s in p.runs.values()}
    league, plain = runs["robust/hmaddpg_3v3_league_loo_flank_s2"], runs["robust/hmaddpg_3v3_loo_flank_s2"]
    assert league.inputs["skills"].key() == plain.inputs["skills"].key()
    assert league.config["league"]["snapshot_every"] == 100_000 and league.config["env"] == plain.config["env"]
    big = runs["robust/hmaddpg_10v10_league_panel_s4"]
    assert big.config["env"]["n_per_team"] == 10 and big.inputs["skills"].label == "robust/skills_panel_s4"


def test_skills_pretrain_against_a_population(tmp_path):
    env = SwarmConfig(n_per_team=2, max_steps=30, x_min=-700.0, x_max=700.0, enemy="mix:pursuit+flank")
    cfg = PretrainConfig(steps=300, num_envs=4, learning_starts=100, hidden=(8,), quality_episodes=1, env=env)
    path, table = pretrain(cfg, tmp_path, progress=False, quality=False)
    assert path.exists()  # the skills flew against the population (a member per arena episode)
