"""Two hand-written formations against the panel at 3v3 (issue 23): does a short rule that
plays for the numbers beat the opponents the robust swarms stall on?

Table R25 says no red team of the panel beats `pursuit`, `hold` or `swarm` much more than half
the time, and its prose that beating them takes a tactic that wins the numbers before the
range. Two such tactics, each a few lines over the panel's own helpers (pure functions of the
state, firing whenever an enemy is in the sector, as every panel member does), on a small grid:

- `wedge`: the middle UAV leads and draws the enemy's fire (every enemy shoots its nearest
  target in the sector), the two wings trail it by `behind` m, `out` m to either side, slowed to
  the minimum speed, so each wing shoots at a different enemy; every UAV turns on its nearest
  enemy once that one is within `engage` m.
- `bait`: one UAV flies at the enemy and, once it has found one, runs from it at `keep` m (the
  enemy's range plus a margin); the others fly back toward their own line until the nearest
  enemy is within `hook` m of the bait, then turn on their nearest at full speed.

Each configuration flies red against each tactical member, 400 episodes on stream 40,003 (the
panel's reference episodes, scripted_matchups.py's), beside the mirror of `pursuit` (the best
panel red against `pursuit`). No training: about two minutes.

Writes results/studies/scripted_formations.csv: tactic, params, blue, episodes, seed, win_rate,
draw_rate, loss_rate.

    .venv/bin/python results/studies/scripted_formations.py [--budget tiny]
"""

from __future__ import annotations

import itertools

import _common as c
import numpy as np
import pandas as pd

from pipeline.env import SwarmConfig
from pipeline.env.config import ACCEL, DECEL, NOOP
from pipeline.env.policies import bearing_to_point, fire_and_swerve, get_enemy, home_of_enemy, sides, steer
from pipeline.env.rollout import play_team
from pipeline.env.state import wrap_angle
from pipeline.env.tactics import nearest_enemy
from stages.robust import PANEL

SCALE, EPISODES = 3, 400
SEED = 40_000 + SCALE
WEDGE = {"behind": (0, 200, 400), "out": (300, 600), "engage": (900, 1500, 2000)}
BAIT = {"keep": (650, 750, 900), "hook": (1000, 1500, 2000)}


def wedge(behind: float, out: float, engage: float):
    def team(cfg: SwarmConfig, state, side: int) -> np.ndarray:
        own, _ = sides(cfg, side)
        n = cfg.n_per_team
        lead = (n - 1) // 2
        slot = np.arange(n) - lead
        wing = slot != 0
        ahead = 1.0 if side == 0 else -1.0
        x = state.pos[:, own][:, lead, 0, None] + ahead * (400 - behind * wing)  # [E, n]
        y = np.broadcast_to(np.sign(slot) * out, x.shape)
        gap = np.stack([x, y], -1) - state.pos[:, own]
        station = wrap_angle(np.arctan2(gap[..., 1], gap[..., 0]) - state.heading[:, own])
        near = nearest_enemy(cfg, state, side)
        engaged = near.dist < engage
        actions = steer(cfg, np.where(engaged, near.bearing, station))
        actions = np.where((actions == NOOP) & ~engaged & wing, DECEL, actions)
        return fire_and_swerve(cfg, state, side, actions)

    return team


def bait(keep: float, hook: float):
    def team(cfg: SwarmConfig, state, side: int) -> np.ndarray:
        own, _ = sides(cfg, side)
        near = nearest_enemy(cfg, state, side)
        found = near.dist < cfg.detect_range
        away = wrap_angle(near.bearing + np.pi)
        lure = steer(cfg, np.where(found, away, bearing_to_point(state, own, home_of_enemy(cfg, side))))
        lure = np.where((lure == NOOP) & found & (near.dist < keep), ACCEL, lure)
        lure = np.where((lure == NOOP) & found & (near.dist > keep + 100), DECEL, lure)
        hooked = near.dist[:, :1] < hook  # the bait is slot 0
        back = bearing_to_point(state, own, home_of_enemy(cfg, 1 - side))
        strike = hooked | (near.dist < cfg.attack_range)
        rest = steer(cfg, np.where(strike, near.bearing, np.where(found, away, back)))
        rest = np.where((rest == NOOP) & hooked, ACCEL, rest)
        slot = np.arange(cfg.n_per_team)
        return fire_and_swerve(cfg, state, side, np.where(slot == 0, lure, rest))

    return team


def grid(space: dict[str, tuple]) -> list[dict[str, float]]:
    return [dict(zip(space, values)) for values in itertools.product(*space.values())]


def main() -> None:
    args = c.arguments("scripted_formations", __doc__)
    episodes = args.b.calibration_episodes or EPISODES
    teams = [("pursuit", {}, get_enemy("pursuit"))]
    teams += [("wedge", p, wedge(**p)) for p in grid(WEDGE)]
    teams += [("bait", p, bait(**p)) for p in grid(BAIT)]
    rows = []
    for tactic, params, team in teams:
        for blue in PANEL:
            r = play_team(SwarmConfig(n_per_team=SCALE, enemy=blue), team, episodes, SEED)
            rows.append(
                {
                    "tactic": tactic,
                    "params": " ".join(f"{k}={v}" for k, v in params.items()),
                    "blue": blue,
                    "episodes": episodes,
                    "seed": SEED,
                    **{k: r[k] for k in ("win_rate", "draw_rate", "loss_rate")},
                }
            )
    c.write_table(args, pd.DataFrame(rows))


if __name__ == "__main__":
    main()
