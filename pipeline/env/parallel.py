"""`SwarmParallelEnv`: the PettingZoo face of the simulator, over the red team (DESIGN.md section 9).

A thin adapter over `SwarmBatch(cfg, num_envs=1, autoreset=False)`: every number it returns is
the batch's arena 0, reshaped into per-agent dicts. Conventions:

- agents "red_0".."red_{n-1}"; a UAV leaves `agents` after the step in which it is destroyed
  (that step still reports its observation, reward and termination=True, and info["death"]).
- the episode ends when one side is wiped out (every remaining agent: termination=True) or at
  the time limit (truncation=True); the final step's infos carry outcome (+1 red win, 0 draw,
  -1 loss), red_win, red_lost, blue_lost and length.
- an agent missing from the action dict flies a no-op this step (action 0); an action for an
  unknown or departed agent, or outside 0..5, raises ValueError naming the agent; a masked
  action (fire with no target) is legal and wastes the shot, as in the simulator.
- the +3 win bonus the simulator also credits to red UAVs destroyed earlier is not delivered
  here: those agents have left, PettingZoo has no way to reward them.
- `reset(seed=s)` starts episode 0 of the simulator's stream s; a later `reset()` starts the
  stream's next episode, so the sequence of episodes equals `SwarmBatch(cfg, 1, seed=s)`'s.
  A first `reset()` without any seed draws s from an internal generator seeded by the
  constructor's `seed` (default 0), so unseeded use is reproducible too.
- `state()` is the concatenation of every red agent's critic input row s_i, in agent order:
  shape (n * state_dim(cfg),), float32 (rows of destroyed agents included, as the batch gives).
"""

from __future__ import annotations

from typing import Any

import gymnasium
import numpy as np
from gymnasium import spaces
from pettingzoo import ParallelEnv

from .batch import StepOut, SwarmBatch
from .config import ACTION_NAMES, NOOP, NUM_ACTIONS, SwarmConfig
from .observe import RedView, obs_dim, state_dim


class SwarmParallelEnv(ParallelEnv):
    """PettingZoo ParallelEnv: the red team acts, blue flies `cfg.enemy`."""

    # One frame is one simulated second (dt = 1 s); 10 fps plays an episode at ten times speed.
    metadata = {"name": "uav_swarm_v0", "render_modes": ["rgb_array"], "render_fps": 10,
                "is_parallelizable": True}

    def __init__(self, cfg: SwarmConfig | None = None, render_mode: str | None = None,
                 seed: int = 0):
        cfg = SwarmConfig() if cfg is None else cfg
        if not isinstance(cfg, SwarmConfig):
            raise TypeError(f"cfg must be a SwarmConfig, got {type(cfg).__name__}")
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"render_mode must be None or one of {self.metadata['render_modes']}, "
                             f"got {render_mode!r}")
        self.cfg = cfg
        self.render_mode = render_mode
        self.possible_agents = [f"red_{i}" for i in range(cfg.n_per_team)]
        self.agents: list[str] = []
        self._index = {a: i for i, a in enumerate(self.possible_agents)}
        # One space object per agent: PettingZoo seeds them separately.
        self.observation_spaces = {a: _observation_space(cfg) for a in self.possible_agents}
        self.action_spaces = {a: spaces.Discrete(NUM_ACTIONS) for a in self.possible_agents}
        self.state_space = spaces.Box(-np.inf, np.inf, (cfg.n_per_team * state_dim(cfg),), np.float32)
        self._seed_rng = np.random.default_rng(seed)
        self.batch: SwarmBatch | None = None
        self._view: RedView | None = None
        self.last_step: StepOut | None = None
        """The simulator's full result of the latest step (events for recorders), None after reset."""
        self.render_labels: Any = None
        """Per-red-agent text drawn by `render` (sequence of n, or mapping agent/index -> str)."""

    # ---- spaces ------------------------------------------------------------------------
    def observation_space(self, agent: str) -> spaces.Dict:
        return self.observation_spaces[self._known(agent)]

    def action_space(self, agent: str) -> spaces.Discrete:
        return self.action_spaces[self._known(agent)]

    def _known(self, agent: str) -> str:
        if agent not in self._index:
            raise ValueError(f"unknown agent {agent!r}; possible agents: {self.possible_agents}")
        return agent

    # ---- episode -----------------------------------------------------------------------
    def reset(self, seed: int | None = None, options: dict | None = None):
        """-> (observations, infos), one entry per agent; `options` is accepted and unused."""
        if seed is not None:
            self._seed_rng = np.random.default_rng(seed)
            self.batch = SwarmBatch(self.cfg, num_envs=1, seed=seed, autoreset=False)
            self._view = self.batch.reset()
        elif self.batch is None:
            self.batch = SwarmBatch(self.cfg, num_envs=1, seed=int(self._seed_rng.integers(2**31)),
                                    autoreset=False)
            self._view = self.batch.reset()
        else:
            self._view = self.batch.reset(mask=np.ones(1, bool))
        self.agents = self.possible_agents[:]
        self.last_step = None
        return {a: self._observe(a) for a in self.agents}, {a: {} for a in self.agents}

    def step(self, actions: dict[str, Any]):
        """actions: {agent: int in 0..5} for live agents (missing ones: no-op).

        -> (observations, rewards, terminations, truncations, infos), keyed by the agents that
        were live before this step."""
        if self.batch is None:
            raise RuntimeError("step called before reset")
        if not self.agents:
            raise RuntimeError("the episode is over; call reset")
        joint = np.full((1, self.cfg.n_per_team), NOOP, np.int64)
        for agent, action in actions.items():
            joint[0, self._index[self._live(agent)]] = _check_action(agent, action)

        out = self.batch.step(joint)
        self.last_step, self._view = out, out.view
        live = self.agents
        alive = out.view.alive[0]
        done, truncated = bool(out.done[0]), bool(out.truncated[0])
        tr = out.transition
        obs, rew, term, trunc, infos = {}, {}, {}, {}, {}
        for agent in live:
            i = self._index[agent]
            obs[agent] = self._observe(agent)
            rew[agent] = float(out.reward[0, i])
            died = not alive[i]
            term[agent] = died or (done and not truncated)
            trunc[agent] = not died and truncated
            infos[agent] = {}
            if died:
                infos[agent]["death"] = "shot" if tr.shot_down[0, i] else "crash"
            if done:
                infos[agent].update(outcome=int(out.outcome[0]), red_win=bool(out.outcome[0] > 0),
                                    red_lost=int(out.red_lost[0]), blue_lost=int(out.blue_lost[0]),
                                    length=int(out.length[0]))
        self.agents = [] if done else [a for a in live if alive[self._index[a]]]
        return obs, rew, term, trunc, infos

    def _live(self, agent: str) -> str:
        if agent not in self._index:
            raise ValueError(f"action for unknown agent {agent!r}; possible agents: {self.possible_agents}")
        if agent not in self.agents:
            raise ValueError(f"action for agent {agent!r}, which is no longer live (destroyed or episode over)")
        return agent

    def _observe(self, agent: str) -> dict[str, np.ndarray]:
        i = self._index[agent]
        return {"observation": self._view.obs[0, i].copy(),
                "action_mask": self._view.action_mask[0, i].copy()}

    # ---- global views ------------------------------------------------------------------
    def state(self) -> np.ndarray:
        """(n * state_dim,) f32: every red agent's critic input s_i, concatenated in agent order."""
        if self._view is None:
            raise RuntimeError("state called before reset")
        return self._view.state[0].reshape(-1).copy()

    def snapshot(self) -> dict:
        """The whole arena, both teams, red first (DESIGN.md section 9)."""
        if self.batch is None:
            raise RuntimeError("snapshot called before reset")
        return self.batch.snapshot(0)

    def render(self) -> np.ndarray | None:
        """(H, W, 3) uint8 frame in "rgb_array" mode; None (with a warning) without a render mode."""
        if self.render_mode is None:
            gymnasium.logger.warn("render called without a render_mode; pass render_mode='rgb_array'")
            return None
        from .render import render_arena   # matplotlib only when frames are wanted
        return render_arena(self.snapshot(), self.cfg, labels=self.render_labels)

    def close(self) -> None:
        pass


def _check_action(agent: str, action: Any) -> int:
    a = np.asarray(action)
    if a.ndim != 0 or a.dtype.kind not in "iu":
        raise ValueError(f"action for agent {agent!r} must be an integer in 0..{NUM_ACTIONS - 1}, got {action!r}")
    if not 0 <= int(a) < NUM_ACTIONS:
        raise ValueError(f"action for agent {agent!r} must be in 0..{NUM_ACTIONS - 1} "
                         f"({', '.join(ACTION_NAMES)}), got {int(a)}")
    return int(a)


def _observation_space(cfg: SwarmConfig) -> spaces.Dict:
    return spaces.Dict({
        "observation": spaces.Box(-np.inf, np.inf, (obs_dim(cfg),), np.float32),
        "action_mask": spaces.Box(0, 1, (NUM_ACTIONS,), np.int8)})
