"""`MacroBatch`: the hierarchy's clock. The high level picks a macro per red UAV every
`interval` primitive steps; the low level acts every step inside that macro's subset
(paper section 4.1, Algorithm 1 lines 6-13). `MacroTiming` is the one implementation of when
a macro is chosen and what runs (interval, Cruise fallback, fire interrupt); `MacroTeam` flies
a macro policy as a primitive team policy `fn(cfg, state, side)` on that same timing, for code
that steps a `SwarmBatch` itself (the recorder).

    sim = MacroBatch(cfg, num_envs=256, seed=0, interval=5)
    view = sim.reset()                                   # MacroView: obs, state, macro_mask, ...
    out = sim.step(macros, scripted_low_level)           # macros [E, n] in 0..4
    out.reward       # [E, n] extrinsic reward summed over the interval (Algorithm 1 line 13)
    out.final        # MacroView the interval ended in (s_{t+n}, before restarts)
    out.view         # MacroView for the next decision (finished arenas restarted)

Decisions:
- Choosing an unavailable macro is not an error: it runs as Cruise (always available) and
  `out.fallback` marks it; `out.macro` is what ran. Availability is checked at decision time
  only: a macro runs for the whole interval even if its condition lapses (its target is
  recomputed every step and may vanish; the low level then flies as Cruise would).
- `fire_interrupt` (off by default, [ours]): a chosen macro yields to Fire at every primitive
  step where Fire is available, and resumes when it is not -- the paper's "Chase until the enemy
  target enters the attack range, and then execute the Fire action" within a fixed interval.
  Without it a UAV under Chase/Escape/Cruise/Support cannot shoot until the next decision,
  up to interval - 1 steps after a target entered its sector. `out.macro` stays the chosen
  macro; the per-step `PrimitiveStep.macro` is what ran.
- A low-level action outside its macro's subset is an error (a bug in the low level); outside
  only the action mask (fire with no target under Fire) is allowed, as in the simulator.
- An arena whose episode ends mid-interval stands still for the rest of it (SwarmBatch without
  autoreset does that: zero rewards, no time passes) and is restarted after the interval when
  `autoreset` is on; with autoreset off it stays finished (evaluation: one episode per arena).
  When every arena is finished the interval stops early.
- The summed reward is the plain sum of the n per-step rewards, as eq. 7 writes it
  (t' = 0..n-1); `reward_discounted` is sum_k gamma^k r_{t+k} for SMDP-style targets, whose
  bootstrap factor is then gamma ** steps.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Callable

import numpy as np

from pipeline.env import SwarmBatch, SwarmConfig
from pipeline.env.batch import StepOut, check_choices
from pipeline.env.dynamics import episode_over
from pipeline.env.observe import RedView, action_mask, red_view
from pipeline.env.state import SwarmState
from pipeline.hierarchy.intrinsic import intrinsic_observation
from pipeline.hierarchy.macros import (
    CRUISE,
    FIRE,
    MACRO_NAMES,
    NUM_MACROS,
    REWARD_FORMS,
    SUBSETS,
    Targets,
    can_fire,
    intrinsic_reward,
    low_level_mask,
    macro_mask,
    macro_targets,
)

LowLevel = Callable[..., np.ndarray]
"""low_level(cfg, state, macro [E, n], targets, intrinsic_obs [E, n, X], low_mask [E, n, 6])
-> primitive actions [E, n] inside each macro's subset."""


@dataclass(frozen=True)
class MacroView:
    """The red team's inputs for one macro decision, batch first."""

    obs: np.ndarray  # [E, n, obs_dim] f32 local observation o_i
    state: np.ndarray  # [E, n, state_dim] f32 critic input s_i
    macro_mask: np.ndarray  # [E, n, 5] i8 macro availability
    action_mask: np.ndarray  # [E, n, 6] i8 primitive availability
    alive: np.ndarray  # [E, n] bool death mask
    swarm: SwarmState  # the physical state (for scripted policies and recorders)


@dataclass(frozen=True)
class PrimitiveStep:
    """One primitive step inside an interval, handed to `step`'s `on_step` callback: what a
    recorder or a skill learner (x_t, macro, a_t, r_t, x_{t+1}) needs."""

    k: int  # 0 .. interval-1, the step within the interval
    before: SwarmState  # the state the actions were chosen in
    macro: np.ndarray  # [E, n] i64 macros executed in this step (see fire_interrupt)
    targets: Targets  # their targets in `before`
    intrinsic_obs: np.ndarray  # [E, n, X] f32 x_t
    low_mask: np.ndarray  # [E, n, 6] i8 subset AND action mask
    actions: np.ndarray  # [E, n] i64 primitive actions
    out: StepOut  # the simulator's step (rewards, events, transition)
    intrinsic_reward: np.ndarray  # [E, n] f32
    next_intrinsic_obs: np.ndarray  # [E, n, X] f32 x_{t+1}: same macros, state after the step
    active: np.ndarray  # [E] bool the arena moved (its episode was not over before)


@dataclass(frozen=True)
class MacroStepOut:
    """The result of one `MacroBatch.step` (one macro interval). Per arena [E], per red UAV [E, n]."""

    view: MacroView  # next decision's inputs (finished arenas restarted if autoreset)
    final: MacroView  # where the interval ended, before restarts (bootstrap s_{t+n})
    macro: np.ndarray  # [E, n] i64 macros that ran (unavailable choices -> Cruise)
    fallback: np.ndarray  # [E, n] bool the chosen macro was unavailable
    reward: np.ndarray  # [E, n] f32 extrinsic reward summed over the interval
    reward_discounted: np.ndarray  # [E, n] f32 sum_k gamma^k r_k over the interval
    intrinsic: np.ndarray  # [E, n] f32 intrinsic reward summed over the interval
    steps: np.ndarray  # [E] i32 primitive steps the arena actually took
    done: np.ndarray  # [E] bool the episode ended within the interval
    truncated: np.ndarray  # [E] bool it ended at the time limit with both teams standing
    outcome: np.ndarray  # [E] i8 +1 red win, 0 draw, -1 loss (meaningful where done)
    red_lost: np.ndarray  # [E] i32 red UAVs destroyed in the episode so far
    blue_lost: np.ndarray  # [E] i32
    length: np.ndarray  # [E] i32 steps of the episode so far (at the interval's end)


class MacroBatch:
    """E arenas driven by macros. `interval` primitive steps per decision."""

    def __init__(
        self,
        cfg: SwarmConfig,
        num_envs: int = 1,
        seed: int = 0,
        interval: int = 5,
        autoreset: bool = True,
        first_arena: int = 0,
        gamma: float = 0.95,
        reward_form: str = "distance",
        death_penalty: float = 0.0,
        fire_interrupt: bool = False,
    ):
        self.timing = MacroTiming(cfg, interval, fire_interrupt)
        if reward_form not in REWARD_FORMS:
            raise ValueError(f"reward_form must be one of {REWARD_FORMS}, got {reward_form!r}")
        self.sim = SwarmBatch(cfg, num_envs=num_envs, seed=seed, autoreset=False, first_arena=first_arena)
        self.cfg = cfg
        self.num_envs = self.sim.num_envs
        self.autoreset = autoreset
        self.gamma = float(gamma)
        self.reward_form = reward_form
        self.death_penalty = float(death_penalty)
        self.view: MacroView | None = None

    @property
    def state(self) -> SwarmState:
        state = self.sim.state
        assert state is not None, "MacroBatch used before reset"
        return state

    def reset(self) -> MacroView:
        """Every arena at its episode 0."""
        self.view = self._view(self.sim.reset(), self.state)
        return self.view

    def observe(self) -> MacroView:
        """The view of the current state, e.g. after `self.sim.state` was replaced by hand."""
        self.view = self._view(red_view(self.cfg, self.state), self.state)
        return self.view

    def _view(self, red: RedView, state: SwarmState) -> MacroView:
        return MacroView(
            obs=red.obs,
            state=red.state,
            macro_mask=macro_mask(self.cfg, state),
            action_mask=red.action_mask,
            alive=red.alive,
            swarm=state,
        )

    def _check_macros(self, macros) -> np.ndarray:
        return check_choices(macros, (self.num_envs, self.cfg.n_per_team), NUM_MACROS, "macros")

    def step(self, macros, low_level: LowLevel, on_step: Callable[[PrimitiveStep], None] | None = None) -> MacroStepOut:
        """Run one macro interval (module docstring)."""
        if self.view is None:
            raise RuntimeError("MacroBatch.step called before reset")
        cfg, n, e = self.cfg, self.cfg.n_per_team, self.num_envs
        macro, fallback = self.timing.decide(self._check_macros(macros), self.view.macro_mask)

        reward = np.zeros((e, n), np.float32)
        discounted = np.zeros((e, n), np.float64)
        intrinsic = np.zeros((e, n), np.float32)
        steps = np.zeros(e, np.int32)
        done = np.zeros(e, bool)
        truncated = np.zeros(e, bool)
        state = self.state
        running = self.timing.running(macro, state)
        targets = macro_targets(cfg, state)
        x = intrinsic_observation(cfg, state, running, targets)
        out: StepOut | None = None
        for k in range(self.timing.interval):
            active = ~episode_over(cfg, state)
            if k and not active.any():
                break
            low = low_level_mask(running, action_mask(cfg, state))
            actions = np.asarray(low_level(cfg, state, running, targets, x, low))
            self._check_subset(running, actions)
            out = self.sim.step(actions, observe=False)  # the view is needed only at the end
            after = self.state
            r_int = intrinsic_reward(
                cfg,
                state,
                after,
                running,
                targets,
                out.transition,
                form=self.reward_form,
                death_penalty=self.death_penalty,
            )
            # x_{t+1} is under the same macros (the skill's bootstrap); the next step's running
            # macros differ from them only under fire_interrupt.
            targets_after = macro_targets(cfg, after)
            x_after = intrinsic_observation(cfg, after, running, targets_after)
            reward += out.reward
            discounted += self.gamma ** steps[:, None] * out.reward
            intrinsic += r_int
            steps += active
            done |= out.done
            truncated |= out.truncated
            if on_step is not None:
                on_step(
                    PrimitiveStep(
                        k=k,
                        before=state,
                        macro=running,
                        targets=targets,
                        intrinsic_obs=x,
                        low_mask=low,
                        actions=actions.astype(np.int64),
                        out=out,
                        intrinsic_reward=r_int,
                        next_intrinsic_obs=x_after,
                        active=active,
                    )
                )
            state, targets = after, targets_after
            new_running = self.timing.running(macro, state)
            changed = (new_running != running).any()
            running = new_running
            x = intrinsic_observation(cfg, state, running, targets) if changed else x_after
        assert out is not None  # the interval's first step always runs (interval >= 1)

        final = self._view(red_view(cfg, state), state)
        view = final
        if self.autoreset and done.any():
            view = self._view(self.sim.reset(done), self.state)
        self.view = view
        return MacroStepOut(
            view=view,
            final=final,
            macro=macro,
            fallback=fallback,
            reward=reward,
            reward_discounted=discounted.astype(np.float32),
            intrinsic=intrinsic,
            steps=steps,
            done=done,
            truncated=truncated,
            outcome=out.outcome,
            red_lost=out.red_lost,
            blue_lost=out.blue_lost,
            length=out.length,
        )

    def _check_subset(self, macro: np.ndarray, actions: np.ndarray) -> None:
        shape = (self.num_envs, self.cfg.n_per_team)
        if actions.shape != shape or actions.dtype.kind not in "iu":
            raise ValueError(
                f"low-level actions must be integers of shape {shape}, got {actions.dtype} {actions.shape}"
            )
        if actions.min() < 0 or actions.max() >= SUBSETS.shape[1]:
            raise ValueError(f"low-level actions must be in 0..{SUBSETS.shape[1] - 1}")
        bad = SUBSETS[macro, actions] == 0
        if bad.any():
            e, i = map(int, np.argwhere(bad)[0])
            raise ValueError(
                f"low-level action {int(actions[e, i])} is outside macro "
                f"{int(macro[e, i])}'s primitive subset (arena {e}, agent {i})"
            )


class MacroTiming:
    """The hierarchy's clock, the one place that says when a macro is chosen and what runs
    (module docstring): `MacroBatch` decides for every arena at each interval, `MacroTeam`
    wherever an arena's episode time reaches a multiple of `interval`."""

    def __init__(self, cfg: SwarmConfig, interval: int = 5, fire_interrupt: bool = False):
        if isinstance(interval, bool) or not isinstance(interval, (int, np.integer)) or interval < 1:
            raise ValueError(f"interval must be a positive integer, got {interval!r}")
        self.cfg, self.interval, self.fire_interrupt = cfg, int(interval), bool(fire_interrupt)

    def due(self, state: SwarmState) -> np.ndarray:
        """[E] bool: the arena's episode time is a decision point (t = 0, n, 2n, ...)."""
        return state.t % self.interval == 0

    def decide(
        self, chosen: np.ndarray, mask: np.ndarray, held: np.ndarray | None = None, due: np.ndarray | None = None
    ) -> tuple[np.ndarray, np.ndarray]:
        """(macro, fallback) [E, n]: the chosen macros, Cruise where unavailable in `mask`
        [E, n, 5] (`fallback` marks those); arenas not `due` [E] keep `held`."""
        ok = np.take_along_axis(mask, chosen[..., None], 2)[..., 0] > 0
        macro = np.where(ok, chosen, CRUISE)
        if due is not None:
            assert held is not None, "`due` needs the `held` macros"
            macro = np.where(due[:, None], macro, held)
        return macro, ~ok

    def running(self, macro: np.ndarray, state: SwarmState) -> np.ndarray:
        """The macros executed this step: the held ones, or Fire wherever Fire is available
        under `fire_interrupt`."""
        if not self.fire_interrupt:
            return macro
        return np.where(can_fire(self.cfg, state) & state.alive[:, : self.cfg.n_per_team], FIRE, macro)


class MacroTeam:
    """A macro policy `macro_policy(cfg, state, macro_mask) -> [E, n]` over a low level as a
    team policy `team(cfg, state, side) -> primitive actions [E, n]`, for code that steps a
    `SwarmBatch` itself (the recorder; cross-play). It flies red (side 0): the macro masks,
    targets and intrinsic observations are red's.

    Each arena keeps its own clock: it decides when it reaches an (episode, t) not seen
    before with t a multiple of `interval`, with `MacroBatch`'s fallback and fire interrupt
    (`MacroTiming`), so an episode played through it is the one MacroBatch plays. Calling it
    (or `labels`) again for the same arena time decides nothing new. The memory is keyed by
    arena id (`state.arena`), so it may be called with changing sets of arenas (a population
    member flies only the arenas that drew it, `pipeline.env.population`). `labels(view, state)`
    names arena 0's running macros (the recorder's labels_fn); `red_policy()` is the team as
    the recorder's `policy(view, state)`. `policy_memory`, where the macro policy keeps state of
    its own between decisions (a recurrent high level's hidden states: any object with
    `state_dict` and `load_state_dict`), is checkpointed with the team's.
    """

    def __init__(
        self,
        cfg: SwarmConfig,
        macro_policy: Callable,
        low_level: LowLevel,
        interval: int = 5,
        fire_interrupt: bool = False,
        policy_memory: Any = None,
    ):
        self.cfg, self.macro_policy, self.low_level = cfg, macro_policy, low_level
        self.policy_memory = policy_memory
        self.timing = MacroTiming(cfg, interval, fire_interrupt)
        self.macro: np.ndarray | None = None  # [E, n] held macros (after the fallback)
        self._clock: np.ndarray | None = None  # [2, E] (episode, t) `_running` belongs to
        self._running: np.ndarray | None = None  # [E, n] macros running at `_clock`
        self._arena: np.ndarray | None = None  # [E] the arena ids the rows above belong to
        self.__name__ = f"macro:{getattr(macro_policy, '__name__', type(macro_policy).__name__)}"

    def running(self, state: SwarmState) -> np.ndarray:
        """The macros running in `state` [E, n], deciding in the arenas where it is time to."""
        clock = np.stack([state.episode, state.t.astype(state.episode.dtype)])
        self._align(state.arena)
        last = self._clock  # the last call's clock of these arenas, -1 where they are new
        assert last is not None and self._running is not None  # set by _align
        if np.array_equal(clock, last):
            return self._running
        due = self.timing.due(state) & (clock != last).any(0)
        if due.any():
            mask = macro_mask(self.cfg, state)
            chosen = np.asarray(self.macro_policy(self.cfg, state, mask), np.int64)
            self.macro, _ = self.timing.decide(chosen, mask, held=self.macro, due=due)
        assert self.macro is not None  # set above when `last` is None, by an earlier call otherwise
        self._clock, self._running = clock, self.timing.running(self.macro, state)
        return self._running

    def _align(self, arena: np.ndarray) -> None:
        """Rows for exactly these arenas: their held macros and clocks where seen before, else
        Cruise and no clock (so they decide at their next decision point)."""
        if self._arena is not None and np.array_equal(arena, self._arena):
            return
        e, n = len(arena), self.cfg.n_per_team
        macro, running = np.full((e, n), CRUISE, np.int64), np.full((e, n), CRUISE, np.int64)
        clock = np.full((2, e), -1, np.int64)
        if self._arena is not None and len(self._arena):
            assert self.macro is not None and self._clock is not None and self._running is not None
            order = np.argsort(self._arena, kind="stable")
            at = np.minimum(np.searchsorted(self._arena[order], arena), len(order) - 1)
            seen = self._arena[order][at] == arena
            src = order[at[seen]]
            macro[seen], running[seen], clock[:, seen] = self.macro[src], self._running[src], self._clock[:, src]
        self._arena, self.macro, self._running, self._clock = arena.copy(), macro, running, clock

    def __call__(self, cfg: SwarmConfig, state: SwarmState, side: int) -> np.ndarray:
        if side != 0:
            raise ValueError(f"MacroTeam flies the red team (side 0), got side {side}")
        running = self.running(state)
        targets = macro_targets(self.cfg, state)
        x = intrinsic_observation(self.cfg, state, running, targets)
        low = low_level_mask(running, action_mask(self.cfg, state))
        return np.asarray(self.low_level(self.cfg, state, running, targets, x, low), np.int64)

    def labels(self, view, state: SwarmState) -> list[str]:
        return [MACRO_NAMES[m] for m in self.running(state)[0]]

    def red_policy(self) -> Callable[[RedView, SwarmState], np.ndarray]:
        """The team flying red as the recorder's `policy(view, state)`, under the team's name."""

        def policy(view: RedView, state: SwarmState) -> np.ndarray:
            return self(self.cfg, state, 0)

        policy.__name__ = self.__name__
        return policy

    MEMORY = ("macro", "_clock", "_running", "_arena")

    def state_dict(self) -> dict[str, Any]:
        """Each arena's held macros and clock (and the policy's memory): a run that checkpoints
        a team it flies (a league snapshot, `pipeline.training.league`) resumes it mid-interval
        as it was."""
        d: dict[str, Any] = {k: None if getattr(self, k) is None else getattr(self, k).copy() for k in self.MEMORY}
        if self.policy_memory is not None:
            d["policy_memory"] = self.policy_memory.state_dict()
        return d

    def load_state_dict(self, d: dict[str, Any]) -> None:
        for k in self.MEMORY:
            setattr(self, k, None if d[k] is None else np.asarray(d[k], np.int64).copy())
        if self.policy_memory is not None:
            self.policy_memory.load_state_dict(d["policy_memory"])
