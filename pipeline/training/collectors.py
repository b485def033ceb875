"""How a run gathers its learner's experience: the one part of a `train.Run` that a
primitive learner and the hierarchy do differently (docs/algorithm1.md).

- `PrimitiveCollector` (i-DDPG, MADDPG): a `SwarmBatch`; one call is one primitive step of
  every arena, one transition per arena.
- `MacroCollector` (h-MADDPG, Algorithm 1): a `MacroBatch` over the frozen low level (the
  pretrained skills of `HierarchyConfig.skills`, or the scripted one when that is None); one
  call is one macro interval of every arena. The high level samples a macro for every red UAV
  from the view (masked to the available macros), the low level flies the interval, and one
  transition per arena goes to the replay buffer: the decision's view, the macros, R_t
  (`hmaddpg.interval_reward`), the episode end and the primitive steps taken; the next
  decision's view is the buffer's next row. Finished arenas stand still for the rest of their
  interval and restart after it.

Either way a call returns the environment steps it took as primitive arena-steps (an arena
standing still after its episode ended takes none), so `steps`, `eval_every`, `ckpt_every`,
`learning_starts` and `update_every` mean the same for every learner: with the paper's one
update per 100 environment steps and interval 5, the high level takes one update per 20
transitions.

A collector also owns its simulator's checkpoint state, the greedy evaluation on the fixed
episodes (`evaluate.py`; the macro one plays the same episodes through a MacroBatch) and the
policy the final recording flies (the hierarchy's labels each red UAV with its running macro,
`pipeline.hierarchy.MacroTeam`). The learner class picks its collector by name
(`collector`, mapped by `COLLECTORS`). Either collector feeds either memory: a replay ring
(the DDPG family) or a rollout (the PPO family, which also keeps what its policy sampled and
its log-probability, `learner.sampled()`).

A recurrent learner (`PPOConfig.recurrent`) carries hidden states per arena in a memory that
its caller holds (`pipeline.agents.memory`): the collector holds the training arenas' (`Run`
gives it `learner.memory()`; it is part of the collector's checkpoint), and every greedy
policy or team made here holds its own, fresh for the batch of episodes it flies. For the
others `learner.memory()` is None and every call is the one it always was.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Callable

import numpy as np

from pipeline.agents import LEARNERS, Learner
from pipeline.agents.buffer import ReplayBuffer
from pipeline.agents.memory import Memory
from pipeline.agents.rollout import RolloutBuffer
from pipeline.agents.hmaddpg import HierarchyConfig, high_view, interval_reward
from pipeline.core.checkpoint import dump_dataclass, restore_dataclass
from pipeline.env import RedView, SwarmBatch, SwarmConfig
from pipeline.env.observe import red_view, view_rows
from pipeline.env.registry import ENEMY_POLICIES
from pipeline.env.rollout import play
from pipeline.env.state import SwarmState
from pipeline.hierarchy import MacroBatch, MacroTeam, scripted_low_level, with_obstacle_guard
from pipeline.hierarchy.skills import load_skills
from pipeline.training.config import TrainConfig
from pipeline.training.evaluate import evaluate, evaluate_macro, evaluation_batch, macro_evaluation_batch


@dataclass(frozen=True)
class Collected:
    """What one collector call took, for the run's counters."""

    steps: int  # environment steps (primitive arena-steps) taken
    done: np.ndarray  # [E] bool an episode ended
    outcome: np.ndarray  # [E] i8 +1 red win, 0 draw, -1 loss (meaningful where done)


class GreedyTeam:
    """A primitive learner's greedy policy as a red team `fn(cfg, state, side=0)`, with the
    memory interface of `MacroTeam`: empty, or a recurrent learner's hidden states."""

    def __init__(self, learner: Learner, name: str):
        self.learner, self.memory = learner, learner.memory()
        self.__name__ = name

    def __call__(self, cfg: SwarmConfig, state: SwarmState, side: int = 0) -> np.ndarray:
        return self.learner.act(red_view(cfg, state), explore=False, memory=self.memory)

    def state_dict(self) -> dict:
        return {} if self.memory is None else {"memory": self.memory.state_dict()}

    def load_state_dict(self, d: dict) -> None:
        if self.memory is not None:
            self.memory.load_state_dict(d["memory"])


class ScenarioTeams:
    """A red team `fn(env, state) -> actions [E, n]` holding one `MacroTeam` per scenario it
    is called with (`make(env)`), whose memories checkpoint in the order the scenarios came:
    a run that flies a published policy in its league resumes it as it was."""

    def __init__(self, make: Callable[[SwarmConfig], MacroTeam], name: str):
        self.make, self.__name__ = make, name
        self.teams: dict[SwarmConfig, MacroTeam] = {}
        self.pending: list[dict] = []  # loaded memories of scenarios not called yet

    def __call__(self, env: SwarmConfig, state: SwarmState) -> np.ndarray:
        if env not in self.teams:
            self.teams[env] = self.make(env)
            if self.pending:
                self.teams[env].load_state_dict(self.pending.pop(0))
        return self.teams[env](env, state, 0)

    def state_dict(self) -> dict:
        return {"teams": [t.state_dict() for t in self.teams.values()] + self.pending}

    def load_state_dict(self, d: dict) -> None:
        states = list(d["teams"])
        for team, memory in zip(self.teams.values(), states):
            team.load_state_dict(memory)
        self.pending = states[len(self.teams) :]


class PrimitiveCollector:
    """A SwarmBatch flown with primitive actions (i-DDPG, MADDPG)."""

    keeps_steps = False
    """Whether replay rows keep the primitive steps each transition took."""
    low_level = None

    def __init__(self, cfg: TrainConfig, sim_seed: int):
        self.cfg = cfg
        self.sim = SwarmBatch(cfg.env, num_envs=cfg.num_envs, seed=sim_seed)
        self.view: RedView = self.sim.reset()
        self.memory: Memory | None = None  # the training arenas' hidden states (`Run` sets it)
        teacher = getattr(cfg.learner_config, "teacher", "")
        self.teacher = ENEMY_POLICIES[teacher] if teacher else None  # kickstarting (PPOConfig.teacher)

    @property
    def swarm(self) -> SwarmBatch:
        """The simulator whose `enemy` flies blue (a league replaces it, `league.py`)."""
        return self.sim

    @staticmethod
    def learner_options(cfg: TrainConfig) -> dict:
        """Keyword arguments of the learner's constructor that this kind of run sets."""
        return {}

    def collect(self, learner: Learner, buffer: ReplayBuffer | RolloutBuffer) -> Collected:
        """One primitive step of every arena, its transitions stored (with the teacher's red
        actions in the same state, where the learner has one)."""
        teacher = {} if self.teacher is None else {"teacher": self.teacher(self.cfg.env, self.sim.state, 0)}
        actions = learner.act(self.view, explore=True, memory=self.memory)
        out = self.sim.step(actions)
        buffer.add(self.view, actions, out.reward, out.done, **learner.sampled(), **teacher)
        assert out.view is not None  # the step observed (its default)
        self.view = out.view
        return Collected(self.cfg.num_envs, out.done, out.outcome)

    def learner_view(self) -> RedView:
        """The view the learner acts on next (an on-policy update bootstraps from it)."""
        return self.view

    @staticmethod
    def greedy(learner: Learner) -> Callable[[RedView], np.ndarray]:
        """The learner's greedy policy on this collector's views (its final-weights replay),
        for one batch of episodes (its own memory)."""
        memory = learner.memory()
        return lambda view: learner.act(view, explore=False, memory=memory)

    @staticmethod
    def replay(
        cfg: TrainConfig, policy: Callable, on_step: Callable | None = None, on_decision: Callable | None = None
    ) -> dict:
        """`policy` on the run's evaluation episodes: the rollout's statistics (`rollout.play`)."""
        return play(evaluation_batch(cfg.env, cfg.eval_episodes), policy, on_step, on_decision=on_decision)

    def greedy_evaluation(self, learner: Learner) -> dict:
        """The greedy policy on the fixed evaluation episodes (`evaluate.py`)."""
        return evaluate(self.cfg.env, self.greedy(learner), self.cfg.eval_episodes)

    @staticmethod
    def red_team(cfg: TrainConfig, learner: Learner, low_level=None) -> GreedyTeam:
        """The greedy policy as a red team `fn(env, state) -> actions [E, n]` (`low_level` is
        the hierarchy's; unused here), for code that steps a SwarmBatch itself (`pipeline.zoo`)."""
        return GreedyTeam(learner, cfg.algo)

    @staticmethod
    def snapshot_team(cfg: TrainConfig, learner: Learner, low_level=None) -> GreedyTeam:
        """The greedy policy as a red team with a checkpointable memory (empty unless recurrent)."""
        return GreedyTeam(learner, cfg.algo)

    def episode_policy(self, learner: Learner) -> tuple[Callable, Callable | None]:
        """(policy, labels_fn) for `pipeline.record.play_episode`: the greedy policy, and
        None (the recorder labels primitive actions)."""
        memory = learner.memory()

        def policy(view: RedView, state) -> np.ndarray:
            return learner.act(view, explore=False, memory=memory)

        policy.__name__ = self.cfg.algo
        return policy, None

    def state_dict(self) -> dict:
        return {"sim": dump_dataclass(self.sim.state), "view": dump_dataclass(self.view), **_memory_state(self.memory)}

    def load_state_dict(self, d: dict) -> None:
        """Put a checkpoint's simulator state, view (and hidden states) back."""
        self.sim.state = restore_dataclass(self.sim.state, d["sim"])
        self.view = restore_dataclass(self.view, d["view"])
        _load_memory(self.memory, d)


class MacroCollector:
    """A MacroBatch over the frozen low level, flown with the high level's macros (h-MADDPG)."""

    keeps_steps = True

    def __init__(self, cfg: TrainConfig, sim_seed: int):
        self.cfg, self.hcfg = cfg, _hierarchy(cfg)
        h = self.hcfg
        self.low_level = low_level_of(h.skills, h.obstacle_guard)
        self.sim = MacroBatch(
            cfg.env,
            num_envs=cfg.num_envs,
            seed=sim_seed,
            interval=h.interval,
            gamma=cfg.learner_config.gamma,
            fire_interrupt=h.fire_interrupt,
        )
        self.view = self.sim.reset()
        self.memory: Memory | None = None  # the training arenas' hidden states (`Run` sets it)

    @property
    def swarm(self) -> SwarmBatch:
        return self.sim.sim

    @staticmethod
    def learner_options(cfg: TrainConfig) -> dict:
        return {"smdp_discount": _hierarchy(cfg).smdp_discount}

    def collect(self, learner: Learner, buffer: ReplayBuffer | RolloutBuffer) -> Collected:
        """One macro interval of every arena (Algorithm 1 lines 6-14), one transition per arena."""
        hv = high_view(self.view)
        macros = learner.act(hv, explore=True, memory=self.memory)
        out = self.sim.step(macros, self.low_level)
        buffer.add(hv, out.macro, interval_reward(out, self.hcfg), out.done, steps=out.steps, **learner.sampled())
        self.view = out.view
        return Collected(int(out.steps.sum()), out.done, out.outcome)

    def learner_view(self) -> RedView:
        """The next decision's view as the high level sees it."""
        return high_view(self.view)

    @staticmethod
    def greedy(learner: Learner) -> Callable:
        """The high level's greedy macros for a MacroView, for one batch of episodes (its own
        memory; every arena of a MacroBatch decides at every call)."""
        memory = learner.memory()
        return lambda view: learner.act(high_view(view), explore=False, memory=memory)

    @staticmethod
    def replay(
        cfg: TrainConfig, policy: Callable, on_step: Callable | None = None, on_decision: Callable | None = None
    ) -> dict:
        """`policy` (macros) over the run's low level on its evaluation episodes, as
        `evaluate_macro` plays them."""
        h = _hierarchy(cfg)
        sim = macro_evaluation_batch(cfg.env, cfg.eval_episodes, interval=h.interval, fire_interrupt=h.fire_interrupt)
        return play(sim, policy, on_step, on_decision=on_decision, low_level=low_level_of(h.skills, h.obstacle_guard))

    def greedy_evaluation(self, learner: Learner) -> dict:
        h = self.hcfg
        return evaluate_macro(
            self.cfg.env,
            self.greedy(learner),
            self.low_level,
            self.cfg.eval_episodes,
            interval=h.interval,
            fire_interrupt=h.fire_interrupt,
        )

    def episode_policy(self, learner: Learner) -> tuple[Callable, Callable]:
        """The greedy hierarchy as a primitive policy, labelled with each UAV's running macro."""
        team = self.macro_team(self.cfg, learner, self.low_level)
        return team.red_policy(), team.labels

    @staticmethod
    def macro_team(cfg: TrainConfig, learner: Learner, low_level, env: SwarmConfig | None = None) -> MacroTeam:
        """The greedy high level over `low_level` as a `MacroTeam` flying red in scenario `env`
        (default the run's): each arena keeps its macros between decisions, and a recurrent
        high level its hidden states, which move on only where the arena decides."""
        h = _hierarchy(cfg)
        memory = learner.memory()

        def macro_policy(env, state, mask) -> np.ndarray:
            view = dataclasses.replace(red_view(env, state), action_mask=mask)
            if memory is None:
                return learner.act(view, explore=False)
            # the team asks every arena whenever one is due and keeps the others' macros, so
            # only the due arenas act and step their states (an arena standing still after its
            # episode ended may step again: nothing reads its state)
            due = np.flatnonzero(team.timing.due(state))
            out = np.zeros(mask.shape[:2], np.int64)
            if due.size:
                out[due] = learner.act(view_rows(view, due), explore=False, memory=memory)
            return out

        macro_policy.__name__ = cfg.algo
        team = MacroTeam(
            env or cfg.env,
            macro_policy,
            low_level,
            interval=h.interval,
            fire_interrupt=h.fire_interrupt,
            policy_memory=memory,
        )
        return team

    @classmethod
    def red_team(cls, cfg: TrainConfig, learner: Learner, low_level) -> ScenarioTeams:
        """The greedy hierarchy as a red team `fn(env, state) -> actions [E, n]`; a fresh
        `MacroTeam` per scenario it is called with."""
        return ScenarioTeams(lambda env: cls.macro_team(cfg, learner, low_level, env), cfg.algo)

    @classmethod
    def snapshot_team(cls, cfg: TrainConfig, learner: Learner, low_level) -> MacroTeam:
        """The greedy hierarchy as one `MacroTeam` (its macros and clocks checkpointable)."""
        return cls.macro_team(cfg, learner, low_level)

    def state_dict(self) -> dict:
        return {"sim": dump_dataclass(self.sim.state), "view": dump_dataclass(self.view), **_memory_state(self.memory)}

    def load_state_dict(self, d: dict) -> None:
        self.sim.sim.state = restore_dataclass(self.sim.state, d["sim"])
        self.view = self.sim.view = restore_dataclass(self.view, d["view"])
        _load_memory(self.memory, d)


Collector = PrimitiveCollector | MacroCollector

COLLECTORS: dict[str, type[Collector]] = {"primitive": PrimitiveCollector, "macro": MacroCollector}
"""`Learner.collector` -> the class that gathers that learner's experience."""


def collector_for(algo: str) -> type[Collector]:
    """The collector class of learner `algo` (a key of `pipeline.agents.LEARNERS`)."""
    return COLLECTORS[LEARNERS[algo].collector]


def _memory_state(memory: Memory | None) -> dict:
    """A collector's checkpoint entry of the training arenas' hidden states (none without)."""
    return {} if memory is None else {"recurrent": memory.state_dict()}


def _load_memory(memory: Memory | None, d: dict) -> None:
    if memory is not None:
        memory.load_state_dict(d["recurrent"])


def _hierarchy(cfg: TrainConfig) -> HierarchyConfig:
    h = cfg.hierarchy
    assert h is not None  # a macro learner's config always has one (TrainConfig.__post_init__)
    return h


def low_level_of(skills: str | None, obstacle_guard: bool = False):
    """The frozen low level: the skills file's networks, or the scripted controller for None;
    with `obstacle_guard`, under the scripted obstacle swerve (`HierarchyConfig.obstacle_guard`)."""
    low = scripted_low_level if skills is None else load_skills(skills)
    return with_obstacle_guard(low) if obstacle_guard else low
