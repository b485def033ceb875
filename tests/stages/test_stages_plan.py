"""The stage declarations (stages/): the graph each profile builds, shared runs, labels, keys."""

from __future__ import annotations

import pytest

import stages
from pipeline.engine import build_plan, check_configs, get_profile, load_stages
from pipeline.env import SwarmConfig
from pipeline.report.table import labels_from_spec
from stages import interval_sweep, pretrain_skills, train_high

STAGE_NAMES = [
    "pretrain_skills",
    "train_high",
    "baselines",
    "obstacles",
    "ablations",
    "interval_sweep",
    "figures",
    "policies",
    "crossplay",
]


def plan(profile="smoke", **overrides):
    return build_plan(load_stages("stages"), get_profile(profile, overrides))


def by_label(p):
    return {spec.label: spec for spec in p.runs.values()}


def test_registry_is_the_stages_in_order():
    assert [s.name for s in load_stages("stages")] == STAGE_NAMES
    assert len(stages.ALL) == 9


@pytest.mark.parametrize("profile", ["smoke", "quick", "paper"])
def test_every_profile_builds_the_same_graph_shape(profile, monkeypatch, tmp_path):
    # crossplay's red teams are the policies published for the profile: none in an empty store
    monkeypatch.setattr("pipeline.zoo.policy.REPO_STORE", tmp_path)
    monkeypatch.delenv("PIPELINE_POLICIES", raising=False)
    p = plan(profile)
    check_configs(p)
    seeds = get_profile(profile).budget["seeds"]
    counts = {name: len(keys) for name, keys in p.declared.items()}
    # skills per seed; h-MADDPG + 2 references per scale; 2 baselines per scale; 3 learners + 2
    # references with obstacles; 3 ablations; 5 intervals (n = 5 shared with train_high); collect
    assert counts == {
        "pretrain_skills": seeds,
        "train_high": 9 * seeds,
        "baselines": 6 * seeds,
        "obstacles": 15 * seeds,
        "ablations": 9 * seeds,
        "interval_sweep": 15 * seeds,
        "figures": 1,
        "policies": 18 * seeds,  # every learner run of train_high, baselines and obstacles, exported
        "crossplay": 3 * 4,  # per scale: expert and random macros (scripted low level), heuristic, pursuit
    }
    # the interval sweep's n = 5 runs are train_high's: 12 of its 15 per seed are its own
    assert len(p.runs) == seeds * (1 + 9 + 6 + 15 + 9 + 12 + 18) + 1 + 12


def test_interval_five_is_train_highs_run():
    profile = get_profile("smoke")
    for scale in (3, 5, 10):
        shared = interval_sweep.interval_run(profile, 5, scale, 1)
        assert shared.key() == train_high.hmaddpg_run(profile, scale, 1).key()
        assert shared.label == f"train_high/hmaddpg_{scale}v{scale}_s1"
        assert interval_sweep.interval_run(profile, 3, scale, 1).key() != shared.key()


def test_each_learner_run_is_labelled_as_the_figures_expect():
    p = plan()
    seen = set()
    for spec in p.runs.values():
        if spec.fn == "stages.runs:train_learner":
            labels = labels_from_spec(spec.to_json())
            seen.add((spec.stage, labels.algorithm, labels.obstacles, labels.variant))
            assert labels.scale == spec.config["env"]["n_per_team"]
            assert f"{labels.scale}v{labels.scale}" in spec.name
            assert spec.config["hierarchy" if labels.algorithm == "hmaddpg" else "algo"] is not None
            if labels.algorithm == "hmaddpg":
                assert set(spec.inputs) == {"skills"}
                assert spec.inputs["skills"] == pretrain_skills.skills_run(get_profile("smoke"), spec.seed)
        elif spec.fn == "stages.runs:evaluate_reference":
            labels = labels_from_spec(spec.to_json())
            seen.add((spec.stage, labels.algorithm, labels.obstacles, "reference"))
    assert seen == {
        ("train_high", "hmaddpg", False, "default"),
        ("train_high", "expert", False, "reference"),
        ("train_high", "random", False, "reference"),
        ("baselines", "maddpg", False, "default"),
        ("baselines", "iddpg", False, "default"),
        *{("obstacles", a, True, "default") for a in ("hmaddpg", "maddpg", "iddpg")},
        ("obstacles", "expert", True, "reference"),
        ("obstacles", "random", True, "reference"),
        *{("ablations", "hmaddpg", False, v) for v in ("no_action_mask", "no_death_mask", "concat_obs")},
        *{("interval_sweep", "hmaddpg", False, f"interval_{n}") for n in (1, 3, 7, 10)},
    }


def test_budgets_reach_the_configs():
    for name in ("smoke", "paper"):
        profile = get_profile(name)
        b = profile.budget
        runs = by_label(plan(name))
        high = runs["train_high/hmaddpg_3v3_s0"].config
        assert (high["steps"], high["eval_every"], high["eval_episodes"]) == (
            b["env_steps"],
            b["eval_every"],
            b["eval_episodes"],
        )
        assert high["learner"]["learning_starts"] == b["learning_starts"]
        assert runs["ablations/hmaddpg_3v3_no_death_mask_s0"].config["steps"] == b["sweep_env_steps"]
        skills = runs["pretrain_skills/skills_s0"].config
        assert (skills["steps"], skills["quality_episodes"], skills["learning_starts"]) == (
            b["skill_env_steps"],
            b["eval_episodes"],
            b["learning_starts"],
        )
        # every episode is max_steps long at most, but cross-play's (crossplay_max_steps)
        lengths = {
            spec.config["env"]["max_steps"]
            for spec in runs.values()
            if spec.stage != "crossplay" and "env" in spec.config
        }
        assert lengths == {b["max_steps"]}, name
    assert get_profile("paper")["max_steps"] == SwarmConfig().max_steps > get_profile("smoke")["max_steps"]
    # the paper profile keeps the paper's hyperparameters
    cfg = by_label(plan("paper"))["baselines/maddpg_10v10_s4"].config
    assert cfg["learner"]["lr_actor"] == 4e-4 and cfg["learner"]["lr_critic"] == 1e-3
    assert cfg["learner"]["gamma"] == 0.95 and cfg["learner"]["batch_size"] == 256
    assert cfg["learner"]["buffer_size"] == 500_000 and cfg["learner"]["update_every"] == 100
    # every h-MADDPG run (ablations and sweep included) has the high level's own logit penalty,
    # the baselines the reference code's; --set still overrides it
    from pipeline.agents.hmaddpg import HIGH_LEVEL_LEARNER

    runs = plan("paper").runs.values()
    for spec in runs:
        if spec.config.get("algo") == "hmaddpg":
            assert spec.config["learner"]["logit_reg"] == HIGH_LEVEL_LEARNER["logit_reg"] == 1e-2, spec.label
        elif spec.config.get("algo") in ("maddpg", "iddpg"):
            assert spec.config["learner"]["logit_reg"] == 1e-3, spec.label
    changed = by_label(plan("paper", **{"learner.logit_reg": 0.05}))["ablations/hmaddpg_3v3_no_death_mask_s0"]
    assert changed.config["learner"]["logit_reg"] == 0.05


def test_a_changed_value_reaches_exactly_the_runs_that_use_it():
    base = {s.label: s.key() for s in plan().runs.values()}
    lr = {s.label: s.key() for s in plan(**{"learner.lr_actor": 1e-4}).runs.values()}
    changed = {label for label in base if base[label] != lr[label]}
    learners = {s.label for s in plan().runs.values() if s.fn == "stages.runs:train_learner"}
    exports = {s.label for s in plan().runs.values() if s.fn == "stages.runs:export_policy"}
    assert changed == learners | exports | {"figures/collect"}  # not the skills, not the references
    skills = {s.label: s.key() for s in plan(skill_env_steps=1_500).runs.values()}
    changed = {label for label in base if base[label] != skills[label]}
    assert not any(label.startswith("baselines/") for label in changed)
    assert "train_high/hmaddpg_5v5_s0" in changed and "train_high/expert_5v5_s0" in changed
    assert "obstacles/maddpg_5v5_obstacles_s0" not in changed


def test_a_bad_config_value_fails_the_check_before_anything_runs():
    with pytest.raises(ValueError, match="DDPGConfig.batch_size"):
        check_configs(plan(**{"learner.batch_size": "big"}))
    with pytest.raises(ValueError, match="no run of the selected stages has a config key 'learner.lr'"):
        plan(**{"learner.lr": 1e-3})
