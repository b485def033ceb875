"""The blue heuristic and the scripted red references, on hand-built situations."""

from __future__ import annotations

import math

from pipeline.env import SwarmConfig
from pipeline.env.config import FIRE, LEFT, NOOP, RIGHT
from pipeline.env.policies import get_enemy, heuristic, pursuit

CFG = SwarmConfig(n_per_team=1)
OBST = SwarmConfig(n_per_team=1, obstacles=True, n_obstacles=1)
FAR = (3500.0, 3500.0)


def blue_action(make_state, cfg, red_pos, blue_pos, blue_heading_deg, policy=heuristic, **kw):
    s = make_state(cfg, [red_pos, blue_pos], heading_deg=[0.0, blue_heading_deg], **kw)
    return int(policy(cfg, s, 1)[0, 0])


def test_fires_when_a_red_is_in_its_sector(make_state):
    assert blue_action(make_state, CFG, (0.0, 0.0), (500.0, 0.0), 180.0) == FIRE


def test_no_ammo_no_fire(make_state):
    assert blue_action(make_state, CFG, (0.0, 0.0), (500.0, 0.0), 180.0, ammo=0) != FIRE


def test_turns_toward_a_red_within_attack_range(make_state):
    # red 500 m away, 90 deg to blue's left (blue heads +x, red is at +y)
    assert blue_action(make_state, CFG, (0.0, 500.0), (0.0, 0.0), 0.0) == LEFT
    assert blue_action(make_state, CFG, (0.0, -500.0), (0.0, 0.0), 0.0) == RIGHT


def test_beyond_attack_range_it_flies_to_the_red_start_line(make_state):
    # a red 1000 m to blue's left is ignored by the heuristic (R = 600 m) ...
    home = (CFG.x_min, 0.0)
    blue = (home[0] + 1000.0, 0.0)
    assert blue_action(make_state, CFG, (blue[0], 1000.0), blue, 180.0) == NOOP
    # ... but the pursuit reference (detection range 2000 m) turns to it
    assert blue_action(make_state, CFG, (blue[0], 1000.0), blue, 180.0, policy=pursuit) == RIGHT


def test_holds_course_within_the_turn_threshold(make_state):
    thr = math.radians(CFG.enemy_turn_threshold_deg)
    red = (300.0 * math.cos(thr * 0.9), 300.0 * math.sin(thr * 0.9))
    assert blue_action(make_state, CFG, red, (0.0, 0.0), 0.0) in (NOOP, FIRE)


def test_swerves_away_from_an_obstacle_ahead(make_state):
    # blue flies home (-x) straight at a disc slightly off its course: within 3 steps it would
    # be inside R_o + R_u, so it turns away from the disc's centre.
    for centre_y, expected in ((50.0, LEFT), (-50.0, RIGHT)):  # heading -x: +y is on the right
        obstacles = [[-350.0, centre_y, 300.0]]
        assert blue_action(make_state, OBST, FAR, (0.0, 0.0), 180.0, obstacles=obstacles) == expected
    far_away = [[-350.0, 3000.0, 300.0]]
    assert blue_action(make_state, OBST, FAR, (0.0, 0.0), 180.0, obstacles=far_away) == NOOP


def test_a_turn_that_would_bend_into_an_obstacle_is_refused(make_state):
    # Heading +x with home behind it, blue would turn left; a disc on its left makes the moves
    # after that turn crash, so it turns right, although straight ahead is clear.
    assert blue_action(make_state, OBST, FAR, (0.0, -60.0), 0.0, obstacles=[[60.0, 3000.0, 300.0]]) == LEFT
    assert blue_action(make_state, OBST, FAR, (0.0, -60.0), 0.0, obstacles=[[60.0, 250.0, 300.0]]) == RIGHT


def test_registry_holds_the_scripted_policies():
    for name in ("heuristic", "pursuit", "idle", "random"):
        assert callable(get_enemy(name))
