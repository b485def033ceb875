"""Published policies as league members (pipeline/training/league.py, issue 34): the share per
kind of member, PFSP among the published ones, each flying blue as cross-play flies it, and a
run with them resumes bit for bit (their macro memories and win counts in the checkpoint)."""

from __future__ import annotations

import dataclasses
import json
import shutil
from types import SimpleNamespace

import numpy as np
import pytest
from run_helpers import crash_and_resume

from pipeline import zoo
from pipeline.core import checkpoint as ckpt
from pipeline.core.errors import ConfigError
from pipeline.env import SwarmBatch, get_enemy
from pipeline.env.state import select_arenas
from pipeline.training.config import LeagueConfig, TrainConfig
from pipeline.training.league import LATEST, PUBLISHED, SCRIPTED, League
from pipeline.training.train import Run
from stages.runs import _blue_team, train_exploiter

MIX = "mix:heuristic+pursuit+flank"


@pytest.fixture
def members(published) -> str:
    policies, _ = published
    return "+".join(f"policy:{policies[a].sha256}" for a in ("maddpg", "hmaddpg"))


@pytest.fixture
def league_run(tiny_run, members):
    def make(**league) -> TrainConfig:
        cfg = tiny_run(algo="hmaddpg", steps=2400, ckpt_every=600, env={"enemy": MIX})
        lcfg = {"snapshot_every": 400, "published": members, **league}
        return dataclasses.replace(cfg, league=LeagueConfig(**lcfg))

    return make


def test_the_published_fields_are_left_out_at_their_defaults_and_checked():
    assert {"published", "published_share"}.isdisjoint(LeagueConfig().to_dict())
    ref = "policy:" + "0" * 64
    with pytest.raises(ConfigError, match="exceed 1"):
        LeagueConfig(scripted_share=0.5, latest_share=0.3, published_share=0.3, published=ref)
    with pytest.raises(ConfigError, match="policy:<sha256>"):
        LeagueConfig(published="heuristic")
    with pytest.raises(ConfigError, match="needs published members"):
        LeagueConfig(published_share=0.2)
    assert LeagueConfig(published=f"{ref}+{ref}").members() == [ref, ref]


def test_each_kind_takes_its_share_and_pfsp_weighs_the_published(league_run, tmp_path):
    cfg = league_run(scripted_share=0.2, latest_share=0.2, published_share=0.4)
    sim = SwarmBatch(cfg.env, num_envs=1024, seed=5)
    sim.reset()
    run = Run(cfg, tmp_path)
    league = League(cfg, sim.enemy, run.collector.low_level, run.learner)
    league.add(400, run.learner.actor.state_dict())
    league.published[0].wins, league.published[0].games = 9.0, 10.0  # the learner beats it: (1-0.9)^2
    league.published[1].wins, league.published[1].games = 1.0, 10.0  # it beats the learner: (1-0.1)^2
    member = league.draw(sim.state)
    shares = {
        "scripted": (member == SCRIPTED).mean(),
        "latest": (member == LATEST).mean(),
        "published": (member <= PUBLISHED).mean(),
        "snapshots": (member >= 0).mean(),
    }
    assert shares == pytest.approx({"scripted": 0.2, "latest": 0.2, "published": 0.4, "snapshots": 0.2}, abs=0.05)
    assert (member == PUBLISHED - 1).sum() > 10 * (member == PUBLISHED).sum()  # weights 0.81 : 0.01


def test_each_published_member_flies_blue_as_it_flies_alone(league_run, tmp_path):
    cfg = league_run(scripted_share=0.2, published_share=0.8)
    sim = SwarmBatch(cfg.env, num_envs=256, seed=5)
    sim.reset()
    run = Run(cfg, tmp_path)
    league = League(cfg, sim.enemy, run.collector.low_level, run.learner)
    member = league.draw(sim.state)
    alone = [
        (np.flatnonzero(member == PUBLISHED - k), get_enemy(ref, cfg.env)) for k, ref in enumerate(cfg.league.members())
    ]
    assert all(len(rows) > 50 for rows, _ in alone)
    for _ in range(12):  # past two macro decisions of the h-MADDPG member
        got = league(sim.cfg, sim.state, 1)
        for rows, team in alone:
            assert np.array_equal(got[rows], team(sim.cfg, select_arenas(sim.state, rows), 1))
        sim.step(np.zeros_like(got))


def test_a_run_with_published_members_resumes_to_the_same_weights(tmp_path, league_run):
    cfg = league_run(max_snapshots=2, scripted_share=0.3, latest_share=0.2, published_share=0.3)
    full, resumed, checkpoint = crash_and_resume(cfg, tmp_path, at=1800)
    saved = checkpoint["league"]
    assert [e["ref"] for e in saved["published"]] == cfg.league.members()
    assert all(e["games"] > 1.0 for e in saved["published"])  # both met the learner
    assert saved["published"][1]["memory"]["teams"]  # the h-MADDPG member's macros and clocks
    cols = ["env_steps", "win_rate", "train_win_rate", "league_win_rate", "league_published_win_rate"]
    assert resumed[cols].equals(full[cols])


def test_a_published_member_found_by_path_alone(tmp_path, store, tiny_run):
    """A policy given by path (zoo.resolve) is a member without `$PIPELINE_POLICIES`."""
    root, _ = store
    path = zoo.resolve(root / "store" / "train" / "maddpg")
    ref = f"policy:{zoo.file_sha256(path)}"
    cfg = tiny_run(algo="hmaddpg", env={"enemy": MIX})
    cfg = dataclasses.replace(cfg, league=LeagueConfig(published=ref, published_share=0.5))
    sim = SwarmBatch(cfg.env, num_envs=8, seed=5)
    sim.reset()
    league = League(cfg, sim.enemy, Run(cfg, tmp_path).collector.low_level)
    assert league.published[0].ref == ref and league(sim.cfg, sim.state, 1).shape == (8, cfg.env.n_per_team)


def test_an_exploiters_blue_team_is_the_mix_of_its_input_runs_policies(tmp_path, store):
    """stages.runs.train_exploiter's blue team: `input:<name>` is the policy file of that export
    run, found by its hash without a store, beside `policy:<sha256>` members."""
    root, _ = store
    exports = {}
    for algo in ("maddpg", "hmaddpg"):
        d = tmp_path / f"export_{algo}"
        shutil.copytree(root / "store" / "train" / algo, d)
        if algo == "hmaddpg":  # an export run keeps its skills beside its policy
            shutil.copytree(root / "store" / "skills", d / "skills")
        exports[f"blue_{algo}"] = d
    blue = _blue_team(["input:blue_maddpg", "input:blue_hmaddpg"], SimpleNamespace(inputs=exports))
    shas = [zoo.file_sha256(exports[k] / zoo.POLICY_FILE) for k in ("blue_maddpg", "blue_hmaddpg")]
    assert blue == f"mix:policy:{shas[0]}+policy:{shas[1]}"
    env = zoo.load_policy(exports["blue_maddpg"]).config.env
    sim = SwarmBatch(dataclasses.replace(env, enemy=blue), num_envs=8, seed=2)
    sim.reset()
    assert sim.enemy(sim.cfg, sim.state, 1).shape == (8, env.n_per_team)
    with pytest.raises(ValueError, match="no input named 'blue_other'"):
        _blue_team(["input:blue_other"], SimpleNamespace(inputs=exports))


def test_an_exploiter_trains_in_the_folder_the_engine_prepared_for_it(tmp_path, store, tiny_run):
    """train_exploiter in a run folder holding the engine's spec.json (whose config is the
    exploiter's, not the TrainConfig it trains) trains against its input's policy."""
    root, _ = store
    export = tmp_path / "export"
    shutil.copytree(root / "store" / "train" / "maddpg", export)
    train_cfg = tiny_run(steps=400, eval_every=400, eval_episodes=2).to_dict()
    del train_cfg["seed"]
    config = {"train": train_cfg, "blue": ["input:blue_s0"]}
    run_dir = tmp_path / "run"
    run_dir.mkdir()
    (run_dir / "spec.json").write_text(json.dumps({"fn": "stages.runs:train_exploiter", "config": config, "seed": 3}))
    ctx = SimpleNamespace(run_dir=run_dir, inputs={"blue_s0": export}, report_progress=lambda *a, **k: None)
    train_exploiter(config, 3, ctx)
    final = ckpt.load(run_dir / "final.pt")
    assert final["config"]["env"]["enemy"] == f"mix:policy:{zoo.file_sha256(export / zoo.POLICY_FILE)}"
    assert final["env_steps"] >= 400
