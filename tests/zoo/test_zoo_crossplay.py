"""The crossplay stage over a policy store (stages/crossplay.py, stages.runs:crossplay): its
graph comes from the committed files, named by SHA-256, and its run writes one row per opponent."""

from __future__ import annotations

import dataclasses
import json
import os

import pandas as pd
import pytest

import stages.crossplay as crossplay_stage
import stages.policies as policies_stage
import stages.runs as runs_module
from pipeline import zoo
from pipeline.cli.reproduce import planned_in, policy_store
from pipeline.engine.cache import RunContext
from pipeline.engine.profiles import PROFILES, get_profile
from pipeline.env import ENEMY_POLICIES, SwarmConfig
from pipeline.report.crossplay import SEEDS_TABLE, TABLE, WORST_TABLE
from stages.runs import CROSSPLAY_FILE, crossplay, remember_crossplay


@pytest.fixture
def graph(store, monkeypatch):
    root, _ = store
    monkeypatch.setenv("PIPELINE_POLICIES", str(root / "store"))
    monkeypatch.setattr(crossplay_stage, "SCALES", (2,))  # the store's policies fly 2v2
    return {s.name: s for s in crossplay_stage.runs(get_profile("smoke"))}


def test_graph_holds_the_published_policies_by_content(graph):
    names = set(graph)
    assert {"maddpg_2v2_s3", "hmaddpg_2v2_s3", "expert_macro_2v2_s3", "random_macro_2v2_s3"} <= names
    assert {"heuristic_2v2", "pursuit_2v2", "expert_macro_scripted_2v2"} <= names
    spec = graph["hmaddpg_2v2_s3"]
    assert set(spec.config["red"]) == {"policy"} and len(spec.config["red"]["policy"]) == 64
    opponents = [o["label"] for o in spec.config["opponents"]]
    assert opponents == sorted(ENEMY_POLICIES) + ["hmaddpg_2v2_s3", "maddpg_2v2_s3"]
    assert "store" not in str(spec.config)  # hashes, never paths: the key holds across clones
    # another profile's policies are not this profile's
    assert all("2v2_s3" not in s.name for s in crossplay_stage.runs(get_profile("quick")))


def test_run_and_tables(graph, tmp_path):
    dirs = []
    for name in ("hmaddpg_2v2_s3", "pursuit_2v2"):
        spec = graph[name]
        keep = ("idle", "pursuit", "maddpg_2v2_s3")  # a scripted panel member, and a learned one flying blue
        config = {**spec.config, "opponents": [o for o in spec.config["opponents"] if o["label"] in keep]}
        rdir = tmp_path / name
        rdir.mkdir()
        crossplay(config, spec.seed, RunContext(rdir, {}, rdir / "ckpt", spec.key()))
        dirs.append((spec, rdir))
    rows = pd.read_parquet(dirs[0][1] / CROSSPLAY_FILE)
    assert list(rows["opponent"]) == ["idle", "pursuit", "maddpg_2v2_s3"]
    assert (rows["policy"] == "hmaddpg").all() and (rows["seed"] == 3).all()
    assert ((rows["win_rate"] + rows["draw_rate"] + rows["loss_rate"]).round(9) == 1).all()
    assert rows.set_index("opponent").loc["idle", "loss_rate"] == 0  # idle never fires
    results = tmp_path / "results"
    crossplay_stage.tables([rdir for _, rdir in dirs], results)
    for name in (TABLE, SEEDS_TABLE, WORST_TABLE):
        assert (results / "tables" / name).exists()
    assert (results / "figures" / "crossplay_2v2.png").exists()


def test_policies_index(store):
    root, runs = store
    table = policies_stage.index(root / "store")
    assert list(table["run"]) == ["hmaddpg_2v2_s3", "maddpg_2v2_s3"]
    assert table["sha256"].str.len().eq(64).all() and table.loc[0, "skills_sha256"] != ""
    assert table.loc[1, "final_win_rate"] == runs["maddpg"].iloc[-1]["win_rate"]
    assert list(table["path"]) == ["train/hmaddpg/policy.pt", "train/maddpg/policy.pt"]


def test_the_references_fly_the_paper_policies_skills_and_every_run_name_is_unique(store, monkeypatch):
    root, _ = store
    monkeypatch.setenv("PIPELINE_POLICIES", str(root / "store"))
    monkeypatch.setattr(crossplay_stage, "SCALES", (2,))
    entries = zoo.catalog("smoke")
    paper = next(e for e in entries if e.label == "hmaddpg")
    # a robust stage's policy of the same seed over skills of its own
    robust = dataclasses.replace(
        paper, name="hmaddpg_2v2_league_panel_s3", label="hmaddpg_league_panel", skills_sha256="f" * 64
    )
    monkeypatch.setattr(crossplay_stage.zoo, "catalog", lambda profile: [*entries, robust])
    specs = crossplay_stage.runs(get_profile("smoke"))
    names = [s.name for s in specs]
    assert len(names) == len(set(names)) and "hmaddpg_2v2_league_panel_s3" in names
    assert [s.config["red"]["skills"] for s in specs if s.name == "expert_macro_2v2_s3"] == [paper.skills_sha256]
    assert "hmaddpg_2v2_league_panel_s3" in [o["label"] for o in specs[0].config["opponents"]]


def test_only_smoke_shortens_the_crossplay_episodes(graph):
    assert (
        {spec.config["env"]["max_steps"] for spec in graph.values()}
        == {PROFILES["smoke"]["crossplay_max_steps"]}
        != {SwarmConfig().max_steps}
    )
    # elsewhere the scenario's own: the paper's cross-play configs, and keys, are as published
    assert (
        PROFILES["paper"]["crossplay_max_steps"] == PROFILES["quick"]["crossplay_max_steps"] == SwarmConfig().max_steps
    )


def test_the_store_follows_the_results_folder_while_its_stages_are_planned(store, tmp_path, monkeypatch):
    root, _ = store
    monkeypatch.delenv("PIPELINE_POLICIES", raising=False)
    monkeypatch.setattr(crossplay_stage, "SCALES", (2,))
    results = tmp_path / "results"
    results.mkdir()
    (results / "policies").symlink_to(root / "store")
    assert not any("2v2_s3" in s.name for s in crossplay_stage.runs(get_profile("smoke")))
    stage = planned_in(crossplay_stage.STAGE, results)
    assert {"maddpg_2v2_s3", "hmaddpg_2v2_s3"} <= {s.name for s in stage.runs(get_profile("smoke"))}
    assert "PIPELINE_POLICIES" not in os.environ  # restored after planning
    with policy_store(results):  # reproduce's workers take it from the environment
        assert os.environ["PIPELINE_POLICIES"] == str((results / "policies").resolve())
    assert planned_in(policies_stage.STAGE, results) is policies_stage.STAGE


def test_a_run_plays_only_the_pairs_the_memo_lacks_and_writes_the_rows_of_a_run_without_it(
    graph, tmp_path, monkeypatch
):
    spec = graph["hmaddpg_2v2_s3"]
    by_label = {o["label"]: o for o in spec.config["opponents"]}
    played: list[str] = []
    real = runs_module._red_team

    def counting(red, env):
        evaluate = real(red, env)

        def play(cfg, episodes, seed):
            played.append(cfg.enemy)
            return evaluate(cfg, episodes, seed)

        return play

    monkeypatch.setattr(runs_module, "_red_team", counting)

    def run(name, labels, memo_dir, code_version="1"):
        config = {**spec.config, "opponents": [by_label[label] for label in labels]}
        rdir = tmp_path / name
        rdir.mkdir()
        ctx = RunContext(rdir, {}, rdir / "ckpt", spec.key(), memo_dir=memo_dir, code_version=code_version)
        crossplay(config, spec.seed, ctx)
        (rdir / "spec.json").write_text(json.dumps({"config": config, "code_version": code_version}))
        played_here = list(played)
        played.clear()
        return rdir, pd.read_parquet(rdir / CROSSPLAY_FILE), played_here

    memo = tmp_path / "memo"
    blue = by_label["maddpg_2v2_s3"]["enemy"]
    assert run("first", ["idle", "maddpg_2v2_s3"], memo)[2] == ["idle", blue]
    # one more published opponent re-keys the run: only its pair is played
    _, second, now = run("second", ["idle", "pursuit", "maddpg_2v2_s3"], memo)
    assert now == ["pursuit"]
    fresh_dir, fresh, now = run("fresh", ["idle", "pursuit", "maddpg_2v2_s3"], None)
    assert len(now) == 3
    pd.testing.assert_frame_equal(second, fresh)  # the same rows, bit for bit
    assert run("v2", ["idle"], memo, code_version="2")[2] == ["idle"]  # another code version plays again

    # a run played without the memo (before it, or on a worker without it) is remembered once
    other = tmp_path / "other_memo"
    assert remember_crossplay(fresh_dir, other) == 3 and remember_crossplay(fresh_dir, other) == 0
    _, again, now = run("again", ["pursuit", "maddpg_2v2_s3", "idle"], other)
    assert now == [] and again.set_index("opponent").loc[["idle", "pursuit", "maddpg_2v2_s3"]].equals(
        fresh.set_index("opponent")
    )
