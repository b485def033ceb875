"""`play`: every arena of a batch plays one episode to its end; the episodes' statistics.

The one loop behind the greedy evaluation (`pipeline.training.evaluate`), both calibration
tables (scripted teams in `pipeline.env.calibrate`, macro references in
`pipeline.hierarchy.calibrate`), the replays of finished runs (`pipeline.analysis`) and the
episode recorder (`pipeline.record`).

`sim` is duck-typed, so that the simulator does not know the hierarchy built over it:

- a `SwarmBatch`: `reset() -> view`, `step(actions) -> StepOut`;
- with `low_level`, a macro batch (`pipeline.hierarchy.MacroBatch`): `step(macros, low_level,
  on_primitive) -> out` runs one decision interval and calls `on_primitive(p)` at every
  primitive step, `p.out` being the simulator's `StepOut`.

Either way autoreset is off, `sim.cfg.n_per_team` and `sim.num_envs` size the batch, and a
decision's `out` has `view` (the next decision's inputs), `reward` [E, n] (summed over the
interval) and, per arena, `done` (the episode ended within this decision; an arena whose
episode is over stands still and is never done again), `outcome`, `red_lost`, `blue_lost` and
`length` (the episode so far).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Callable

import numpy as np

from pipeline.env.batch import StepOut, SwarmBatch

STATISTICS = (
    "win_rate",
    "draw_rate",
    "loss_rate",
    "mean_return",
    "kills",
    "losses",
    "mean_length",
    "red_crashed",
    "blue_crashed",
)
"""What `play` returns, per episode: rates of red wins, draws and losses; the red team's
summed extrinsic reward divided by n (the per-UAV return); blue and red UAVs destroyed; the
length; red and blue UAVs that flew into an obstacle."""


@dataclass(frozen=True)
class Decision:
    """One decision of every arena, as `on_decision` sees it once the step is taken."""

    view: Any  # the view the choices were made in (RedView, or MacroView)
    live: np.ndarray  # [E, n] bool red UAVs alive in an episode not over before the step
    choices: np.ndarray  # [E, n] what the policy chose (actions, or macros)
    out: Any  # the step's result (StepOut, or MacroStepOut)


def play(
    sim,
    policy: Callable[[Any], np.ndarray],
    on_step: Callable[[StepOut], None] | None = None,
    *,
    on_decision: Callable[[Decision], None] | None = None,
    low_level: Callable | None = None,
) -> dict:
    """Play episode 0 of every arena of `sim` to its end with `policy(view) -> [E, n]`; return
    the episodes' `STATISTICS`. `on_step(out)` sees every primitive step (arenas whose episode
    is over stand still in it), `on_decision(Decision)` every decision."""
    if getattr(sim, "autoreset", False):
        raise ValueError("play needs a batch without autoreset: one episode per arena")
    episodes = _Episodes(sim.num_envs, sim.cfg.n_per_team)

    def primitive(out: StepOut) -> None:
        episodes.count_crashes(out)
        if on_step is not None:
            on_step(out)

    step = _stepper(sim, low_level, primitive)
    view = sim.reset()
    while not episodes.finished.all():
        choices = np.asarray(policy(view))
        out = step(choices)
        if on_decision is not None:
            on_decision(Decision(view, view.alive & ~episodes.finished[:, None], choices, out))
        episodes.add(out)
        view = out.view
    return episodes.statistics()


def _stepper(sim, low_level: Callable | None, primitive: Callable[[StepOut], None]) -> Callable:
    """choices -> one decision's `out`, calling `primitive` with every primitive StepOut."""
    if low_level is None:

        def step(actions: np.ndarray) -> StepOut:
            out = sim.step(actions)
            primitive(out)
            return out

        return step
    return lambda macros: sim.step(macros, low_level, lambda p: primitive(p.out))


class _Episodes:
    """The running statistics of E episodes, one per arena ([E] arrays)."""

    def __init__(self, e: int, n: int):
        self.n = n
        self.finished = np.zeros(e, bool)
        self.ret = np.zeros(e)  # red team's summed reward
        self.outcome = np.zeros(e, np.int8)
        self.kills = np.zeros(e, np.int32)  # blue UAVs destroyed
        self.losses = np.zeros(e, np.int32)  # red UAVs destroyed
        self.length = np.zeros(e, np.int32)
        self.crashed = np.zeros((e, 2), np.int32)  # red, blue

    def count_crashes(self, out: StepOut) -> None:
        crashed, n = out.transition.crashed, self.n  # arenas standing still crash nobody
        self.crashed += np.stack([crashed[:, :n].sum(1), crashed[:, n:].sum(1)], 1)

    def add(self, out) -> None:
        """A decision's `out`: rewards of the unfinished episodes, the ends of those that ended."""
        self.ret += np.where(self.finished, 0.0, out.reward.sum(1))
        new = out.done & ~self.finished
        self.outcome[new], self.kills[new], self.losses[new], self.length[new] = (
            out.outcome[new],
            out.blue_lost[new],
            out.red_lost[new],
            out.length[new],
        )
        self.finished |= out.done

    def statistics(self) -> dict[str, float]:
        return {
            "win_rate": float(np.mean(self.outcome > 0)),
            "draw_rate": float(np.mean(self.outcome == 0)),
            "loss_rate": float(np.mean(self.outcome < 0)),
            "mean_return": float(self.ret.mean() / self.n),
            "kills": float(self.kills.mean()),
            "losses": float(self.losses.mean()),
            "mean_length": float(self.length.mean()),
            "red_crashed": float(self.crashed[:, 0].mean()),
            "blue_crashed": float(self.crashed[:, 1].mean()),
        }


def play_team(cfg, team: Callable, episodes: int, seed: int) -> dict[str, float]:
    """A team policy `team(cfg, state, side)` flying red against `cfg.enemy`, on episode 0 of
    arenas 0..episodes-1 of stream `seed`: `play`'s statistics."""
    sim = SwarmBatch(cfg, num_envs=episodes, seed=seed, autoreset=False)

    def policy(view) -> np.ndarray:
        assert sim.state is not None  # play resets the batch before its first decision
        return team(cfg, sim.state, 0)

    return play(sim, policy)
