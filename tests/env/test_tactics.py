"""The opponent panel's tactics (pipeline.env.tactics): valid, deterministic, as documented."""

from __future__ import annotations

import numpy as np
import pytest

from pipeline.env import SwarmBatch, SwarmConfig
from pipeline.env.config import ACCEL, FIRE, LEFT, NOOP, NUM_ACTIONS, RIGHT
from pipeline.env.policies import get_enemy, heuristic, pursuit
from pipeline.env.tactics import evade, flank, flank_steps, hold, swarm

TACTICS = {"evade": evade, "flank": flank, "hold": hold, "swarm": swarm}
CFG1 = SwarmConfig(n_per_team=1)
CFG3 = SwarmConfig(n_per_team=3)
OBST = SwarmConfig(n_per_team=1, obstacles=True, n_obstacles=1)
FAR = (-3500.0, 3500.0)  # a red beyond D of everything the tests place


def states_of_a_fight(cfg: SwarmConfig, steps: int = 60, arenas: int = 6, seed: int = 40_000) -> list:
    """The states of episodes of red pursuit against `cfg.enemy`, from the start lines on."""
    sim = SwarmBatch(cfg, num_envs=arenas, seed=seed, autoreset=False)
    sim.reset()
    states = []
    for _ in range(steps):
        assert sim.state is not None
        states.append(sim.state)
        sim.step(pursuit(cfg, sim.state, 0))
    return states


def share_differing(cfg: SwarmConfig, tactic, other, states: list) -> float:
    """The share of alive blue UAVs' steps in which `tactic` and `other` choose differently."""
    n = cfg.n_per_team
    return float(np.mean([(tactic(cfg, s, 1) != other(cfg, s, 1))[s.alive[:, n:]].mean() for s in states]))


@pytest.mark.parametrize("name", sorted(TACTICS))
def test_registered_and_usable_as_the_enemy(name):
    assert get_enemy(name) is TACTICS[name]
    assert SwarmBatch(SwarmConfig(n_per_team=3, enemy=name), num_envs=2, seed=1).reset().obs.shape[:2] == (2, 3)


@pytest.mark.parametrize("n", [3, 10])
@pytest.mark.parametrize("obstacles", [False, True])
def test_valid_actions_for_either_side(n, obstacles):
    cfg = SwarmConfig(n_per_team=n, obstacles=obstacles)
    for state in states_of_a_fight(cfg, steps=60, arenas=4)[::15]:  # blue flies the heuristic here
        for name, tactic in TACTICS.items():
            for side in (0, 1):
                a = tactic(cfg, state, side)
                assert a.shape == (4, n) and np.issubdtype(a.dtype, np.integer), name
                assert ((a >= 0) & (a < NUM_ACTIONS)).all(), name
                assert np.array_equal(a, tactic(cfg, state, side)), f"{name} is not a function of the state"


@pytest.mark.parametrize("name", sorted(TACTICS))
def test_episodes_are_deterministic(name):
    cfg = SwarmConfig(n_per_team=3, obstacles=True, enemy=name)

    def episode():
        sim = SwarmBatch(cfg, num_envs=4, seed=40_003, autoreset=False)
        sim.reset()
        for _ in range(40):
            sim.step(pursuit(cfg, sim.state, 0))
        return sim.state.pos.copy(), sim.state.alive.copy()

    (p1, a1), (p2, a2) = episode(), episode()
    assert np.array_equal(p1, p2) and np.array_equal(a1, a2)


@pytest.mark.parametrize("name", sorted(TACTICS))
def test_differs_from_the_heuristic_and_pursuit(name):
    cfg = SwarmConfig(n_per_team=10 if name == "swarm" else 3, enemy=name)  # swarm focuses at scale
    states = states_of_a_fight(cfg, steps=100)
    for other in (heuristic, pursuit):
        share = share_differing(cfg, TACTICS[name], other, states)
        assert share > 0.05, f"{name} acts like {other.__name__} in {1 - share:.0%} of the blue UAVs' steps"


# ---- evade --------------------------------------------------------------------------------


def test_evade_runs_from_a_sector_it_cannot_answer(make_state):
    # Blue heads +x; a red 500 m behind it on one side, nose on it. Blue turns its tail to the
    # red; the heuristic would turn toward the red instead.
    for red, red_heading, expected in (((-400.0, -300.0), 36.87, LEFT), ((-400.0, 300.0), -36.87, RIGHT)):
        s = make_state(CFG1, [red, (0.0, 0.0)], heading_deg=[red_heading, 0.0])
        assert evade(CFG1, s, 1)[0, 0] == expected
        assert heuristic(CFG1, s, 1)[0, 0] == {LEFT: RIGHT, RIGHT: LEFT}[expected]
    # Tail already to it, blue runs at full speed; out of its reach (1.5 R), blue turns in on it.
    s = make_state(CFG1, [(-500.0, 0.0), (0.0, 0.0)], heading_deg=[0.0, 0.0])
    assert evade(CFG1, s, 1)[0, 0] == ACCEL
    s = make_state(CFG1, [(-1000.0, -50.0), (0.0, 0.0)], heading_deg=[0.0, 0.0])
    assert evade(CFG1, s, 1)[0, 0] == pursuit(CFG1, s, 1)[0, 0] == RIGHT


def test_evade_fights_a_nose_to_nose_duel_and_strikes_a_turned_away_enemy(make_state):
    s = make_state(CFG1, [(-700.0, 0.0), (0.0, 0.0)], heading_deg=[0.0, 180.0])  # noses on each other
    assert evade(CFG1, s, 1)[0, 0] in (LEFT, RIGHT)  # beyond R: it runs
    s = make_state(CFG1, [(-500.0, 0.0), (0.0, 0.0)], heading_deg=[0.0, 180.0])  # inside R: it fires
    assert evade(CFG1, s, 1)[0, 0] == FIRE
    s = make_state(CFG1, [(-500.0, 0.0), (0.0, 0.0)], heading_deg=[180.0, 90.0])  # red flies away
    assert evade(CFG1, s, 1)[0, 0] == LEFT


# ---- flank --------------------------------------------------------------------------------


def wing_spread(cfg: SwarmConfig, enemy: str, red_action: int, steps: int) -> np.ndarray:
    """[steps] mean y of blue's upper wing minus its lower wing, red flying `red_action`."""
    n = cfg.n_per_team
    sim = SwarmBatch(SwarmConfig(n_per_team=n, enemy=enemy), num_envs=4, seed=40_000 + n, autoreset=False)
    sim.reset()
    upper = np.arange(n) >= n / 2
    spread = []
    for _ in range(steps):
        y = sim.state.pos[:, n:, 1]
        spread.append((y[:, upper].mean(1) - y[:, ~upper].mean(1)).mean())
        sim.step(np.full((4, n), red_action))
    return np.array(spread)


@pytest.mark.parametrize("n", [3, 10])
def test_flank_wings_diverge_then_converge(n):
    cfg = SwarmConfig(n_per_team=n)
    t_wide = int(flank_steps(cfg))
    spread = wing_spread(cfg, "flank", NOOP, t_wide + 60)  # reds fly straight at the blue line
    gap = cfg.x_max - cfg.x_min
    assert spread[t_wide] > 0.8 * gap > spread[0] + 1000  # the wings stand half the gap out
    assert spread[-1] < 0.5 * spread[t_wide]  # and close in on the reds
    assert wing_spread(cfg, "heuristic", NOOP, t_wide).max() < spread[0] + 300


# ---- hold ---------------------------------------------------------------------------------


@pytest.mark.parametrize("n", [3, 10])
def test_hold_circles_home_while_no_enemy_comes_within_d(n):
    cfg = SwarmConfig(n_per_team=n, enemy="hold")
    sim = SwarmBatch(cfg, num_envs=4, seed=40_000 + n, autoreset=False)
    sim.reset()
    home = np.array([cfg.x_max, 0.0])
    radius = []
    for _ in range(150):
        sim.step(np.full((4, n), LEFT))  # reds circle on their own line, 3000 m away
        radius.append(np.linalg.norm(sim.state.pos[:, n:] - home, axis=-1))
    radius = np.array(radius)  # [150, 4, n]
    assert radius.max() < cfg.attack_range + (n - 1) * cfg.dy / 2 + 100  # never far beyond the start line
    settled = radius[40:]  # once on the circle of radius R, every blue stays on it
    assert cfg.attack_range - 50 < settled.min() and settled.max() < cfg.attack_range + 100
    assert sim.state.alive.all()


def test_hold_engages_only_enemies_inside_the_guarded_zone(make_state):
    # Blue on its circle south of home, on the tangent (+x); a red 1600 m south of it.
    blue = (CFG1.x_max, -CFG1.attack_range)
    outside = make_state(CFG1, [(blue[0], -2200.0), blue], heading_deg=[90.0, 0.0])  # 2200 m from home
    assert hold(CFG1, outside, 1)[0, 0] == NOOP
    assert pursuit(CFG1, outside, 1)[0, 0] == RIGHT
    inside = make_state(CFG1, [(blue[0], -1900.0), blue], heading_deg=[90.0, 0.0])  # 1900 m from home
    assert hold(CFG1, inside, 1)[0, 0] == RIGHT


# ---- swarm --------------------------------------------------------------------------------


def test_swarm_focuses_on_the_enemy_nearest_its_centroid(make_state):
    # Blue centroid (0, 100): red 0 is nearest it, but red 1 is nearest blue 0.
    reds = [(-1000.0, 1000.0), (-1200.0, -1200.0), (-3500.0, 0.0)]
    blues = [(0.0, -600.0), (0.0, 300.0), (0.0, 600.0)]
    s = make_state(CFG3, reds + blues, heading_deg=[0.0] * 3 + [180.0] * 3)
    assert (swarm(CFG3, s, 1)[0] == RIGHT).all()
    assert pursuit(CFG3, s, 1)[0, 0] == LEFT
    dead = make_state(CFG3, reds + blues, heading_deg=[0.0] * 3 + [180.0] * 3, alive=[0, 1, 1, 1, 1, 1])
    assert swarm(CFG3, dead, 1)[0, 0] == LEFT  # red 0 is gone: red 1 is the one now


# ---- obstacles ----------------------------------------------------------------------------


@pytest.mark.parametrize("name", sorted(TACTICS))
def test_swerves_from_an_obstacle_on_its_course(make_state, name):
    # Each flies straight (toward the red line, or for hold toward home) at a disc slightly
    # off its course, and turns away from the disc's centre, as pursue does.
    heading, ahead = (0.0, 350.0) if name == "hold" else (180.0, -350.0)
    t = int(flank_steps(OBST)) + 1
    for centre_y, away in ((50.0, LEFT), (-50.0, RIGHT)):
        if name == "hold":  # heading +x, a centre above is on its left
            away = {LEFT: RIGHT, RIGHT: LEFT}[away]
        s = make_state(OBST, [FAR, (0.0, 0.0)], heading_deg=[0.0, heading], obstacles=[[ahead, centre_y, 300.0]], t=t)
        assert TACTICS[name](OBST, s, 1)[0, 0] == away
    s = make_state(OBST, [FAR, (0.0, 0.0)], heading_deg=[0.0, heading], obstacles=[[ahead, 3000.0, 300.0]], t=t)
    assert TACTICS[name](OBST, s, 1)[0, 0] == NOOP
