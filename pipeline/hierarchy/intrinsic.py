"""The intrinsic observation x_i of the low level (paper sections 3.2 and 4.1; DESIGN.md 5).

x_i is derived from the local observation and the current macro: what the skill needs to fly
its macro, and nothing that grows with the scale. Its size X = `INTRINSIC_DIM` is the same at
3v3, 5v5 and 10v10, so one set of pretrained skills serves every scale.

The macro's *target* is Cruise's destination point, or the UAV the macro aims at
(`pipeline.hierarchy.macros.Targets`); features of a target UAV are zero for a point and for no
target. D = cfg.detect_range; body frame: x ahead, y to the left. A dead UAV's vector is all
zeros (death masking).

| index | name | meaning |
| --- | --- | --- |
| 0 | alive | 1 while I fly |
| 1 | speed | (v - v_min) / (v_max - v_min) |
| 2 | ammo | ammo / cfg.ammo |
| 3-7 | macro_* | one-hot of the current macro (Cruise, Chase, Escape, Fire, Support) |
| 8 | tgt_present | the macro has a target |
| 9 | tgt_x | target ahead of me / D, clipped to +-2 |
| 10 | tgt_y | target to my left / D, clipped to +-2 |
| 11 | tgt_dist | distance to the target / D, clipped to 2 |
| 12 | tgt_cos | cos of the target's bearing off my heading |
| 13 | tgt_sin | sin of that bearing (positive: target to the left) |
| 14 | tgt_in_my_sector | the target UAV is an enemy inside my attack sector |
| 15 | tgt_bearing_to_me | my bearing off the target UAV's heading / pi |
| 16 | me_in_tgt_sector | I am inside the target UAV's attack sector |
| 17 | tgt_rel_cos | cos(target heading - my heading) |
| 18 | tgt_rel_sin | sin(target heading - my heading) |
| 19 | tgt_speed | the target UAV's normalised speed |
| 20 | threatened | some alive enemy has me inside its attack sector |
| 21 | obst_present | an obstacle edge is within D |
| 22 | obst_x | nearest obstacle's centre ahead of me / D |
| 23 | obst_y | nearest obstacle's centre to my left / D |
| 24 | obst_clearance | distance to its edge / D |
| 25 | obst_on_course | my course meets an obstacle within cfg.enemy_lookahead_steps |
| 26 | wall_ahead | distance along my heading to the arena wall / D, clipped to 1 |
"""

from __future__ import annotations

import numpy as np

from pipeline.env.config import SwarmConfig
from pipeline.env.policies import would_hit_obstacle
from pipeline.env.state import SwarmState
from pipeline.hierarchy.macros import NUM_MACROS, Targets, target_point, target_uav

FEATURES = (
    "alive",
    "speed",
    "ammo",
    "macro_cruise",
    "macro_chase",
    "macro_escape",
    "macro_fire",
    "macro_support",
    "tgt_present",
    "tgt_x",
    "tgt_y",
    "tgt_dist",
    "tgt_cos",
    "tgt_sin",
    "tgt_in_my_sector",
    "tgt_bearing_to_me",
    "me_in_tgt_sector",
    "tgt_rel_cos",
    "tgt_rel_sin",
    "tgt_speed",
    "threatened",
    "obst_present",
    "obst_x",
    "obst_y",
    "obst_clearance",
    "obst_on_course",
    "wall_ahead",
)
INTRINSIC_DIM = len(FEATURES)
F = {name: k for k, name in enumerate(FEATURES)}

TARGET_CLIP = 2.0  # target position and distance are clipped at 2 D: beyond that only the
# direction matters (Cruise's destination can be 11 km away)


def wall_distance(cfg: SwarmConfig, pos: np.ndarray, heading: np.ndarray) -> np.ndarray:
    """[...] distance along the heading from pos [..., 2] to the arena's boundary, m."""
    c, s = np.cos(heading), np.sin(heading)
    half = cfg.arena_half
    with np.errstate(divide="ignore", invalid="ignore"):
        tx = np.where(c > 0, (half - pos[..., 0]) / c, np.where(c < 0, (-half - pos[..., 0]) / c, np.inf))
        ty = np.where(s > 0, (half - pos[..., 1]) / s, np.where(s < 0, (-half - pos[..., 1]) / s, np.inf))
    return np.maximum(np.minimum(tx, ty), 0.0)


def intrinsic_observation(cfg: SwarmConfig, state: SwarmState, macro: np.ndarray, targets: Targets) -> np.ndarray:
    """[E, n, INTRINSIC_DIM] f32 (module docstring), for macros [E, n] and their targets."""
    n = cfg.n_per_team
    g = state.geometry
    e = state.pos.shape[0]
    macro = np.asarray(macro, np.int64)
    alive = state.alive[:, :n]
    out = np.zeros((e, n, INTRINSIC_DIM), np.float32)
    inv_d = 1.0 / cfg.detect_range
    h = state.heading[:, :n]
    c, s = np.cos(h), np.sin(h)
    pos = state.pos[:, :n]

    out[..., F["alive"]] = 1.0
    out[..., F["speed"]] = (state.speed[:, :n] - cfg.speed_min) / (cfg.speed_max - cfg.speed_min)
    out[..., F["ammo"]] = state.ammo[:, :n] / max(cfg.ammo, 1)
    out[..., F["macro_cruise"] : F["macro_cruise"] + NUM_MACROS] = np.eye(NUM_MACROS, dtype=np.float32)[macro]

    # The target, point or UAV.
    point, present = target_point(state, targets, macro)
    d = point - pos
    rx = (d[..., 0] * c + d[..., 1] * s) * inv_d
    ry = (d[..., 1] * c - d[..., 0] * s) * inv_d
    dist = np.hypot(rx, ry)
    out[..., F["tgt_present"]] = present
    out[..., F["tgt_x"]] = np.clip(rx, -TARGET_CLIP, TARGET_CLIP)
    out[..., F["tgt_y"]] = np.clip(ry, -TARGET_CLIP, TARGET_CLIP)
    out[..., F["tgt_dist"]] = np.minimum(dist, TARGET_CLIP)
    safe = np.where(dist > 0, dist, 1.0)
    out[..., F["tgt_cos"]] = np.where(present & (dist > 0), rx / safe, 0.0)
    out[..., F["tgt_sin"]] = np.where(present & (dist > 0), ry / safe, 0.0)

    uav = target_uav(targets, macro)
    is_uav = uav >= 0
    k = np.maximum(uav, 0)[..., None]  # [E, n, 1]
    take = lambda a: np.take_along_axis(a, k, axis=2)[..., 0]  # noqa: E731  [E, n, M] -> [E, n]
    mine = g.in_sector[:, :n]  # i's sector holds j
    theirs = np.swapaxes(g.in_sector[:, :, :n], 1, 2)  # j's sector holds i
    out[..., F["tgt_in_my_sector"]] = is_uav & take(mine)
    out[..., F["tgt_bearing_to_me"]] = np.where(is_uav, take(np.swapaxes(g.bearing[:, :, :n], 1, 2)) / np.pi, 0.0)
    out[..., F["me_in_tgt_sector"]] = is_uav & take(theirs)
    th = np.take_along_axis(state.heading, np.maximum(uav, 0), axis=1)
    out[..., F["tgt_rel_cos"]] = np.where(is_uav, np.cos(th - h), 0.0)
    out[..., F["tgt_rel_sin"]] = np.where(is_uav, np.sin(th - h), 0.0)
    tv = np.take_along_axis(state.speed, np.maximum(uav, 0), axis=1)
    out[..., F["tgt_speed"]] = np.where(is_uav, (tv - cfg.speed_min) / (cfg.speed_max - cfg.speed_min), 0.0)
    out[..., F["threatened"]] = theirs.any(axis=2)

    # The nearest obstacle (by clearance), if within detection range.
    if state.obstacles.shape[1]:
        clearance = g.obstacle_clearance[:, :n]  # [E, n, K]
        j = np.argmin(clearance, axis=2)[..., None]
        cl = np.take_along_axis(clearance, j, 2)[..., 0]
        centre = np.take_along_axis(state.obstacles[:, None, :, :2], j[..., None], 2)[:, :, 0]  # [E, n, 2]
        od = centre - pos
        near = cl < cfg.detect_range
        out[..., F["obst_present"]] = near
        out[..., F["obst_x"]] = np.where(near, (od[..., 0] * c + od[..., 1] * s) * inv_d, 0.0)
        out[..., F["obst_y"]] = np.where(near, (od[..., 1] * c - od[..., 0] * s) * inv_d, 0.0)
        out[..., F["obst_clearance"]] = np.where(near, cl * inv_d, 0.0)
        out[..., F["obst_on_course"]] = would_hit_obstacle(cfg, state, slice(0, n))
    out[..., F["wall_ahead"]] = np.minimum(wall_distance(cfg, pos, h) * inv_d, 1.0)
    out[~alive] = 0.0
    return out
