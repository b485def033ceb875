"""A scripted low level: one human rule per macro, flying inside that macro's primitive subset.

This is the reference "skill" the learned low level is compared with, and the low level the
macro-level reference policies are calibrated over. Every rule turns with the enemy's own
steering (`pipeline.env.policies.steer`: turn when the bearing error exceeds
cfg.enemy_turn_threshold_deg, else hold the course):

- Cruise: toward the destination, at constant speed.
- Chase: toward the target UAV; on course, accelerate (close in on a 30 m/s enemy).
- Support: toward the endangered ally; on course, accelerate.
- Escape: turn to put the threat dead astern; on course, accelerate. No threat: hold the course
  and accelerate.
- Fire: fire when an enemy is in the attack sector and ammo is left; else turn toward the
  nearest detected enemy (toward the destination when none).
- All: when the course meets an obstacle within cfg.enemy_lookahead_steps (the enemy's test),
  or the nearest obstacle's edge is within NEAR_STEPS steps of flight and ahead of the beam,
  turn away from that obstacle's side (the enemy always turns left). The swerve wins over
  firing, as in the enemy heuristic. The enemy's test alone lets a UAV creep along an edge
  (swerve, turn back toward its target, swerve, ...) into the obstacle: with it the expert lost
  0.11 / 0.19 / 0.73 red UAVs per episode to crashes at 3v3 / 5v5 / 10v10 (always-left: 0.17 /
  0.27 / 0.90), with the near-field rule none (300 episodes per scale, seed 1).

A macro whose target is missing (possible mid-interval: the target died or left detection
range) flies as Cruise does. Dead UAVs no-op. The result always lies inside
`SUBSETS[macro]` and the simulator's action mask.
"""

from __future__ import annotations

import numpy as np

from pipeline.env.config import ACCEL, LEFT, NOOP, RIGHT, SwarmConfig
from pipeline.env.config import FIRE as FIRE_ACTION
from pipeline.env.observe import action_mask
from pipeline.env.policies import steer, would_hit_obstacle
from pipeline.env.state import SwarmState, wrap_angle
from pipeline.hierarchy.macros import CHASE, ESCAPE, FIRE, SUBSETS, SUPPORT, Targets, can_fire, target_point

NEAR_STEPS = 5  # [ours] the near-field swerve band, in steps of flight at the current speed


def _bearing_to(state: SwarmState, n: int, point: np.ndarray) -> np.ndarray:
    """[E, n] bearing of points [E, n, 2] off each red UAV's heading, rad."""
    d = point - state.pos[:, :n]
    return wrap_angle(np.arctan2(d[..., 1], d[..., 0]) - state.heading[:, :n])


def obstacle_swerve(cfg: SwarmConfig, state: SwarmState) -> np.ndarray:
    """[E, n] i64: LEFT/RIGHT away from the nearest obstacle where the course meets an obstacle
    within the lookahead, or where the nearest obstacle's edge is closer than NEAR_STEPS steps of
    flight and its centre lies ahead (|bearing| < 90 deg); -1 elsewhere."""
    n = cfg.n_per_team
    hit = would_hit_obstacle(cfg, state, slice(0, n))
    if state.obstacles.shape[1] == 0:
        return np.full(hit.shape, -1, np.int64)
    clearance = state.geometry.obstacle_clearance[:, :n]
    j = np.argmin(clearance, axis=2)[..., None]
    near = np.take_along_axis(clearance, j, 2)[..., 0] < NEAR_STEPS * state.speed[:, :n] * cfg.dt
    centre = np.take_along_axis(state.obstacles[:, None, :, :2], j[..., None], 2)[:, :, 0]
    side = _bearing_to(state, n, centre)  # > 0: obstacle on the left
    swerve = hit | (near & (np.abs(side) < np.pi / 2))
    return np.where(swerve, np.where(side > 0, RIGHT, LEFT), -1).astype(np.int64)


def scripted_low_level(
    cfg: SwarmConfig,
    state: SwarmState,
    macro: np.ndarray,
    targets: Targets,
    intrinsic_obs: np.ndarray | None = None,
    low_mask: np.ndarray | None = None,
) -> np.ndarray:
    """[E, n] i64 primitive actions for macros [E, n] (module docstring).

    Fits `MacroBatch.step`'s low-level signature; `intrinsic_obs` is unused, and `low_mask`
    [E, n, 6], when given, is respected (an action outside it becomes its first allowed one).
    """
    n = cfg.n_per_team
    macro = np.asarray(macro, np.int64)
    point, present = target_point(state, targets, macro)
    to_dest = _bearing_to(state, n, targets.destination)
    to_target = np.where(present, _bearing_to(state, n, point), to_dest)

    # Fire's fallback course: the nearest detected enemy.
    fire_course = np.where(targets.chase >= 0, _bearing_to(state, n, _uav_pos(state, targets.chase)), to_dest)
    away = wrap_angle(to_target + np.pi)
    course = np.select([macro == ESCAPE, macro == FIRE], [np.where(present, away, 0.0), fire_course], to_target)
    actions = steer(cfg, course)
    hurry = (((macro == CHASE) | (macro == SUPPORT)) & present) | (macro == ESCAPE)
    actions = np.where(hurry & (actions == NOOP), ACCEL, actions)
    actions = np.where((macro == FIRE) & can_fire(cfg, state), FIRE_ACTION, actions)
    swerve = obstacle_swerve(cfg, state)
    actions = np.where(swerve >= 0, swerve, actions)
    actions = np.where(state.alive[:, :n], actions, NOOP)

    allowed = _allowed(cfg, state, macro, low_mask)
    ok = np.take_along_axis(allowed, actions[..., None], 2)[..., 0] > 0
    return np.where(ok, actions, np.argmax(allowed, axis=2)).astype(np.int64)


def _allowed(cfg: SwarmConfig, state: SwarmState, macro: np.ndarray, low_mask: np.ndarray | None) -> np.ndarray:
    """[E, n, 6] the macro's subset AND the simulator's action mask AND `low_mask` when given."""
    allowed = SUBSETS[macro] & action_mask(cfg, state)
    return allowed if low_mask is None else allowed & np.asarray(low_mask, np.int8)


def _uav_pos(state: SwarmState, uav: np.ndarray) -> np.ndarray:
    """[E, n, 2] position of UAVs uav [E, n] (index -1 reads UAV 0: mask it)."""
    return np.take_along_axis(state.pos, np.maximum(uav, 0)[..., None], axis=1)


def with_obstacle_guard(low_level):
    """`low_level` with the obstacle swerve of the rules above on top: wherever `obstacle_swerve`
    turns and the low-level mask allows that turn, the turn replaces the low level's action
    (`HierarchyConfig.obstacle_guard`). Same signature as the low level it wraps."""

    def guarded(
        cfg: SwarmConfig,
        state: SwarmState,
        macro: np.ndarray,
        targets: Targets,
        intrinsic_obs: np.ndarray | None = None,
        low_mask: np.ndarray | None = None,
        **options,
    ) -> np.ndarray:
        actions = np.asarray(low_level(cfg, state, macro, targets, intrinsic_obs, low_mask, **options), np.int64)
        swerve = obstacle_swerve(cfg, state)
        allowed = _allowed(cfg, state, np.asarray(macro, np.int64), low_mask)
        ok = (swerve >= 0) & (np.take_along_axis(allowed, np.maximum(swerve, 0)[..., None], 2)[..., 0] > 0)
        return np.where(ok, swerve, actions)

    guarded.__name__ = f"{getattr(low_level, '__name__', 'low_level')}+obstacle_guard"
    return guarded
