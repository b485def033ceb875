"""`pipeline.env.rollout.play`: one shot and one crash by hand, batched-vs-single agreement, the
macro clock's hooks, and the refusal of a batch that restarts its episodes."""

from __future__ import annotations

import numpy as np
import pytest

from pipeline.env import SwarmBatch, SwarmConfig, rollout
from pipeline.env.config import FIRE, NOOP
from pipeline.env.observe import red_view
from pipeline.env.policies import get_enemy
from pipeline.hierarchy import MacroBatch, chase_fire, scripted_low_level

# 1v1, sure kills, a blue team that only flies straight, one obstacle disc per arena
SURE = SwarmConfig(n_per_team=1, p_kill=1.0, enemy="idle", obstacles=True, n_obstacles=1)


class Handmade:
    """A batch that starts from a hand-built state: its `reset` keeps that state."""

    def __init__(self, sim: SwarmBatch):
        sim.autoreset = False
        self.sim, self.cfg, self.num_envs, self.autoreset = sim, sim.cfg, sim.num_envs, False

    def reset(self):
        return red_view(self.cfg, self.sim.state)

    def step(self, actions):
        return self.sim.step(actions)


@pytest.fixture
def shot_and_crash(make_state, batch_with):
    """Arena 0: red fires at blue 300 m ahead and wins at step 1. Arena 1: red flies at 30 m/s
    towards a disc of 300 m at (500, 0); it ends step 3 at x = 190.5, 309.5 m from the centre,
    closer than 300 + 10 m: it crashes, the last red UAV, and loses at step 3."""
    pos = [[(0.0, 0.0), (300.0, 0.0)], [(100.5, 0.0), (-3000.0, 3000.0)]]
    obstacles = [[[-2500.0, -2500.0, 300.0]], [[500.0, 0.0, 300.0]]]
    state = make_state(SURE, pos, heading_deg=[0, 180], speed=30.0, obstacles=obstacles)
    return Handmade(batch_with(SURE, state))


def test_one_shot_and_one_crash(shot_and_crash):
    steps, decisions = [], []
    stats = rollout.play(
        shot_and_crash, lambda view: np.array([[FIRE], [NOOP]]), steps.append, on_decision=decisions.append
    )
    assert stats == {
        "win_rate": 0.5,
        "draw_rate": 0.0,
        "loss_rate": 0.5,
        "mean_return": (4.0 - 1.0) / 2,  # kill + win bonus; death by crash
        "kills": 0.5,
        "losses": 0.5,
        "mean_length": 2.0,
        "red_crashed": 0.5,
        "blue_crashed": 0.0,
    }
    assert len(steps) == len(decisions) == 3
    # arena 0 stands still once it has won: no reward, never done again, its red UAV not live
    assert [out.reward[:, 0].tolist() for out in steps] == [[4.0, 0.0], [0.0, 0.0], [0.0, -1.0]]
    assert [out.done.tolist() for out in steps] == [[True, False], [False, False], [False, True]]
    assert [d.live[:, 0].tolist() for d in decisions] == [[True, True], [False, True], [False, True]]
    assert decisions[0].out is steps[0] and decisions[0].choices.tolist() == [[FIRE], [NOOP]]


def test_a_batch_plays_what_its_arenas_play_alone():
    cfg = SwarmConfig(n_per_team=3, obstacles=True, max_steps=60)
    team = cfg.enemy

    def scripted(sim):
        return lambda view: get_enemy(team)(cfg, sim.state, 0)

    batch = SwarmBatch(cfg, num_envs=6, seed=5, autoreset=False)
    together = rollout.play(batch, scripted(batch))
    alone = []
    for e in range(6):
        one = SwarmBatch(cfg, num_envs=1, seed=5, autoreset=False, first_arena=e)
        alone.append(rollout.play(one, scripted(one)))
    for key in rollout.STATISTICS:
        assert together[key] == pytest.approx(np.mean([a[key] for a in alone]), abs=1e-12), key


def test_the_macro_clock_calls_back_every_primitive_step_and_every_decision():
    cfg = SwarmConfig(n_per_team=2, obstacles=True, x_min=-600.0, x_max=600.0, max_steps=40)
    sim = MacroBatch(cfg, num_envs=8, seed=4, interval=3, autoreset=False)
    steps, decisions = [], []
    stats = rollout.play(
        sim,
        lambda view: chase_fire(cfg, view.swarm, view.macro_mask),
        steps.append,
        on_decision=decisions.append,
        low_level=scripted_low_level,
    )
    length = decisions[-1].out.length
    assert len(steps) == length.max() and len(decisions) == -(-length.max() // 3)
    assert stats["mean_length"] == length.mean()
    crashed = sum(out.transition.crashed for out in steps)  # [E, M] per UAV
    assert stats["red_crashed"] * 8 == crashed[:, :2].sum() and stats["blue_crashed"] * 8 == crashed[:, 2:].sum()
    assert all(d.live.sum() <= d.view.alive.sum() for d in decisions)


def test_a_batch_that_restarts_its_episodes_is_refused():
    with pytest.raises(ValueError, match="autoreset"):
        rollout.play(SwarmBatch(SwarmConfig(), num_envs=2), lambda view: np.zeros((2, 3), np.int64))
