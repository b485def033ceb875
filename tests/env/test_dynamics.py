"""Eq. 1-3 and the rules of DESIGN.md section 3, on hand-built arenas with exact numbers.

UAV indices: red 0..n-1, then blue n..2n-1. Positions in m, headings in rad, speeds in m/s.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from pipeline.env import SwarmBatch, SwarmConfig
from pipeline.env.config import ACCEL, DECEL, FIRE, LEFT, NOOP, RIGHT
from pipeline.env.dynamics import initial_state
from pipeline.env.state import wrap_angle

ONE = SwarmConfig(n_per_team=1)  # red 0, blue 1
ONE_SURE = SwarmConfig(n_per_team=1, p_kill=1.0)
TWO_SURE = SwarmConfig(n_per_team=2, p_kill=1.0)  # red 0, 1; blue 2, 3
THREE_SURE = SwarmConfig(n_per_team=3, p_kill=1.0)
FAR = (3000.0, 3000.0)  # out of everyone's way
D30 = math.radians(30)


def red_moves(make_state, step_state, cfg=ONE, pos=(0.0, 0.0), heading=0.0, speed=30.0, action=NOOP):
    """One step of a lone red UAV (blue parked far away, no-op); returns the transition."""
    s = make_state(cfg, [pos, FAR], heading=[heading, -math.pi], speed=[speed, 30.0])
    return step_state(cfg, s, [action, NOOP])


# ---- eq. 1a: heading ------------------------------------------------------------------------


@pytest.mark.parametrize(
    "start_deg, action, end_deg",
    [
        (0, LEFT, 30),
        (0, RIGHT, -30),
        (45, LEFT, 75),
        (-100, RIGHT, -130),
        (10, NOOP, 10),
        (10, ACCEL, 10),
        (10, DECEL, 10),
        (10, FIRE, 10),
        (170, LEFT, -160),
        (-170, RIGHT, 160),
        (150, LEFT, -180),
        (-150, RIGHT, -180),
    ],
)
def test_turn_changes_heading_by_exactly_30_degrees(make_state, step_state, start_deg, action, end_deg):
    tr = red_moves(make_state, step_state, heading=math.radians(start_deg), action=action)
    h = tr.state.heading[0, 0]
    assert h == pytest.approx(math.radians(end_deg), abs=1e-12)
    assert -math.pi <= h < math.pi
    if action in (LEFT, RIGHT):
        assert tr.state.speed[0, 0] == 30.0  # a turn does not change the speed


def test_twelve_left_turns_come_full_circle(make_state, step_state):
    s = make_state(ONE, [(0.0, 0.0), FAR], heading=[0.3, -math.pi])
    for k in range(1, 13):
        s = step_state(ONE, s, [LEFT, NOOP]).state
        assert -math.pi <= s.heading[0, 0] < math.pi
        err = (s.heading[0, 0] - 0.3 - k * D30 + math.pi) % (2 * math.pi) - math.pi
        assert abs(err) < 1e-9
    assert s.heading[0, 0] == pytest.approx(0.3, abs=1e-9)


def test_heading_stays_below_pi_at_the_rounding_edge(make_state, step_state):
    just_below = np.nextafter(-5 * math.pi / 6, -math.inf)  # a right turn lands 1 ulp below -pi
    assert wrap_angle(np.array([np.nextafter(-math.pi, -math.inf)]))[0] < math.pi
    tr = red_moves(make_state, step_state, heading=just_below, action=RIGHT)
    assert -math.pi <= tr.state.heading[0, 0] < math.pi


# ---- eq. 1b: speed --------------------------------------------------------------------------


@pytest.mark.parametrize(
    "speed, action, new_speed",
    [
        (30.0, ACCEL, 35.0),
        (30.0, DECEL, 25.0),
        (40.0, ACCEL, 40.0),
        (20.0, DECEL, 20.0),
        (38.0, ACCEL, 40.0),
        (22.0, DECEL, 20.0),
        (30.0, NOOP, 30.0),
        (30.0, LEFT, 30.0),
        (30.0, RIGHT, 30.0),
        (30.0, FIRE, 30.0),
    ],
)
def test_speed_change_is_clipped_to_the_speed_range(make_state, step_state, speed, action, new_speed):
    tr = red_moves(make_state, step_state, heading=0.7, speed=speed, action=action)
    assert tr.state.speed[0, 0] == new_speed
    if action in (ACCEL, DECEL):
        assert tr.state.heading[0, 0] == pytest.approx(0.7, abs=1e-12)  # acceleration does not turn


# ---- eq. 1c-d: position from the OLD speed and heading -----------------------------------------


@pytest.mark.parametrize("action", [NOOP, LEFT, RIGHT, ACCEL, DECEL, FIRE])
def test_position_update_uses_old_speed_and_heading(make_state, step_state, action):
    tr = red_moves(make_state, step_state, pos=(100.0, 200.0), heading=0.0, speed=30.0, action=action)
    assert tr.state.pos[0, 0] == pytest.approx([130.0, 200.0], abs=1e-12)


def test_turn_then_straight_moves_along_the_new_heading_next_step(make_state, step_state):
    s = make_state(ONE, [(100.0, 200.0), FAR], heading=[0.0, -math.pi], speed=[30.0, 30.0])
    s = step_state(ONE, s, [LEFT, NOOP]).state  # moves along 0 deg, then faces 30 deg
    assert s.pos[0, 0] == pytest.approx([130.0, 200.0], abs=1e-12)
    s = step_state(ONE, s, [ACCEL, NOOP]).state  # moves along 30 deg at 30 m/s, then 35 m/s
    assert s.pos[0, 0] == pytest.approx([130.0 + 30 * math.cos(D30), 200.0 + 15.0], abs=1e-9)
    assert s.speed[0, 0] == 35.0
    s = step_state(ONE, s, [NOOP, NOOP]).state  # now 35 m/s
    assert s.pos[0, 0] == pytest.approx([130.0 + 65 * math.cos(D30), 200.0 + 32.5], abs=1e-9)


def test_diagonal_move_and_blue_moves_too(make_state, step_state):
    s = make_state(
        ONE, [(0.0, 0.0), (2000.0, -1000.0)], heading=[math.radians(45), math.radians(-90)], speed=[40.0, 20.0]
    )
    s2 = step_state(ONE, s, [LEFT, DECEL]).state
    assert s2.pos[0, 0] == pytest.approx([40 / math.sqrt(2), 40 / math.sqrt(2)], abs=1e-9)
    assert s2.pos[0, 1] == pytest.approx([2000.0, -1020.0], abs=1e-9)
    assert s2.speed[0, 1] == 20.0


def test_arenas_of_a_batch_move_independently(make_state, step_state):
    pos = np.array([[(0.0, 0.0), FAR], [(-50.0, 10.0), FAR], [(7.0, 7.0), FAR]])
    s = make_state(
        ONE,
        pos,
        heading=[[0.0, -math.pi], [math.pi / 2, -math.pi], [-math.pi, 0.0]],
        speed=[[30.0, 30.0], [20.0, 30.0], [40.0, 30.0]],
    )
    tr = step_state(ONE, s, [[ACCEL, NOOP], [DECEL, NOOP], [LEFT, NOOP]])
    assert tr.state.pos[:, 0] == pytest.approx(np.array([[30.0, 0.0], [-50.0, 30.0], [-33.0, 7.0]]), abs=1e-9)
    assert tr.state.speed[:, 0].tolist() == [35.0, 20.0, 40.0]


# ---- arena bounds -------------------------------------------------------------------------------


@pytest.mark.parametrize(
    "pos, heading_deg, speed, expected",
    [
        ((3990.0, 0.0), 0, 30.0, (4000.0, 0.0)),
        ((0.0, -3995.0), -90, 20.0, (0.0, -4000.0)),
        ((-3990.0, 3990.0), 135, 40.0, (-4000.0, 4000.0)),
        ((4000.0, 100.0), 0, 40.0, (4000.0, 100.0)),  # already on the edge: stays on it
    ],
)
def test_position_is_clipped_into_the_arena(make_state, step_state, pos, heading_deg, speed, expected):
    tr = red_moves(make_state, step_state, pos=pos, heading=math.radians(heading_deg), speed=speed)
    assert tr.state.pos[0, 0] == pytest.approx(expected, abs=1e-9)
    assert tr.state.alive[0, 0]  # the wall does not kill
    assert tr.state.heading[0, 0] == pytest.approx(math.radians(heading_deg), abs=1e-12)  # nor turn


def test_edge_sliding_keeps_the_other_coordinate(make_state, step_state):
    tr = red_moves(make_state, step_state, pos=(3999.0, 0.0), heading=math.radians(60), speed=40.0)
    assert tr.state.pos[0, 0] == pytest.approx([4000.0, 40 * math.sin(math.radians(60))], abs=1e-9)


# ---- eq. 2-3: the attack sector -------------------------------------------------------------


def polar(d, bearing_deg):
    return (d * math.cos(math.radians(bearing_deg)), d * math.sin(math.radians(bearing_deg)))


@pytest.mark.parametrize(
    "target, inside",
    [
        (polar(599, 0), True),
        (polar(601, 0), False),
        (polar(600, 0), False),
        (polar(500, 29), True),
        (polar(500, 31), False),
        (polar(500, -29), True),
        (polar(500, -31), False),
        (polar(10, 0), True),
        (polar(300, 180), False),
        (polar(300, 90), False),
        (polar(599, 29.9), True),
    ],
)
def test_attack_sector_boundary(make_state, step_state, target, inside):
    s = make_state(ONE_SURE, [(0.0, 0.0), target], heading=[0.0, 0.0])  # blue faces away
    assert bool(s.geometry.in_sector[0, 0, 1]) is inside
    tr = step_state(ONE_SURE, s, [FIRE, NOOP])
    assert tr.fired[0, 0]
    assert bool(tr.hit[0, 0]) is inside
    assert bool(tr.shot_down[0, 1]) is inside
    assert bool(tr.state.alive[0, 1]) is not inside
    assert tr.state.ammo[0, 0] == ONE_SURE.ammo - 1


def test_attack_sector_follows_the_heading(make_state):
    # red faces +y (90 deg): a blue straight north is inside, one straight east is not.
    s = make_state(ONE, [(100.0, 100.0), (100.0, 600.0)], heading=[math.pi / 2, 0.0])
    assert s.geometry.in_sector[0, 0, 1]
    s = make_state(ONE, [(100.0, 100.0), (600.0, 100.0)], heading=[math.pi / 2, 0.0])
    assert not s.geometry.in_sector[0, 0, 1]


# ---- fire -------------------------------------------------------------------------------------


def test_fire_without_target_spends_ammo(make_state, step_state):
    s = make_state(ONE_SURE, [(0.0, 0.0), FAR], ammo=[10, 10])
    tr = step_state(ONE_SURE, s, [FIRE, NOOP])
    assert tr.fired[0, 0] and not tr.hit[0, 0]
    assert tr.state.ammo[0].tolist() == [9, 10]
    assert tr.state.alive[0].all() and tr.reward[0].tolist() == [0.0, 0.0]


def test_no_shot_without_ammo(make_state, step_state):
    s = make_state(ONE_SURE, [(0.0, 0.0), (300.0, 0.0)], heading=[0.0, 0.0], ammo=[0, 5])
    tr = step_state(ONE_SURE, s, [FIRE, NOOP])
    assert not tr.fired[0, 0] and not tr.hit[0, 0]
    assert tr.state.ammo[0].tolist() == [0, 5]
    assert tr.state.alive[0].all()


def test_last_round_is_fired_then_ammo_stays_zero(make_state, step_state):
    s = make_state(ONE, [(0.0, 0.0), FAR], ammo=[1, 10])
    s = step_state(ONE, s, [FIRE, NOOP]).state
    assert s.ammo[0, 0] == 0
    tr = step_state(ONE, s, [FIRE, NOOP])
    assert not tr.fired[0, 0] and tr.state.ammo[0, 0] == 0


def test_nearest_enemy_in_sector_is_hit(make_state, step_state):
    # blue 3 at 304 m in the sector, blue 4 at 500 m in the sector, blue 5 nearer (250 m) but abeam.
    s = make_state(
        THREE_SURE,
        [(0.0, 0.0), (-3000.0, 0.0), (-3000.0, 2000.0), (500.0, 0.0), (300.0, 50.0), (0.0, 250.0)],
        heading_deg=[0, 0, 0, 0, 0, 0],
    )
    tr = step_state(THREE_SURE, s, [FIRE] + [NOOP] * 5)
    assert tr.shot_down[0].tolist() == [False, False, False, False, True, False]
    assert tr.state.alive[0].tolist() == [True, True, True, True, False, True]
    assert tr.reward[0].tolist() == [1.0, 0.0, 0.0, 0.0, -1.0, 0.0]
    assert tr.blue_lost[0] == 1 and tr.red_lost[0] == 0 and not tr.done[0]


def test_dead_enemy_is_not_a_target(make_state, step_state):
    # blue 2 is nearer but already dead: the shot goes to blue 3.
    s = make_state(
        TWO_SURE,
        [(0.0, 0.0), (-3000.0, 0.0), (200.0, 0.0), (400.0, 0.0)],
        heading_deg=[0, 0, 0, 0],
        alive=[True, True, False, True],
    )
    tr = step_state(TWO_SURE, s, [FIRE, NOOP, NOOP, NOOP])
    assert tr.shot_down[0].tolist() == [False, False, False, True]
    assert tr.done[0] and tr.outcome[0] == 1  # blue wiped out
    assert tr.reward[0].tolist() == [4.0, 3.0, 0.0, -1.0]  # no second -1 for the dead one


def test_an_ally_is_never_a_target(make_state, step_state):
    # red 1 is straight ahead of red 0 at 200 m, blue 2 behind it at 400 m.
    s = make_state(TWO_SURE, [(0.0, 0.0), (200.0, 0.0), (400.0, 0.0), FAR], heading_deg=[0, 0, 0, 180])
    assert not s.geometry.in_sector[0, 0, 1]
    tr = step_state(TWO_SURE, s, [FIRE, NOOP, NOOP, NOOP])
    assert tr.state.alive[0].tolist() == [True, True, False, True]
    # ... and with only the ally in the sector the shot is wasted.
    s = make_state(TWO_SURE, [(0.0, 0.0), (200.0, 0.0), FAR, (-3000.0, -3000.0)], heading_deg=[0, 0, 0, 0])
    tr = step_state(TWO_SURE, s, [FIRE, NOOP, NOOP, NOOP])
    assert tr.fired[0, 0] and not tr.hit[0, 0] and tr.state.alive[0].all()


def test_p_kill_zero_never_kills(make_state, step_state):
    cfg = SwarmConfig(n_per_team=1, p_kill=0.0)
    e = 500
    s = make_state(
        cfg, np.tile(np.array([[(0.0, 0.0), (300.0, 0.0)]]), (e, 1, 1)), heading_deg=[0, 180], t=np.arange(e) % 100
    )
    for _ in range(3):
        tr = step_state(cfg, s, [FIRE, FIRE])
        assert tr.fired.all() and not tr.hit.any() and tr.state.alive.all()
        s = tr.state


def test_shots_are_resolved_simultaneously(make_state, step_state):
    # face to face at 400 m, both fire: both die, each scores +1 and -1, a draw by mutual wipe-out.
    s = make_state(ONE_SURE, [(0.0, 0.0), (400.0, 0.0)], heading_deg=[0, 180])
    tr = step_state(ONE_SURE, s, [FIRE, FIRE])
    assert tr.shot_down[0].tolist() == [True, True]
    assert tr.hit[0].tolist() == [True, True]
    assert not tr.state.alive[0].any()
    assert tr.reward[0].tolist() == [0.0, 0.0]
    assert tr.done[0] and not tr.truncated[0] and tr.outcome[0] == 0


def test_shots_use_pre_move_positions(make_state, step_state):
    # blue 590 m ahead flees faster than red: after the move it would be 610 m away, but the
    # shot is resolved before the move, so it hits.
    s = make_state(ONE_SURE, [(0.0, 0.0), (590.0, 0.0)], heading_deg=[0, 0], speed=[20.0, 40.0])
    tr = step_state(ONE_SURE, s, [FIRE, NOOP])
    assert tr.hit[0, 0] and not tr.state.alive[0, 1]
    assert tr.state.pos[0, 1].tolist() == [590.0, 0.0]  # shot down: it does not move
    # blue 610 m ahead closes in: out of range when the shot is resolved.
    s = make_state(ONE_SURE, [(0.0, 0.0), (610.0, 0.0)], heading_deg=[0, 180], speed=[40.0, 40.0])
    tr = step_state(ONE_SURE, s, [FIRE, NOOP])
    assert tr.fired[0, 0] and not tr.hit[0, 0] and tr.state.alive[0, 1]
    assert tr.state.geometry.in_sector[0, 0, 1]  # now 530 m: next step it can fire


def test_a_uav_shot_down_this_step_still_fires(make_state, step_state):
    # red 0 and blue 2 shoot each other; red 1 shoots blue 3: everyone hit, all simultaneous.
    s = make_state(TWO_SURE, [(0.0, 0.0), (0.0, 1000.0), (300.0, 0.0), (300.0, 1000.0)], heading_deg=[0, 0, 180, 0])
    tr = step_state(TWO_SURE, s, [FIRE, FIRE, FIRE, NOOP])
    assert tr.shot_down[0].tolist() == [True, False, True, True]
    assert tr.red_lost[0] == 1 and tr.blue_lost[0] == 2 and tr.done[0] and tr.outcome[0] == 1
    # red 0: +1 kill, -1 death, +3 win; red 1: +1 +3; blues: -1 each (blue 2 also +1 for its kill)
    assert tr.reward[0].tolist() == [3.0, 4.0, 0.0, -1.0]


def test_two_shooters_on_one_target_share_the_kill(make_state, step_state):
    """Two reds hitting the same blue in the same step share its +1: a kill is worth +1 in all."""
    s = make_state(TWO_SURE, [(0.0, 0.0), (0.0, 100.0), (400.0, 50.0), FAR], heading_deg=[0, 0, 0, 0])
    tr = step_state(TWO_SURE, s, [FIRE, FIRE, NOOP, NOOP])
    assert tr.hit[0].tolist() == [True, True, False, False]
    assert tr.blue_lost[0] == 1
    assert tr.reward[0, :2].tolist() == [0.5, 0.5]
    assert tr.target[0].tolist() == [2, 2, -1, -1]


def test_dead_uav_cannot_fire(make_state, step_state):
    s = make_state(ONE_SURE, [(0.0, 0.0), (300.0, 0.0)], heading_deg=[0, 0], alive=[False, True])
    tr = step_state(ONE_SURE, s, [FIRE, NOOP])
    assert not tr.fired[0, 0] and tr.state.alive[0, 1] and tr.state.ammo[0, 0] == ONE_SURE.ammo


@pytest.mark.parametrize("p_kill", [0.5, 0.2])
def test_kill_probability_statistics(make_state, step_state, p_kill):
    cfg = SwarmConfig(n_per_team=1, p_kill=p_kill)
    e = 4000
    pos = np.tile(np.array([[(0.0, 0.0), (300.0, 0.0)]]), (e, 1, 1))
    hits = []
    for t in (0, 1):  # the same arenas one step later draw afresh
        s = make_state(cfg, pos, heading_deg=[0, 0], t=t)
        tr = step_state(cfg, s, [FIRE, NOOP], seed=11)
        assert tr.fired[:, 0].all()
        hits.append(tr.hit[:, 0])
        rate = tr.hit[:, 0].mean()
        sigma = math.sqrt(p_kill * (1 - p_kill) / e)
        assert abs(rate - p_kill) < 4 * sigma, rate
        assert (tr.shot_down[:, 1] == tr.hit[:, 0]).all()
    both = (hits[0] & hits[1]).mean()  # independent across steps: P(both) = p^2
    assert abs(both - p_kill**2) < 4 * math.sqrt(p_kill**2 * (1 - p_kill**2) / e)


# ---- obstacles --------------------------------------------------------------------------------

OBST = SwarmConfig(n_per_team=2, obstacles=True, n_obstacles=1)
DISC = [[500.0, 0.0, 300.0]]  # crash when closer than 300 + 10 = 310 m to (500, 0)


def crash_step(make_state, step_state, red_x, speed=30.0, cfg=OBST, action=NOOP):
    s = make_state(
        cfg,
        [(red_x, 0.0), (-3000.0, 3000.0), (3000.0, -3000.0), (3000.0, 3000.0)],
        heading_deg=[0, 0, 180, 180],
        speed=speed,
        obstacles=DISC,
    )
    return step_state(cfg, s, [action, NOOP, NOOP, NOOP])


@pytest.mark.parametrize(
    "red_x, crashes",
    [
        (150.0, False),  # ends at 180: 320 m from the centre
        (160.0, False),  # ends at 190: exactly 310 m, the crash needs d < R_o + R_u
        (160.5, True),  # ends at 190.5: 309.5 m
        (170.0, True),  # ends at 200: 300 m, on the rim
        (400.0, True),  # ends inside the disc
    ],
)
def test_crash_into_an_obstacle(make_state, step_state, red_x, crashes):
    tr = crash_step(make_state, step_state, red_x)
    assert bool(tr.crashed[0, 0]) is crashes
    assert bool(tr.state.alive[0, 0]) is not crashes
    assert tr.reward[0, 0] == (-1.0 if crashes else 0.0)
    assert tr.red_lost[0] == int(crashes) and not tr.shot_down[0].any()
    assert tr.state.pos[0, 0, 0] == red_x + 30.0  # it dies where it flew to


def test_crash_is_decided_at_the_new_position(make_state, step_state):
    # 320 m from the centre now, at 40 m/s it would end at 280 m: crashes; decelerating does
    # not help because the position uses the old speed.
    tr = crash_step(make_state, step_state, 180.0, speed=40.0, action=DECEL)
    assert tr.crashed[0, 0]


def test_crashed_blue_counts_as_a_blue_loss(make_state, step_state):
    cfg = OBST.replace(max_steps=10)
    s = make_state(
        cfg,
        [(-3000.0, 3000.0), (-3000.0, -3000.0), (830.0, 0.0), (3000.0, 3000.0)],
        heading_deg=[0, 0, 180, 180],
        obstacles=DISC,
        t=9,
    )
    tr = step_state(cfg, s, [NOOP] * 4)
    assert tr.crashed[0].tolist() == [False, False, True, False]
    assert tr.done[0] and tr.truncated[0] and tr.outcome[0] == 1
    assert tr.reward[0].tolist() == [3.0, 3.0, -1.0, 0.0]


# ---- dead UAVs --------------------------------------------------------------------------------


@pytest.mark.parametrize("action", [NOOP, LEFT, RIGHT, ACCEL, DECEL, FIRE])
def test_dead_uavs_do_not_move(make_state, step_state, action):
    s = make_state(
        TWO_SURE,
        [(10.0, 20.0), (0.0, 1000.0), FAR, (-3000.0, -3000.0)],
        heading_deg=[40, 0, 0, 0],
        speed=[25.0, 30.0, 30.0, 30.0],
        alive=[False, True, True, True],
    )
    for _ in range(3):
        tr = step_state(TWO_SURE, s, [action, NOOP, NOOP, NOOP])
        s = tr.state
        assert s.pos[0, 0].tolist() == [10.0, 20.0]
        assert s.heading[0, 0] == math.radians(40) and s.speed[0, 0] == 25.0
        assert not s.alive[0, 0] and tr.reward[0, 0] == 0.0 and not tr.crashed[0, 0]


# ---- episode end, win rule, rewards ------------------------------------------------------------


def test_time_limit_with_equal_losses_is_a_truncated_draw(make_state, step_state):
    cfg = SwarmConfig(n_per_team=2, max_steps=50)
    s = make_state(
        cfg, [(0.0, 0.0), (0.0, 500.0), (2500.0, 0.0), (2500.0, 500.0)], alive=[True, False, True, False], t=48
    )
    tr = step_state(cfg, s, NOOP)
    assert not tr.done[0] and tr.state.t[0] == 49
    tr = step_state(cfg, tr.state, NOOP)
    assert tr.done[0] and tr.truncated[0] and tr.outcome[0] == 0 and tr.state.t[0] == 50
    assert tr.red_lost[0] == 1 and tr.blue_lost[0] == 1
    assert tr.reward[0].tolist() == [0.0, 0.0, 0.0, 0.0]  # no bonus on a draw


def test_win_at_the_time_limit_pays_every_red_member(make_state, step_state):
    # red 1 died earlier; blue 4 died earlier; red 0 kills blue 3 on the last step:
    # red lost 1, blue lost 2 -> red wins; +3 to red 0, 1 (dead) and 2.
    cfg = THREE_SURE.replace(max_steps=20)
    s = make_state(
        cfg,
        [(0.0, 0.0), (0.0, 1000.0), (0.0, -1000.0), (300.0, 0.0), (3000.0, 1000.0), (3000.0, -1000.0)],
        heading_deg=[0, 0, 0, 0, 180, 180],
        alive=[True, False, True, True, False, True],
        t=19,
    )
    tr = step_state(cfg, s, [FIRE, FIRE, NOOP, NOOP, NOOP, NOOP])
    assert tr.done[0] and tr.truncated[0] and tr.outcome[0] == 1
    assert tr.red_lost[0] == 1 and tr.blue_lost[0] == 2
    assert tr.reward[0, :3].tolist() == [4.0, 3.0, 3.0]
    assert tr.reward[0, 3] == -1.0


def test_loss_at_the_time_limit_pays_no_red_bonus(make_state, step_state):
    cfg = SwarmConfig(n_per_team=2, max_steps=20)
    s = make_state(
        cfg, [(0.0, 0.0), (0.0, 1000.0), (3000.0, 0.0), (3000.0, 1000.0)], alive=[True, False, True, True], t=19
    )
    tr = step_state(cfg, s, NOOP)
    assert tr.done[0] and tr.truncated[0] and tr.outcome[0] == -1
    assert tr.reward[0, :2].tolist() == [0.0, 0.0]


def test_equal_losses_in_the_last_step_is_a_draw(make_state, step_state):
    cfg = TWO_SURE.replace(max_steps=20)
    s = make_state(cfg, [(0.0, 0.0), (0.0, 2000.0), (400.0, 0.0), (-3000.0, -3000.0)], heading_deg=[0, 0, 180, 0], t=19)
    tr = step_state(cfg, s, [FIRE, NOOP, FIRE, NOOP])
    assert tr.done[0] and tr.truncated[0] and tr.outcome[0] == 0
    assert tr.reward[0].tolist() == [0.0, 0.0, 0.0, 0.0]


def test_wiping_out_blue_ends_the_episode_with_a_win(make_state, step_state):
    s = make_state(
        TWO_SURE,
        [(0.0, 0.0), (0.0, 1000.0), (300.0, 0.0), (300.0, 1000.0)],
        heading_deg=[0, 0, 0, 0],
        alive=[True, False, True, True],
        t=10,
    )
    tr = step_state(TWO_SURE, s, [FIRE, NOOP, NOOP, NOOP])
    assert not tr.done[0] and tr.outcome[0] == 0  # 1 - 1 so far, blue still flying
    tr = step_state(TWO_SURE, tr.state, [NOOP, NOOP, NOOP, NOOP])
    assert not tr.done[0]
    s = make_state(
        TWO_SURE,
        [(0.0, 0.0), (0.0, 1000.0), (300.0, 0.0), (300.0, 1000.0)],
        heading_deg=[0, 0, 0, 0],
        alive=[True, True, True, False],
        t=10,
    )
    tr = step_state(TWO_SURE, s, [FIRE, NOOP, NOOP, NOOP])
    assert tr.done[0] and not tr.truncated[0] and tr.outcome[0] == 1 and tr.state.t[0] == 11
    assert tr.reward[0].tolist() == [4.0, 3.0, -1.0, 0.0]


def test_red_wiped_out_is_a_loss(make_state, step_state):
    s = make_state(ONE_SURE, [(0.0, 0.0), (-400.0, 0.0)], heading_deg=[0, 0])  # blue behind red
    tr = step_state(ONE_SURE, s, [NOOP, FIRE])
    assert tr.done[0] and not tr.truncated[0] and tr.outcome[0] == -1
    assert tr.reward[0, 0] == -1.0


def test_episode_runs_to_the_time_limit(make_state):
    cfg = SwarmConfig(n_per_team=3, max_steps=7, enemy="idle")
    sim = SwarmBatch(cfg, num_envs=2, seed=0)
    sim.reset()
    for k in range(1, 8):
        out = sim.step(np.zeros((2, 3), np.int64))
        assert out.length.tolist() == [k, k]
        assert out.done.tolist() == [k == 7] * 2
    assert out.truncated.all() and (out.outcome == 0).all() and (out.reward == 0).all()
    assert (sim.state.t == 0).all() and (sim.state.episode == 1).all()


# ---- the initial lines ------------------------------------------------------------------------


@pytest.mark.parametrize("n", [1, 3, 5, 10])
def test_initial_lines_without_jitter(n):
    cfg = SwarmConfig(n_per_team=n, jitter_pos=0.0, jitter_heading_deg=0.0)
    s = initial_state(cfg, 0, np.arange(3), np.zeros(3, np.int64))
    line = (np.arange(n) - (n - 1) / 2) * 200.0
    for e in range(3):
        assert s.pos[e, :n, 0].tolist() == [-1500.0] * n
        assert s.pos[e, n:, 0].tolist() == [1500.0] * n
        assert s.pos[e, :n, 1].tolist() == line.tolist() == s.pos[e, n:, 1].tolist()
    assert (s.heading[:, :n] == 0.0).all()
    assert np.allclose(np.abs(s.heading[:, n:]), math.pi) and (s.heading < math.pi).all()
    assert (s.speed == 30.0).all() and (s.ammo == 10).all() and s.alive.all()
    assert (s.t == 0).all() and s.obstacles.shape == (3, 0, 3)
    assert abs(line.mean()) < 1e-9  # centred on y = 0


def test_initial_jitter_statistics():
    cfg = SwarmConfig(n_per_team=5)
    e = 2000
    s = initial_state(cfg, 3, np.arange(e), np.zeros(e, np.int64))
    n = cfg.n_per_team
    line = (np.arange(n) - (n - 1) / 2) * cfg.dy
    dx = np.concatenate([s.pos[:, :n, 0] - cfg.x_min, s.pos[:, n:, 0] - cfg.x_max], 1).ravel()
    dy = (s.pos[..., 1] - np.concatenate([line, line])).ravel()
    for d in (dx, dy):  # N(0, 50): 20,000 draws each
        k = d.size
        assert abs(d.mean()) < 4 * 50 / math.sqrt(k)
        assert abs(d.std() - 50) < 4 * 50 / math.sqrt(2 * k)
        assert abs(np.mean(np.abs(d) < 50) - 0.6827) < 0.02
    dh = np.degrees(wrap_angle(s.heading - np.concatenate([np.zeros(n), np.full(n, math.pi)]))).ravel()
    assert np.abs(dh).max() <= 10.0 + 1e-9
    assert dh.min() < -9.5 and dh.max() > 9.5  # fills +-10 deg
    assert abs(dh.mean()) < 4 * (20 / math.sqrt(12)) / math.sqrt(dh.size)
    # the red line heads +x, the blue line -x
    assert (np.cos(s.heading[:, :n]) > 0.98).all() and (np.cos(s.heading[:, n:]) < -0.98).all()
    # arenas differ from each other, and episodes of one arena differ
    assert not np.array_equal(s.pos[0], s.pos[1])
    s1 = initial_state(cfg, 3, np.arange(2), np.ones(2, np.int64))
    assert not np.array_equal(s.pos[0], s1.pos[0])


def test_obstacles_are_placed_in_their_box():
    cfg = SwarmConfig(n_per_team=5, obstacles=True)
    e = 2000
    s = initial_state(cfg, 0, np.arange(e), np.zeros(e, np.int64))
    assert s.obstacles.shape == (e, 2, 3)
    ox, oy, r = s.obstacles[..., 0], s.obstacles[..., 1], s.obstacles[..., 2]
    assert (r == 300.0).all()
    assert (ox >= -900.0).all() and (ox <= 900.0).all() and (np.abs(oy) <= 2000.0).all()
    assert ox.min() < -800 and ox.max() > 800 and oy.min() < -1800 and oy.max() > 1800
    # clear of the un-jittered start points by more than the crash distance
    n = cfg.n_per_team
    line = (np.arange(n) - (n - 1) / 2) * cfg.dy
    starts = np.array([(cfg.x_min, y) for y in line] + [(cfg.x_max, y) for y in line])
    d = np.hypot(
        s.obstacles[:, None, :, 0] - starts[None, :, None, 0], s.obstacles[:, None, :, 1] - starts[None, :, None, 1]
    )
    assert d.min() >= 400.0 > 310.0
    assert (s.obstacles[0] != s.obstacles[1]).any()


def test_no_uav_starts_inside_an_obstacle():
    cfg = SwarmConfig(n_per_team=10, obstacles=True)
    e = 4000
    s = initial_state(cfg, 0, np.arange(e), np.zeros(e, np.int64))
    bad = np.flatnonzero((s.geometry.obstacle_clearance <= cfg.uav_radius).any(axis=(1, 2)))
    assert bad.size == 0, f"{bad.size} of {e} arenas start with a UAV in a crash zone, e.g. arena {bad[:5]}"
