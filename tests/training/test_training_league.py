"""League training (pipeline/training/league.py): snapshots join, draws are the arena's own and
weighted by PFSP, snapshots fly blue through the mirror, and a league run resumes bit for bit."""

import dataclasses

import numpy as np
import pytest
import torch
from run_helpers import assert_same_learner, crash_and_resume, weights

from pipeline.env import SwarmBatch
from pipeline.env.mirror import either_side
from pipeline.env.state import select_arenas
from pipeline.training.config import LeagueConfig, TrainConfig
from pipeline.training.league import LATEST, SCRIPTED, League
from pipeline.training.train import Run, train

MIX = "mix:heuristic+pursuit+flank"


@pytest.fixture
def league_run(tiny_run):
    def make(**league) -> TrainConfig:
        cfg = tiny_run(algo="hmaddpg", steps=2400, ckpt_every=600, env={"enemy": MIX})
        return dataclasses.replace(cfg, league=LeagueConfig(**{"snapshot_every": 400, **league}))

    return make


def test_league_is_left_out_of_the_config_dict_at_its_default(tiny_run):
    assert "league" not in tiny_run().to_dict()
    cfg = TrainConfig.from_dict({**tiny_run().to_dict(), "league": {"max_snapshots": 3}})
    assert cfg.league == LeagueConfig(max_snapshots=3) and cfg.to_dict()["league"]["max_snapshots"] == 3


def test_before_the_first_snapshot_a_league_run_is_the_run_against_its_scripted_mix(tmp_path, league_run):
    league = league_run(snapshot_every=10**6)
    plain = dataclasses.replace(league, league=None)
    a, b = train(league, tmp_path / "league", progress=False), train(plain, tmp_path / "plain", progress=False)
    assert_same_learner(weights(tmp_path / "league"), weights(tmp_path / "plain"))
    cols = ["env_steps", "win_rate", "mean_return", "train_win_rate", "loss/critic"]
    assert a[cols].equals(b[cols]) and (a["league_snapshots"] == 0).all()


def test_snapshots_join_every_snapshot_every_steps_and_the_oldest_leaves(tmp_path, league_run):
    cfg = league_run(max_snapshots=3)
    run = Run(cfg, tmp_path)
    while run.env_steps < cfg.steps:
        run.collect_and_learn()
    league = run.league
    assert league is not None and len(league.pool) == 3 and league.next_id == cfg.steps // 400
    assert [s.env_steps // 400 for s in league.pool] == [4, 5, 6] and [s.id for s in league.pool] == [3, 4, 5]
    assert set(np.unique(league.member)) - {SCRIPTED} <= {s.id for s in league.pool} | set(league.retired)
    games = sum(s.games for s in league.pool) - len(league.pool)
    assert games > 0  # the learner met its snapshots and their win counts moved


def test_an_interrupted_league_run_resumes_to_the_same_weights(tmp_path, league_run):
    cfg = league_run(max_snapshots=2)
    full, resumed, saved = crash_and_resume(cfg, tmp_path, at=1800)
    assert len(saved["league"]["pool"]) == 2 and saved["league"]["member"] is not None
    cols = ["env_steps", "win_rate", "train_win_rate", "loss/critic", "league_snapshots", "league_win_rate"]
    assert resumed[cols].equals(full[cols])


def _league_with_pool(cfg: TrainConfig, sizes: int, tmp_path) -> tuple[League, SwarmBatch]:
    sim = SwarmBatch(cfg.env, num_envs=256, seed=5)
    sim.reset()
    run = Run(cfg, tmp_path)  # a fresh learner; nothing is written
    league = League(cfg, sim.enemy, run.collector.low_level)
    for k in range(sizes):
        league.add(400 * (k + 1), run.learner.actor.state_dict())
    return league, sim


def test_draws_follow_the_scripted_share_and_pfsp_weights(league_run, tmp_path):
    league, sim = _league_with_pool(league_run(scripted_share=0.25), 2, tmp_path)
    league.pool[0].wins, league.pool[0].games = 9.0, 10.0  # the learner beats it: (1-0.9)^2
    league.pool[1].wins, league.pool[1].games = 1.0, 10.0  # it beats the learner: (1-0.1)^2
    member = league.draw(sim.state)
    scripted = (member == SCRIPTED).mean()
    assert 0.15 < scripted < 0.35
    ratio = (member == league.pool[1].id).sum() / max(1, (member == league.pool[0].id).sum())
    assert ratio > 10  # weights 0.81 : 0.01
    again = League(league.cfg, league.scripted, league.low_level)
    again.pool = league.pool
    assert np.array_equal(again.draw(sim.state), member)  # a function of (seed, arena, episode, pool)


def test_each_arena_flies_blue_as_its_snapshot_would_alone(league_run, tmp_path):
    league, sim = _league_with_pool(league_run(scripted_share=0.0), 2, tmp_path)
    other = league.pool[1].learner.actor
    with torch.no_grad():
        for p in other.parameters():
            p.add_(torch.randn(p.shape, generator=torch.Generator().manual_seed(1)))  # a different policy
    member = league.draw(sim.state)
    alone = {}
    for s in league.pool:
        team = league.kind.snapshot_team(league.cfg, s.learner, league.low_level)
        alone[s.id] = (np.flatnonzero(member == s.id), either_side(lambda env, st, team=team: team(env, st, 0)))
    assert all(len(rows) > 50 for rows, _ in alone.values())
    for _ in range(12):  # past two macro decisions
        got = league(sim.cfg, sim.state, 1)
        for rows, fly in alone.values():
            assert np.array_equal(got[rows], fly(sim.cfg, select_arenas(sim.state, rows), 1))
        sim.step(np.zeros_like(got))


def test_the_latest_share_is_left_out_of_the_config_dict_and_keeps_the_published_draws(league_run, tmp_path):
    assert "latest_share" not in LeagueConfig().to_dict()
    with pytest.raises(Exception, match="exceed 1"):
        LeagueConfig(scripted_share=0.7, latest_share=0.5)
    plain, sim = _league_with_pool(league_run(scripted_share=0.25), 2, tmp_path / "a")
    latest, _ = _league_with_pool(league_run(scripted_share=0.25, latest_share=0.0), 2, tmp_path / "b")
    assert np.array_equal(plain.draw(sim.state), latest.draw(sim.state))


def test_the_latest_self_takes_its_share_and_flies_blue_as_the_learner_itself(league_run, tmp_path):
    cfg = league_run(scripted_share=0.25, latest_share=0.5)
    sim = SwarmBatch(cfg.env, num_envs=256, seed=5)
    sim.reset()
    run = Run(cfg, tmp_path)
    league = League(cfg, sim.enemy, run.collector.low_level, run.learner)
    member = league.draw(sim.state)
    assert 0.4 < (member == LATEST).mean() < 0.6 and 0.4 < (member == SCRIPTED).mean() < 0.6  # no snapshot yet
    league.add(400, run.learner.actor.state_dict())
    league.member = None  # draw again with a snapshot in the pool
    member = league.draw(sim.state)
    assert 0.4 < (member == LATEST).mean() < 0.6 and 0.15 < (member == league.pool[0].id).mean() < 0.35
    rows = np.flatnonzero(member == LATEST)
    team = league.kind.snapshot_team(cfg, run.learner, league.low_level)
    fly = either_side(lambda env, st: team(env, st, 0))
    for _ in range(12):  # past two macro decisions
        got = league(sim.cfg, sim.state, 1)
        assert np.array_equal(got[rows], fly(sim.cfg, select_arenas(sim.state, rows), 1))
        sim.step(np.zeros_like(got))


def test_a_self_play_run_resumes_to_the_same_weights(tmp_path, league_run):
    cfg = league_run(max_snapshots=2, latest_share=0.3)
    full, resumed, saved = crash_and_resume(cfg, tmp_path, at=1800)
    assert saved["league"]["latest"][1] > 1.0  # the learner met its latest self
    cols = ["env_steps", "win_rate", "train_win_rate", "loss/critic", "league_win_rate", "league_latest_win_rate"]
    assert resumed[cols].equals(full[cols])
