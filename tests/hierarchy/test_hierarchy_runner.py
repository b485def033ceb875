"""MacroBatch: the decision clock, reward sums against a hand-stepped SwarmBatch, episode ends
mid-interval, fallbacks, validation, the per-step callback and the fire interrupt; MacroTeam
(the same timing as a team policy) against MacroBatch; MacroTiming by hand."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from pipeline.env import SwarmBatch, SwarmConfig
from pipeline.env.config import FIRE as FIRE_ACTION
from pipeline.hierarchy import (
    CHASE,
    CRUISE,
    ESCAPE,
    FIRE,
    MACRO_NAMES,
    NUM_MACROS,
    MacroBatch,
    MacroTeam,
    MacroTiming,
    expert,
    macro_mask,
    macro_targets,
    random_policy,
    scripted_low_level,
)

# Start lines close together: fights, kills and ends within a few intervals.
CLOSE = SwarmConfig(n_per_team=3, x_min=-500.0, x_max=500.0, max_steps=60)
POLICY = random_policy(salt=7)


class Counting:
    """The scripted low level, counting its calls and keeping the macros it was given."""

    def __init__(self):
        self.calls = 0
        self.macros = []

    def __call__(self, cfg, state, macro, targets, x, low_mask):
        self.calls += 1
        self.macros.append(macro.copy())
        return scripted_low_level(cfg, state, macro, targets, x, low_mask)


def test_decisions_every_interval_and_rewards_summed_like_a_hand_stepped_batch():
    e, interval, seed = 24, 4, 3
    mb = MacroBatch(CLOSE, num_envs=e, seed=seed, interval=interval)
    ref = SwarmBatch(CLOSE, num_envs=e, seed=seed, autoreset=False)
    view = mb.reset()
    ref.reset()
    any_done = False
    for _ in range(20):
        macros = POLICY(CLOSE, view.swarm, view.macro_mask)
        low = Counting()
        t0 = mb.state.t.copy()
        out = mb.step(macros, low)
        assert low.calls == interval
        assert all(np.array_equal(m, macros) for m in low.macros)  # held for the whole interval
        # The same interval by hand.
        reward = np.zeros((e, 3), np.float32)
        steps = np.zeros(e, np.int32)
        done = np.zeros(e, bool)
        for _ in range(interval):
            active = ref.state.t < CLOSE.max_steps
            active &= ref.state.alive[:, :3].any(1) & ref.state.alive[:, 3:].any(1)
            a = scripted_low_level(CLOSE, ref.state, macros, macro_targets(CLOSE, ref.state))
            o = ref.step(a)
            reward += o.reward
            steps += active
            done |= o.done
        assert np.array_equal(out.reward, reward)
        assert np.array_equal(out.steps, steps) and np.array_equal(out.done, done)
        assert np.array_equal(out.length, ref.state.t) and np.array_equal(out.outcome, o.outcome)
        assert np.array_equal(out.final.swarm.pos, ref.state.pos)
        assert np.array_equal(out.final.obs, o.final.obs)
        assert np.array_equal(out.steps[~done], np.full((~done).sum(), interval))
        assert np.array_equal(out.final.swarm.t[~done], t0[~done] + interval)
        any_done |= done.any()
        if done.any():
            ref.reset(done)
        assert np.array_equal(out.view.obs, mb.observe().obs)
        assert np.array_equal(mb.state.pos, ref.state.pos) and np.array_equal(mb.state.episode, ref.state.episode)
        view = out.view
    assert any_done


@pytest.mark.parametrize("autoreset", [True, False])
def test_episode_ending_mid_interval(autoreset):
    cfg = CLOSE.replace(max_steps=7, x_min=-1500.0, x_max=1500.0)  # nothing can die in 7 steps
    mb = MacroBatch(cfg, num_envs=5, seed=0, interval=5, autoreset=autoreset)
    mb.reset()
    cruise = np.zeros((5, 3), np.int64)
    first = mb.step(cruise, scripted_low_level)
    assert first.steps.tolist() == [5] * 5 and not first.done.any()
    seen = []
    second = mb.step(cruise, scripted_low_level, on_step=seen.append)
    assert second.steps.tolist() == [2] * 5
    assert second.done.all() and second.truncated.all() and (second.outcome == 0).all()
    assert second.length.tolist() == [7] * 5 and (second.final.swarm.t == 7).all()
    assert len(seen) == 2  # every arena finished: the interval stops
    assert [s.active.all() for s in seen] == [True, True]
    if autoreset:
        assert (second.view.swarm.t == 0).all() and (second.view.swarm.episode == 1).all()
        third = mb.step(cruise, scripted_low_level)
        assert third.steps.tolist() == [5] * 5
    else:
        assert (second.view.swarm.t == 7).all()
        frozen = mb.state.pos.copy()
        third = mb.step(cruise, scripted_low_level)
        assert third.steps.tolist() == [0] * 5 and not third.done.any()
        assert (third.reward == 0).all() and (third.intrinsic == 0).all()
        assert np.array_equal(mb.state.pos, frozen)


def test_reward_of_a_partial_interval_counts_only_the_steps_taken():
    """Arenas that end at different steps inside one interval: each arena's sum covers its own
    steps, and restarts happen after the interval."""
    mb = MacroBatch(CLOSE, num_envs=64, seed=11, interval=10)
    view = mb.reset()
    ended = np.zeros(64, bool)
    for _ in range(8):
        lengths_before = mb.state.t.copy()
        out = mb.step(POLICY(CLOSE, view.swarm, view.macro_mask), scripted_low_level)
        assert np.array_equal(out.steps, out.length - lengths_before)
        partial = out.done & (out.steps < 10)
        ended |= partial
        assert (out.view.swarm.t[out.done] == 0).all()
        view = out.view
    assert ended.sum() > 5


def test_unavailable_macro_runs_as_cruise():
    mb = MacroBatch(SwarmConfig(n_per_team=2), num_envs=3, seed=0, interval=2)
    view = mb.reset()
    assert (view.macro_mask[..., CHASE] == 0).all()  # 3000 m apart at the start
    low = Counting()
    out = mb.step(np.full((3, 2), CHASE), low)
    assert out.fallback.all() and (out.macro == CRUISE).all()
    assert all((m == CRUISE).all() for m in low.macros)


def test_validation():
    cfg = SwarmConfig(n_per_team=2)
    mb = MacroBatch(cfg, num_envs=2, seed=0)
    with pytest.raises(RuntimeError):
        mb.step(np.zeros((2, 2), np.int64), scripted_low_level)
    mb.reset()
    for bad in (np.zeros((2, 3), np.int64), np.full((2, 2), 5), np.full((2, 2), -1), np.zeros((2, 2))):
        with pytest.raises(ValueError):
            mb.step(bad, scripted_low_level)

    def fires(cfg, state, macro, *rest):
        return np.full(macro.shape, FIRE_ACTION)

    with pytest.raises(ValueError, match="subset"):
        mb.step(np.zeros((2, 2), np.int64), fires)
    for kw in ({"interval": 0}, {"interval": 2.5}, {"reward_form": "x"}):
        with pytest.raises(ValueError):
            MacroBatch(cfg, **kw)


def test_on_step_sees_every_primitive_step():
    mb = MacroBatch(CLOSE, num_envs=8, seed=5, interval=5, reward_form="delta")
    view = mb.reset()
    for _ in range(6):
        seen = []
        out = mb.step(POLICY(CLOSE, view.swarm, view.macro_mask), scripted_low_level, on_step=seen.append)
        assert [s.k for s in seen] == list(range(5))
        assert np.allclose(sum(s.intrinsic_reward for s in seen), out.intrinsic, atol=1e-6)
        assert np.array_equal(sum(s.out.reward for s in seen), out.reward)
        for a, b in zip(seen, seen[1:]):
            assert np.array_equal(a.next_intrinsic_obs, b.intrinsic_obs)
            assert b.before is a.out.transition.state
        for s in seen:
            assert np.take_along_axis(s.low_mask, s.actions[..., None], 2).all()
        view = out.view


def test_fire_interrupt(make_state):
    cfg = SwarmConfig(n_per_team=1)
    state = make_state(cfg, [[0, 0], [400, 0]], heading_deg=[0, 90])  # blue 400 m dead ahead
    for interrupt, expected in ((False, CHASE), (True, FIRE)):
        mb = MacroBatch(cfg, num_envs=1, seed=0, interval=3, fire_interrupt=interrupt)
        mb.reset()
        mb.sim.state = dataclasses.replace(state, seed=0)
        view = mb.observe()
        assert view.macro_mask[0, 0, FIRE] == 1
        low = Counting()
        out = mb.step(np.array([[CHASE]]), low)
        assert low.macros[0][0, 0] == expected and out.macro[0, 0] == CHASE


@pytest.mark.parametrize("interrupt", [False, True])
@pytest.mark.parametrize("policy", [expert, POLICY])
def test_team_plays_the_episodes_macro_batch_plays(interrupt, policy):
    e, interval = 6, 3
    mb = MacroBatch(CLOSE, num_envs=e, seed=9, interval=interval, autoreset=False, fire_interrupt=interrupt)
    view = mb.reset()
    sim = SwarmBatch(CLOSE, num_envs=e, seed=9, autoreset=False)
    red = sim.reset()
    team = MacroTeam(CLOSE, policy, scripted_low_level, interval=interval, fire_interrupt=interrupt)
    while not (mb.state.t >= CLOSE.max_steps).all() and not view.swarm.t.max() >= 40:
        seen = []
        out = mb.step(policy(CLOSE, view.swarm, view.macro_mask), scripted_low_level, on_step=seen.append)
        for s in seen:
            labels = team.labels(red, sim.state)
            if s.active[0]:  # a finished arena is frozen: its macros do not matter
                assert labels == [MACRO_NAMES[m] for m in s.macro[0]]
            red = sim.step(team(CLOSE, sim.state, 0)).view
            assert np.array_equal(sim.state.pos, s.out.transition.state.pos)
        view = out.view
    assert (mb.state.t > 0).all()


class CountingPolicy:
    def __init__(self, choice):
        self.choice, self.calls = choice, 0

    def __call__(self, cfg, state, mask):
        self.calls += 1
        return np.full(mask.shape[:2], self.choice, np.int64)


def test_team_decides_once_per_arena_time_and_holds_between_decisions():
    sim = SwarmBatch(CLOSE, num_envs=2, seed=4)
    sim.reset()
    chase = CountingPolicy(CHASE)
    team = MacroTeam(CLOSE, chase, scripted_low_level, interval=2)
    first = team.running(sim.state)
    team(CLOSE, sim.state, 0)
    team.running(dataclasses.replace(sim.state))  # another object, the same arena times
    assert chase.calls == 1
    ok = macro_mask(CLOSE, sim.state)[..., CHASE] > 0
    assert np.array_equal(first, np.where(ok, CHASE, CRUISE))  # unavailable -> Cruise
    sim.step(team(CLOSE, sim.state, 0))  # t = 1: hold
    chase.choice = ESCAPE
    assert np.array_equal(team.running(sim.state), first) and chase.calls == 1
    sim.step(team(CLOSE, sim.state, 0))  # t = 2: decide again
    team.running(sim.state)
    assert chase.calls == 2
    with pytest.raises(ValueError, match="side 0"):
        team(CLOSE, sim.state, 1)
    assert team.red_policy().__name__ == team.__name__ == "macro:CountingPolicy"


def test_timing_decides_only_the_due_arenas_with_the_cruise_fallback():
    timing = MacroTiming(CLOSE, interval=3)
    mask = np.ones((2, 3, NUM_MACROS), np.int8)
    mask[0, 1, FIRE] = 0
    chosen = np.full((2, 3), FIRE)
    held = np.full((2, 3), ESCAPE)
    macro, fallback = timing.decide(chosen, mask, held=held, due=np.array([True, False]))
    assert macro.tolist() == [[FIRE, CRUISE, FIRE], [ESCAPE] * 3]
    assert fallback.tolist() == [[False, True, False], [False] * 3]
    with pytest.raises(ValueError, match="interval must be a positive integer"):
        MacroTiming(CLOSE, interval=0)
