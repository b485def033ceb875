"""SwarmBatch: determinism across batch sizes and seeds, autoreset, input validation, the
enemy registry (DESIGN.md section 9)."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from pipeline.core.errors import ConfigError
from pipeline.core.fields import bounds_of
from pipeline.env import SwarmBatch, SwarmConfig, get_enemy, register_enemy
from pipeline.env.config import FIRE, LEFT, NOOP
from pipeline.env.dynamics import initial_state
from pipeline.env.observe import red_view

VIEW_FIELDS = ("obs", "state", "action_mask", "alive")
STATE_FIELDS = ("pos", "heading", "speed", "alive", "ammo", "obstacles", "t", "episode")
EVENT_FIELDS = ("reward", "fired", "hit", "shot_down", "crashed")

# Start lines close together so that fights, kills and restarts happen within a few dozen steps.
CLOSE = SwarmConfig(n_per_team=3, x_min=-500.0, x_max=500.0, max_steps=30)
CLOSE_OBST = SwarmConfig(n_per_team=2, x_min=-900.0, x_max=900.0, max_steps=40, obstacles=True, obstacle_x_margin=300.0)


def trajectory(cfg, num_envs, seed, actions, arenas):
    """Everything arenas `arenas` report and hold over a run, as lists of arrays."""
    sim = SwarmBatch(cfg, num_envs=num_envs, seed=seed)
    first = sim.reset()
    rec = [("reset", name, getattr(first, name)[arenas]) for name in VIEW_FIELDS]
    for k, a in enumerate(actions):
        out = sim.step(a[:num_envs])
        for view in ("view", "final"):
            rec += [(k, view, name, getattr(getattr(out, view), name)[arenas]) for name in VIEW_FIELDS]
        rec += [
            (k, name, getattr(out, name)[arenas])
            for name in ("reward", "done", "truncated", "outcome", "red_lost", "blue_lost", "length")
        ]
        rec += [(k, "tr", name, getattr(out.transition, name)[arenas]) for name in EVENT_FIELDS]
        rec += [(k, "state", name, getattr(sim.state, name)[arenas]) for name in STATE_FIELDS]
    return rec


def assert_same(a, b):
    assert len(a) == len(b)
    for x, y in zip(a, b):
        assert x[:-1] == y[:-1]
        assert x[-1].dtype == y[-1].dtype and np.array_equal(x[-1], y[-1]), x[:-1]


def random_actions(steps, num_envs, n, seed=1):
    return np.random.default_rng(seed).integers(0, 6, (steps, num_envs, n))


# ---- determinism ------------------------------------------------------------------------------


@pytest.mark.parametrize(
    "cfg",
    [CLOSE, CLOSE_OBST, CLOSE.replace(enemy="random"), CLOSE.replace(state_mode="concat", p_kill=0.8)],
    ids=["heuristic", "obstacles", "random-enemy", "concat"],
)
def test_arena_trajectories_do_not_depend_on_the_batch_size(cfg):
    steps = 100
    acts = random_actions(steps, 64, cfg.n_per_team)
    arenas = np.array([0, 5])
    small = trajectory(cfg, 8, 7, acts, arenas)
    big = trajectory(cfg, 64, 7, acts, arenas)
    assert_same(small, big)
    # the run was not trivial: episodes ended and UAVs were destroyed
    dones = [x[-1] for x in big if x[1] == "done"]
    lost = [x[-1] for x in big if x[1] in ("red_lost", "blue_lost")]
    assert np.sum(dones) >= 4 and np.max(lost) >= 1


def test_same_seed_same_run_different_seed_different_run():
    acts = random_actions(40, 6, 3)
    a = trajectory(CLOSE, 6, 3, acts, np.arange(6))
    assert_same(a, trajectory(CLOSE, 6, 3, acts, np.arange(6)))
    c = trajectory(CLOSE, 6, 4, acts, np.arange(6))
    assert not np.array_equal(a[0][-1], c[0][-1])  # different starts
    pos_a = [x[-1] for x in a if len(x) == 4 and x[1:3] == ("state", "pos")]
    pos_c = [x[-1] for x in c if len(x) == 4 and x[1:3] == ("state", "pos")]
    assert len(pos_a) == 40
    assert not any(np.array_equal(p, q) for p, q in zip(pos_a, pos_c))


def test_arenas_of_one_batch_differ_and_reset_repeats_episode_zero():
    sim = SwarmBatch(SwarmConfig(n_per_team=3, obstacles=True), num_envs=4, seed=0)
    v0 = sim.reset()
    s0 = sim.state
    for e in range(1, 4):
        assert not np.array_equal(s0.pos[0], s0.pos[e])
        assert not np.array_equal(s0.obstacles[0], s0.obstacles[e])
    sim.step(np.zeros((4, 3), np.int64))
    v1 = sim.reset()
    for name in VIEW_FIELDS:
        assert np.array_equal(getattr(v0, name), getattr(v1, name))
    assert (sim.state.episode == 0).all() and (sim.state.t == 0).all()


def test_seed_is_the_only_source_of_randomness():
    a = SwarmBatch(CLOSE, num_envs=3, seed=123)
    a.reset()
    b = SwarmBatch(CLOSE, num_envs=3, seed=123)
    np.random.seed(999)  # the global generators play no part
    b.reset()
    for name in STATE_FIELDS:
        assert np.array_equal(getattr(a.state, name), getattr(b.state, name))


# ---- autoreset --------------------------------------------------------------------------------


def test_time_limit_restarts_every_arena():
    cfg = SwarmConfig(n_per_team=2, max_steps=3, enemy="idle")
    sim = SwarmBatch(cfg, num_envs=3, seed=5)
    sim.reset()
    for _ in range(2):
        out = sim.step(np.zeros((3, 2), np.int64))
        assert not out.done.any()
    out = sim.step(np.zeros((3, 2), np.int64))
    assert out.done.all() and out.truncated.all() and out.length.tolist() == [3, 3, 3]
    assert (sim.state.episode == 1).all() and (sim.state.t == 0).all()
    assert (out.final.obs[..., 7] == 1.0).all()  # t / T of the terminal view
    assert (out.view.obs[..., 7] == 0.0).all()  # the new episode's first view
    fresh = red_view(cfg, initial_state(cfg, 5, np.arange(3), np.ones(3, np.int64)))
    for name in VIEW_FIELDS:
        assert np.array_equal(getattr(out.view, name), getattr(fresh, name))
    # the new episode is not a replay of the first one
    first = red_view(cfg, initial_state(cfg, 5, np.arange(3), np.zeros(3, np.int64)))
    assert not np.array_equal(out.view.obs, first.obs)


def test_only_finished_arenas_restart():
    cfg = SwarmConfig(n_per_team=2, max_steps=50, enemy="idle")
    sim = SwarmBatch(cfg, num_envs=3, seed=9)
    sim.reset()
    sim.state = dataclasses.replace(sim.state, t=np.array([49, 10, 49], np.int32))
    out = sim.step(np.zeros((3, 2), np.int64))
    assert out.done.tolist() == [True, False, True]
    assert out.length.tolist() == [50, 11, 50]
    assert sim.state.episode.tolist() == [1, 0, 1] and sim.state.t.tolist() == [0, 11, 0]
    for name in VIEW_FIELDS:  # a running arena: view == final
        assert np.array_equal(getattr(out.view, name)[1], getattr(out.final, name)[1])
    fresh = red_view(cfg, initial_state(cfg, 9, np.array([0, 2]), np.ones(2, np.int64)))
    for name in VIEW_FIELDS:
        assert np.array_equal(getattr(out.view, name)[[0, 2]], getattr(fresh, name))
    assert not np.array_equal(out.view.obs[0], out.final.obs[0])
    # and the next episode ends at T again, with episode index 2
    for _ in range(50):
        out = sim.step(np.zeros((3, 2), np.int64))
    assert sim.state.episode.tolist() == [2, 1, 2]


def test_wipe_out_restarts_and_reports_the_terminal_step(make_state, batch_with):
    cfg = SwarmConfig(n_per_team=1, p_kill=1.0, enemy="idle")
    s = make_state(
        cfg,
        np.array([[(0.0, 0.0), (300.0, 0.0)], [(0.0, 0.0), (3000.0, 0.0)]]),
        heading=[0.0, 0.0],
        t=[17, 17],
        episode=[4, 0],
    )
    sim = batch_with(cfg, s, seed=2)
    out = sim.step(np.array([[FIRE], [NOOP]]))
    assert out.done.tolist() == [True, False] and not out.truncated.any()
    assert out.outcome[0] == 1 and out.blue_lost.tolist() == [1, 0] and out.length.tolist() == [18, 18]
    assert out.reward[:, 0].tolist() == [4.0, 0.0]
    assert out.final.alive[0].tolist() == [True] and not out.transition.state.alive[0, 1]
    assert out.transition.hit[0, 0] and out.transition.shot_down[0, 1]
    assert sim.state.episode.tolist() == [5, 0] and sim.state.alive[0].all()
    fresh = red_view(cfg, initial_state(cfg, 2, np.array([0]), np.array([5])))
    assert np.array_equal(out.view.obs[0], fresh.obs[0])


def test_reset_with_a_mask_starts_the_next_episode_of_those_arenas():
    sim = SwarmBatch(CLOSE, num_envs=3, seed=0)
    sim.reset()
    sim.step(np.zeros((3, 3), np.int64))
    before = sim.state
    sim.reset(np.array([False, True, False]))
    assert sim.state.episode.tolist() == [0, 1, 0] and sim.state.t.tolist() == [1, 0, 1]
    assert np.array_equal(sim.state.pos[[0, 2]], before.pos[[0, 2]])
    with pytest.raises(ValueError, match="reset mask must have shape"):
        sim.reset(np.array([True, False]))


def test_without_autoreset_a_finished_arena_stands_still():
    cfg = SwarmConfig(n_per_team=2, max_steps=4, enemy="random")
    sim = SwarmBatch(cfg, num_envs=2, seed=0, autoreset=False)
    sim.reset()
    for _ in range(4):
        out = sim.step(np.full((2, 2), LEFT))
    assert out.done.all()
    frozen = sim.state
    for _ in range(3):
        out = sim.step(np.full((2, 2), FIRE))
        assert not out.done.any() and (out.reward == 0).all() and not out.transition.fired.any()
        assert out.length.tolist() == [4, 4]
    for name in STATE_FIELDS:
        assert np.array_equal(getattr(sim.state, name), getattr(frozen, name)), name


# ---- bad input --------------------------------------------------------------------------------


def test_unknown_config_field_is_named():
    with pytest.raises(ValueError, match="unknown SwarmConfig field.*n_per_tem"):
        SwarmConfig.from_dict({"n_per_tem": 3})
    with pytest.raises(TypeError, match="n_per_tem"):
        SwarmConfig(n_per_tem=3)
    with pytest.raises(ConfigError, match=r"unknown SwarmConfig field\(s\): bogus \(known: n_per_team, "):
        SwarmConfig(bogus=1)
    with pytest.raises(ValueError, match="bogus"):
        SwarmConfig().replace(bogus=1)


@pytest.mark.parametrize(
    "changes, pattern",
    [
        ({"n_per_team": -1}, r"SwarmConfig.n_per_team must be in \[1, 1000\], got -1"),
        ({"n_per_team": 0}, r"n_per_team must be in \[1, 1000\]"),
        ({"ammo": -1}, r"ammo must be in \[0, 100000\], got -1"),
        ({"n_per_team": 2.5}, r"n_per_team must be an integer"),
        ({"speed_min": 40.0, "speed_max": 40.0}, r"speed range is empty: speed_min=40.0 >= speed_max=40.0"),
        ({"speed_min": 45.0, "speed_max": 40.0}, r"speed range is empty"),
        ({"speed_init": 50.0}, r"speed_init"),
        ({"p_kill": 1.5}, r"p_kill must be in \[0, 1\]"),
        ({"p_kill": "0.5"}, r"p_kill must be a number, got '0.5'"),
        ({"max_steps": 0}, r"max_steps must be in \[1, 100000\]"),
        ({"attack_range": -600.0}, r"attack_range must be in \(0, 1e\+06\]"),
        ({"detect_range": float("nan")}, r"detect_range must be a finite number"),
        ({"state_mode": "global"}, r"state_mode must be one of"),
        ({"obstacles": 1}, r"obstacles must be a bool"),
        ({"dt": 1e308}, r"SwarmConfig.dt must be in \(0, 10\], got 1e\+308"),
        ({"n_obstacles": 10**6}, r"n_obstacles must be in \[0, 100\], got 1000000"),
        ({"n_per_team": 1001}, r"n_per_team must be in \[1, 1000\]"),
        ({"enemy": 3}, r"enemy must be a string"),
        ({"enemy": "nobody"}, r"enemy='nobody' is not a registered enemy policy"),
    ],
)
def test_bad_config_values_are_named(changes, pattern):
    with pytest.raises(ConfigError, match=pattern) as err:
        SwarmConfig(**changes)
    assert isinstance(err.value, TypeError) and isinstance(err.value, ValueError)
    with pytest.raises(ValueError, match=pattern):
        SwarmConfig.from_dict(changes)


def test_every_numeric_field_declares_its_bounds_and_they_admit_100_vs_100():
    for f in dataclasses.fields(SwarmConfig):
        if f.type in ("int", "float"):
            assert bounds_of(SwarmConfig, f.name) is not None, f.name
    cfg = SwarmConfig(n_per_team=100, obstacles=True, dy=30.0)
    sim = SwarmBatch(cfg, num_envs=2, seed=0)
    view = sim.reset()
    out = sim.step(np.zeros((2, 100), np.int64))
    assert view.obs.shape[:2] == (2, 100) and np.isfinite(out.view.obs).all()


def test_numpy_scalars_in_a_config_become_python_numbers():
    """A config grid built with np.arange or read from pandas gives the same config as one
    written by hand."""
    cfg = SwarmConfig(n_per_team=np.int64(3), attack_range=np.float32(600.0))
    assert cfg == SwarmConfig(n_per_team=3, attack_range=600.0)
    assert type(cfg.n_per_team) is int and type(cfg.attack_range) is float
    with pytest.raises(ValueError, match="n_per_team must be an integer"):
        SwarmConfig(n_per_team=np.float64(3.0))


def test_bad_batch_arguments():
    with pytest.raises(TypeError, match="SwarmConfig"):
        SwarmBatch({"n_per_team": 3})
    with pytest.raises(ValueError, match="num_envs"):
        SwarmBatch(SwarmConfig(), num_envs=0)
    with pytest.raises(ValueError, match="seed"):
        SwarmBatch(SwarmConfig(), seed=-1)
    with pytest.raises(RuntimeError, match="before reset"):
        SwarmBatch(SwarmConfig()).step(np.zeros((1, 3), np.int64))


@pytest.mark.parametrize(
    "actions, pattern",
    [
        (np.zeros((4, 2), np.int64), r"actions must have shape \(4, 3\).*got \(4, 2\)"),
        (np.zeros((3, 3), np.int64), r"actions must have shape \(4, 3\)"),
        (np.zeros(12, np.int64), r"actions must have shape"),
        (np.zeros((4, 3, 1), np.int64), r"actions must have shape"),
        (np.zeros((4, 3), np.float64), r"actions must be integers, got dtype float64"),
        (np.full((4, 3), 1.0, np.float32), r"actions must be integers"),
        (np.zeros((4, 3), bool), r"actions must be integers"),
        (np.full((4, 3), 6), r"actions must be in 0\.\.5"),
        (np.array([[0, 1, 2], [3, 4, 5], [0, -1, 0], [0, 0, 0]]), r"actions must be in 0\.\.5"),
    ],
)
def test_bad_actions_raise_one_clear_error(actions, pattern):
    sim = SwarmBatch(SwarmConfig(n_per_team=3), num_envs=4, seed=0)
    sim.reset()
    before = sim.state
    with pytest.raises(ValueError, match=pattern):
        sim.step(actions)
    assert sim.state is before  # nothing happened


def test_valid_action_forms_are_accepted():
    sim = SwarmBatch(SwarmConfig(n_per_team=2), num_envs=2, seed=0)
    sim.reset()
    sim.step([[0, 1], [2, 3]])  # nested lists of ints
    sim.step(np.array([[4, 5], [0, 0]], np.int8))
    sim.step(np.array([[1, 1], [1, 1]], np.uint8))


def test_masked_fire_is_a_wasted_shot_not_an_error():
    sim = SwarmBatch(SwarmConfig(n_per_team=3), num_envs=2, seed=0)
    view = sim.reset()
    assert (view.action_mask[..., FIRE] == 0).all()  # nobody in range at the start
    out = sim.step(np.full((2, 3), FIRE))
    assert out.transition.fired[:, :3].all() and not out.transition.hit.any()
    assert (sim.state.ammo[:, :3] == 9).all()


def test_actions_of_dead_red_uavs_are_ignored(make_state, batch_with):
    cfg = SwarmConfig(n_per_team=2, enemy="idle")
    s = make_state(cfg, [(0.0, 0.0), (0.0, 500.0), (3000.0, 0.0), (3000.0, 500.0)], alive=[False, True, True, True])
    sim = batch_with(cfg, s)
    out = sim.step(np.array([[FIRE, NOOP]]))
    assert not out.transition.fired[0, 0] and sim.state.ammo[0, 0] == 10
    assert sim.state.pos[0, 0].tolist() == [0.0, 0.0]


# ---- the enemy registry -----------------------------------------------------------------------


def test_a_registered_enemy_is_used(enemy_registry):
    calls = []

    def always_left(cfg, state, side):
        calls.append((side, state.num_envs))
        return np.full((state.num_envs, cfg.n_per_team), LEFT)

    register_enemy("_test_always_left", always_left)
    assert get_enemy("_test_always_left") is always_left
    cfg = SwarmConfig(n_per_team=2, enemy="_test_always_left")
    sim = SwarmBatch(cfg, num_envs=3, seed=0)
    sim.reset()
    h0 = sim.state.heading.copy()
    sim.step(np.zeros((3, 2), np.int64))
    turned = (sim.state.heading - h0 + math.pi) % (2 * math.pi) - math.pi
    assert turned[:, 2:] == pytest.approx(np.full((3, 2), math.radians(30)), abs=1e-9)
    assert turned[:, :2] == pytest.approx(np.zeros((3, 2)), abs=1e-9)
    assert calls == [(1, 3)]


def test_register_enemy_as_a_decorator(enemy_registry):
    @register_enemy("_test_fire_always")
    def fire_always(cfg, state, side):
        return np.full((state.num_envs, cfg.n_per_team), FIRE)

    sim = SwarmBatch(SwarmConfig(n_per_team=1, enemy="_test_fire_always"), num_envs=2, seed=0)
    sim.reset()
    out = sim.step(np.zeros((2, 1), np.int64))
    assert out.transition.fired[:, 1].all() and not out.transition.fired[:, 0].any()


def test_unknown_enemy_is_a_clear_error():
    with pytest.raises(ValueError, match="enemy='no_such_enemy' is not a registered enemy policy.*heuristic"):
        SwarmBatch(SwarmConfig(enemy="no_such_enemy"))
    with pytest.raises(ValueError, match="no_such_enemy"):
        get_enemy("no_such_enemy")


@pytest.mark.parametrize(
    "bad",
    [
        pytest.param(lambda cfg, s: np.full((s.num_envs, cfg.n_per_team), 7), id="action-7"),
        pytest.param(lambda cfg, s: np.full((s.num_envs, cfg.n_per_team), -1), id="action-minus-1"),
        pytest.param(lambda cfg, s: np.zeros((s.num_envs, cfg.n_per_team + 1), np.int64), id="wrong-shape"),
        pytest.param(lambda cfg, s: np.full((s.num_envs, cfg.n_per_team), 1.7), id="float"),
    ],
)
def test_bad_enemy_actions_raise_a_clear_error(enemy_registry, bad):
    register_enemy("_test_bad", lambda cfg, state, side: bad(cfg, state))
    sim = SwarmBatch(SwarmConfig(n_per_team=2, enemy="_test_bad"), num_envs=2, seed=0)
    sim.reset()
    with pytest.raises(ValueError, match="_test_bad"):
        sim.step(np.zeros((2, 2), np.int64))


def test_random_enemy_follows_the_batch_seed():
    """The "random" enemy draws from the arena's own stream: another seed, other actions; the
    same seed and arena, the same actions whatever the batch size."""
    cfg = SwarmConfig(enemy="random")
    a = SwarmBatch(cfg, num_envs=4, seed=0)
    a.reset()
    b = SwarmBatch(cfg, num_envs=4, seed=1)
    b.reset()
    policy = get_enemy("random")
    assert not np.array_equal(policy(cfg, a.state, 1), policy(cfg, b.state, 1))
    c = SwarmBatch(cfg, num_envs=2, seed=0, first_arena=2)
    c.reset()
    assert np.array_equal(policy(cfg, a.state, 1)[2:], policy(cfg, c.state, 1))


def test_step_without_observing_moves_the_same_state():
    cfg = SwarmConfig(n_per_team=3, obstacles=True)
    a, b = SwarmBatch(cfg, num_envs=4, seed=3), SwarmBatch(cfg, num_envs=4, seed=3)
    a.reset(), b.reset()
    acts = np.random.default_rng(0).integers(0, 6, (60, 4, 3))
    for k in range(60):
        oa, ob = a.step(acts[k]), b.step(acts[k], observe=False)
        assert ob.view is None and ob.final is None
        assert np.array_equal(oa.reward, ob.reward) and np.array_equal(oa.done, ob.done)
    assert np.array_equal(a.state.pos, b.state.pos) and np.array_equal(a.state.episode, b.state.episode)
