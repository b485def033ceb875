"""Profiles change budgets only; a bad profile, budget or config key is one clear error that
is raised before anything is written."""

from __future__ import annotations

import io
from pathlib import Path
import shutil
from dataclasses import dataclass, field

import pytest

from pipeline.cli import main
from pipeline.core.fields import Config
from pipeline.engine import BUDGET_KEYS, PROFILES, build_plan, check_configs, get_profile
from pipeline.engine.profiles import parse_overrides
from pipeline.engine.toy import toy_stages

TOY = ["--stages-module", "pipeline.engine.toy"]


def test_every_profile_sets_every_budget_key():
    for name in PROFILES:
        assert set(get_profile(name).budget) == set(BUDGET_KEYS)
    assert get_profile("smoke")["env_steps"] < get_profile("quick")["env_steps"] < get_profile("paper")["env_steps"]


def test_apply_replaces_budget_keys_and_overrides_never_adds():
    p = get_profile("quick", {"lr": 0.5, "net.hidden": 64, "eval_episodes": 7})
    base = {"env_steps": 1, "steps": 1, "lr": 1.0, "net": {"hidden": 128}, "eval_episodes": 100, "other": 3}
    out = p.apply(base, steps="skill_env_steps")
    quick = PROFILES["quick"]
    assert out == {
        "env_steps": quick["env_steps"],
        "steps": quick["skill_env_steps"],
        "lr": 0.5,
        "net": {"hidden": 64},
        "eval_episodes": 7,
        "other": 3,
    }
    assert base["net"] == {"hidden": 128}  # the base is not mutated
    # a dotted alias reaches into a nested dict; the override still wins over the budget
    nested = p.apply({"net": {"hidden": 1, "warmup": 1}}, **{"net.warmup": "learning_starts"})
    assert nested == {"net": {"hidden": 64, "warmup": quick["learning_starts"]}}
    with pytest.raises(ValueError, match="the base config has no key 'net.nope'"):
        p.apply({"net": {}}, **{"net.nope": "learning_starts"})
    assert p.apply({"x": 1}) == {"x": 1}
    assert get_profile("smoke", {"seeds": 3}).seeds == [0, 1, 2]


@dataclass(frozen=True)
class _RunConfig(Config):
    seed: int = 0
    steps: int = 1
    lr: float = 1.0
    hidden: list = field(default_factory=lambda: [8])


def test_apply_to_a_config_gives_its_dict_without_the_seed():
    p = get_profile("smoke", {"lr": 0.5, "hidden": [4, 4]})
    out = p.apply(_RunConfig(), steps="env_steps")
    assert out == {"steps": PROFILES["smoke"]["env_steps"], "lr": 0.5, "hidden": [4, 4]}
    assert p.apply(_RunConfig())["hidden"] is not out["hidden"]  # no two configs share a value


def test_profiles_shape_the_grid_by_budget_only():
    smoke, quick = (build_plan(toy_stages(), get_profile(n)) for n in ("smoke", "quick"))
    assert {s.name.rsplit("_s", 1)[0] for s in smoke.runs.values()} == {
        s.name.rsplit("_s", 1)[0] for s in quick.runs.values()
    }
    assert not set(smoke.runs) & set(quick.runs)  # budgets are in the keys


@pytest.mark.parametrize(
    "call, message",
    [
        (lambda: get_profile("bogus"), "unknown profile 'bogus'"),
        (lambda: get_profile("smoke", {"seeds": 0}), "seeds must be a positive integer"),
        (lambda: get_profile("smoke", profiles={"smoke": {"seeds": 1, "env_stepz": 1}}), "unknown budget key"),
        (lambda: get_profile("smoke")["nope"], "unknown budget key 'nope'"),
        (lambda: get_profile("smoke").apply({"steps": 1}, steps="nope"), "unknown budget key 'nope'"),
        (lambda: parse_overrides(["novalue"]), "expected KEY=VALUE"),
        (lambda: build_plan(toy_stages(), get_profile("smoke", {"stepz": 3})), "--set stepz: no run"),
        (
            lambda: check_configs(build_plan(toy_stages(tweak={"count_x2_s0": {"stepz": 3}}), get_profile("smoke"))),
            r"run roots/count_x2_s0: bad config: unknown config key\(s\) stepz",
        ),
    ],
)
def test_bad_names_are_one_clear_error(call, message):
    with pytest.raises(ValueError, match=message):
        call()


BAD_INPUT = [
    (["--profile", "bogus"], "error: unknown profile 'bogus' (known: smoke, quick, paper)"),
    (["--profile", "smoke", "--set", "stepz=3"], "error: --set stepz: no run of the selected stages"),
    (["--profile", "smoke", "--stages", "nope"], "error: unknown stage(s) 'nope'"),
]
CONFIG_CHECK = (
    ["--profile", "smoke", "--set", "steps=0"],
    "error: run roots/count_x1_s0: bad config: steps must be >= 1",
)


@pytest.fixture(scope="module")
def cached(tmp_path_factory):
    """A results directory holding the done roots stage."""
    from pipeline.engine import execute

    results = tmp_path_factory.mktemp("cached") / "results"
    execute(build_plan(toy_stages(), get_profile("smoke"), ["roots"]), results, "local", 2, stream=io.StringIO())
    return results


@pytest.mark.parametrize(
    "command, argv, message",
    [("reproduce", *case) for case in BAD_INPUT + [CONFIG_CHECK]] + [("status", *case) for case in BAD_INPUT],
)
def test_cli_bad_input_writes_nothing(tmp_path, capsys, snapshot, cached, command, argv, message):
    results = tmp_path / "results"
    shutil.copytree(cached, results, symlinks=True)  # an existing cache must stay as it is
    before = snapshot(results)
    code = main([command, *argv, *TOY, "--results", str(results)])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2
    assert len(err) == 1 and err[0].startswith(message)
    assert snapshot(results) == before

    fresh = tmp_path / "fresh"
    assert main([command, *argv, *TOY, "--results", str(fresh)]) == 2
    assert not fresh.exists()


def test_missing_registry_is_a_clear_error(tmp_path, capsys):
    assert (
        main(
            ["reproduce", "--profile", "smoke", "--stages-module", "no_such_registry", "--results", str(tmp_path / "r")]
        )
        == 2
    )
    assert "no stage registry" in capsys.readouterr().err
    assert not (tmp_path / "r").exists()


# ---- one profile per results folder ------------------------------------------------------


def test_a_folder_records_the_profile_that_owns_it(tmp_path):
    from pipeline.core.errors import UserError
    from pipeline.engine.profiles import PROFILE_FILE, claim_folder, folder_profile

    assert folder_profile(tmp_path / "new") is None
    claim_folder(tmp_path / "new", "smoke")
    assert folder_profile(tmp_path / "new") == "smoke"
    claim_folder(tmp_path / "new", "smoke")  # its own folder: nothing changes
    assert (tmp_path / "new" / PROFILE_FILE).read_text() == '{"profile": "smoke"}\n'
    with pytest.raises(UserError, match="belongs to profile 'smoke'.*results-quick/"):
        claim_folder(tmp_path / "new", "quick")
    (tmp_path / "bad").mkdir()
    (tmp_path / "bad" / PROFILE_FILE).write_text("[1]")
    with pytest.raises(UserError, match="not a profile record"):
        folder_profile(tmp_path / "bad")


def test_the_committed_folders_are_the_paper_and_quick_profiles():
    from pipeline.engine.profiles import default_results, folder_profile

    repo = Path(__file__).resolve().parents[2]
    assert folder_profile(repo / "results") == "paper" and default_results("paper") == Path("results")
    assert folder_profile(repo / "results" / "quick") == "quick"
    assert default_results("smoke") == Path("results-smoke")


def test_reproduce_refuses_a_folder_of_another_profile_before_writing(tmp_path, capsys, snapshot, cached):
    results = tmp_path / "results"
    shutil.copytree(cached, results, symlinks=True)
    (results / "profile.json").write_text('{"profile": "paper"}\n')
    before = snapshot(results)
    assert main(["reproduce", "--profile", "smoke", *TOY, "--results", str(results)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith(f"error: --results {results} belongs to profile 'paper'"), err
    assert snapshot(results) == before


def test_each_profile_defaults_to_its_own_folder(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    (tmp_path / "results").mkdir()
    (tmp_path / "results" / "profile.json").write_text('{"profile": "paper"}\n')
    assert main(["reproduce", "--profile", "smoke", *TOY, "--stages", "roots", "--jobs", "1"]) == 0
    assert sorted(p.name for p in (tmp_path / "results").iterdir()) == ["profile.json"]
    assert (tmp_path / "results-smoke" / "profile.json").read_text() == '{"profile": "smoke"}\n'
    assert len(list((tmp_path / "results-smoke" / "cache").glob("*/DONE"))) == 4
