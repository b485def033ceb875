"""`SwarmBatch`: E arenas stepped at once, seen from the red team (DESIGN.md section 9)."""

from __future__ import annotations

from dataclasses import dataclass, fields

import numpy as np

from pipeline.env.config import NUM_ACTIONS, SwarmConfig
from pipeline.env.dynamics import Transition, initial_state, restart, transition
from pipeline.env.observe import RedView, red_view
from pipeline.env.policies import get_enemy
from pipeline.env.state import SwarmState, select_arenas


@dataclass(frozen=True)
class StepOut:
    """The result of one `SwarmBatch.step`. Per-arena fields are [E]; per-red-UAV [E, n]."""

    view: RedView | None  # inputs for the next action (restarted arenas show their new episode)
    final: RedView | None  # the state the step reached, before any restart (for bootstrapping)
    reward: np.ndarray  # [E, n] f32 extrinsic reward of each red UAV
    done: np.ndarray  # [E] bool, episode ended with this step
    truncated: np.ndarray  # [E] bool, ended at the time limit with both teams standing
    outcome: np.ndarray  # [E] i8 +1 red win, 0 draw, -1 red loss (where done)
    red_lost: np.ndarray  # [E] i32 red UAVs destroyed in the episode so far
    blue_lost: np.ndarray  # [E] i32
    length: np.ndarray  # [E] i32 steps of the episode so far
    transition: Transition  # both teams' events (shots, hits, crashes) for recorders


class SwarmBatch:
    """The batched simulator. Arena e's k-th episode depends only on (seed, e, k).

    `first_arena` numbers the arenas first_arena .. first_arena + num_envs - 1, so any arena of
    a large batch can be replayed alone (or a set of evaluation episodes split over workers).
    """

    def __init__(
        self, cfg: SwarmConfig, num_envs: int = 1, seed: int = 0, autoreset: bool = True, first_arena: int = 0
    ):
        if not isinstance(cfg, SwarmConfig):
            raise TypeError(f"cfg must be a SwarmConfig, got {type(cfg).__name__}")
        if isinstance(num_envs, bool) or not isinstance(num_envs, (int, np.integer)) or num_envs < 1:
            raise ValueError(f"num_envs must be a positive integer, got {num_envs!r}")
        if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
            raise ValueError(f"seed must be a non-negative integer, got {seed!r}")
        if isinstance(first_arena, bool) or not isinstance(first_arena, (int, np.integer)) or first_arena < 0:
            raise ValueError(f"first_arena must be a non-negative integer, got {first_arena!r}")
        self.cfg = cfg
        self.num_envs = int(num_envs)
        self.seed = int(seed)
        self.autoreset = autoreset
        self.enemy = get_enemy(cfg.enemy, cfg)
        self.arenas = int(first_arena) + np.arange(self.num_envs)
        self.state: SwarmState | None = None

    def reset(self, mask: np.ndarray | None = None) -> RedView:
        """Start every arena at episode 0, or, with a [E] bool `mask`, the next episode of those."""
        if mask is None or self.state is None:
            self.state = initial_state(self.cfg, self.seed, self.arenas, np.zeros(self.num_envs, np.int64))
        else:
            mask = np.asarray(mask, bool)
            if mask.shape != (self.num_envs,):
                raise ValueError(f"reset mask must have shape ({self.num_envs},), got {mask.shape}")
            self.state = restart(self.cfg, self.state, mask)
        return red_view(self.cfg, self.state)

    def step(self, actions: np.ndarray, observe: bool = True) -> StepOut:
        """Red actions [E, n] in 0..5; blue acts by `cfg.enemy`.

        With `observe=False` the red view is not built (`view` and `final` are None): a caller
        that reads only `self.state` between decisions, like the macro runner, skips the
        step's most expensive part.
        """
        if self.state is None:
            raise RuntimeError("SwarmBatch.step called before reset")
        red = self._check_actions(actions, "actions")
        blue = self._check_actions(self.enemy(self.cfg, self.state, 1), f"enemy policy {self.cfg.enemy!r}")
        tr = transition(self.cfg, self.state, np.concatenate([red, blue], axis=1))
        self.state = tr.state
        final = view = red_view(self.cfg, tr.state) if observe else None
        if self.autoreset and tr.done.any():
            self.state = restart(self.cfg, tr.state, tr.done)
            if observe:
                assert final is not None  # built above when observing
                view = _rows_replaced(final, red_view_rows(self.cfg, self.state, tr.done), tr.done)
        n = self.cfg.n_per_team
        return StepOut(
            view=view,
            final=final,
            reward=tr.reward[:, :n],
            done=tr.done,
            truncated=tr.truncated,
            outcome=tr.outcome,
            red_lost=tr.red_lost,
            blue_lost=tr.blue_lost,
            length=tr.state.t,
            transition=tr,
        )

    def _check_actions(self, actions, what: str) -> np.ndarray:
        return check_choices(actions, (self.num_envs, self.cfg.n_per_team), NUM_ACTIONS, what)

    def snapshot(self, arena: int = 0) -> dict:
        """The whole arena, both teams, red first (DESIGN.md section 9)."""
        if self.state is None:
            raise RuntimeError("SwarmBatch.snapshot called before reset")
        s = self.state
        return {
            "team": np.repeat(np.array([0, 1], np.int8), self.cfg.n_per_team),
            "pos": s.pos[arena].copy(),
            "heading": s.heading[arena].copy(),
            "speed": s.speed[arena].copy(),
            "alive": s.alive[arena].copy(),
            "ammo": s.ammo[arena].copy(),
            "obstacles": s.obstacles[arena].copy(),
            "t": int(s.t[arena]),
        }


def check_choices(values, shape: tuple[int, int], count: int, what: str) -> np.ndarray:
    """Integer choices [arenas, UAVs of a team] in 0..count-1 as int64, or one clear error."""
    a = np.asarray(values)
    if a.shape != shape:
        raise ValueError(f"{what} must have shape {shape} (arenas, UAVs of a team), got {a.shape}")
    if a.dtype.kind not in "iu":
        raise ValueError(f"{what} must be integers, got dtype {a.dtype}")
    if a.size and (a.min() < 0 or a.max() >= count):
        raise ValueError(f"{what} must be in 0..{count - 1}, got values in {a.min()}..{a.max()}")
    return a.astype(np.int64, copy=False)


def red_view_rows(cfg: SwarmConfig, state: SwarmState, mask: np.ndarray) -> RedView:
    """The red view of only the arenas in `mask`, computed on that subset."""
    return red_view(cfg, select_arenas(state, np.flatnonzero(mask)))


def _rows_replaced(base: RedView, rows: RedView, mask: np.ndarray) -> RedView:
    out = {}
    for f in fields(base):
        arr = getattr(base, f.name)
        if arr is not None:
            arr = arr.copy()
            arr[mask] = getattr(rows, f.name)
        out[f.name] = arr
    return RedView(**out)
