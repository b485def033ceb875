"""`SwarmParallelEnv`: the PettingZoo face of the simulator, over the red team (DESIGN.md section 9).

A thin adapter over `SwarmBatch(cfg, num_envs=1, autoreset=False)`: every number it returns is
the batch's arena 0, reshaped into per-agent dicts. Conventions:

- agents "red_0".."red_{n-1}"; a UAV leaves `agents` after the step in which it is destroyed
  (that step still reports its observation, reward and termination=True, and info["death"]).
- the episode ends when one side is wiped out (every remaining agent: termination=True) or at
  the time limit (every remaining agent: truncation=True; one destroyed in that step, or kept
  after its death under "keep", is also termination=True, so that `all(truncations)` marks
  the end for clients such as RLlib); the final step's infos carry outcome (+1 red win, 0 draw,
  -1 loss), red_win, red_lost, blue_lost and length.
- an agent missing from the action dict flies a no-op this step (action 0); an action for a
  departed agent is ignored; one for an unknown agent, or outside 0..5, raises ValueError
  naming the agent; a masked action (fire with no target) is legal and wastes the shot, as
  in the simulator.
- the +3 win bonus the simulator also credits to red UAVs destroyed earlier is not delivered
  here: those agents have left, PettingZoo has no way to reward them.
- `reset(seed=s)` starts episode 0 of the simulator's stream s; a later `reset()` starts the
  stream's next episode, so the sequence of episodes equals `SwarmBatch(cfg, 1, seed=s)`'s.
  A first `reset()` without any seed draws s from an internal generator seeded by the
  constructor's `seed` (default 0), so unseeded use is reproducible too.
- `state()` is the concatenation of every red agent's critic input row s_i, in agent order:
  shape (n * state_dim(cfg),), float32 (rows of destroyed agents included, as the batch gives).
  Observation and state spaces are Boxes bounded by `observe.observation_bounds`/`state_bounds`.

Two switches make the same env fit the clients researchers use (`uav_swarm_v0` exposes them
with every SwarmConfig field as a keyword):

- `obs_format`: "dict" (the default above: {"observation", "action_mask"}); "flat", the
  observation alone as a bounded Box, with the mask in `infos[agent]["action_mask"]` and
  from `env.action_mask(agent)` (SuperSuit, SB3); "rllib", {"observations", "action_mask"}
  (the keys of RLlib's action-masking module).
- `dead_agents`: "remove" (PettingZoo's standard, above) or "keep": the team stays whole
  until the episode ends (SuperSuit's black-death convention): a destroyed UAV stays in
  `agents` with a zero observation, a no-op-only mask and reward 0, and is terminated or
  truncated with everyone at the end. Either way an action for a UAV that has left is
  ignored (a client that keeps stepping every agent it knows is not an error).
"""

from __future__ import annotations

from typing import Any

import gymnasium
import numpy as np
from gymnasium import spaces
from pettingzoo import ParallelEnv

from pipeline.env.batch import StepOut, SwarmBatch
from pipeline.env.config import ACTION_NAMES, NOOP, NUM_ACTIONS, SwarmConfig
from pipeline.env.observe import RedView, observation_bounds, state_bounds
from pipeline.env.render import LiveWindow, render_arena

OBS_FORMATS = ("dict", "flat", "rllib")
DEAD_AGENTS = ("remove", "keep")


class SwarmParallelEnv(ParallelEnv):
    """PettingZoo ParallelEnv: the red team acts, blue flies `cfg.enemy`."""

    # One frame is one simulated second (dt = 1 s); 10 fps plays an episode at ten times speed.
    metadata: dict[str, Any] = {
        "name": "uav_swarm_v0",
        "render_modes": ["human", "rgb_array"],
        "render_fps": 10,
        "is_parallelizable": True,
    }

    def __init__(
        self,
        cfg: SwarmConfig | None = None,
        render_mode: str | None = None,
        seed: int = 0,
        obs_format: str = "dict",
        dead_agents: str = "remove",
    ):
        cfg = SwarmConfig() if cfg is None else cfg
        if not isinstance(cfg, SwarmConfig):
            raise TypeError(f"cfg must be a SwarmConfig, got {type(cfg).__name__}")
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"render_mode must be None or one of {self.metadata['render_modes']}, got {render_mode!r}")
        if obs_format not in OBS_FORMATS:
            raise ValueError(f"obs_format must be one of {OBS_FORMATS}, got {obs_format!r}")
        if dead_agents not in DEAD_AGENTS:
            raise ValueError(f"dead_agents must be one of {DEAD_AGENTS}, got {dead_agents!r}")
        self.cfg = cfg
        self.render_mode = render_mode
        self.obs_format, self.dead_agents = obs_format, dead_agents
        self.possible_agents = [f"red_{i}" for i in range(cfg.n_per_team)]
        self.agents: list[str] = []
        self._index = {a: i for i, a in enumerate(self.possible_agents)}
        # One space object per agent: PettingZoo seeds them separately.
        self.observation_spaces = {a: _observation_space(cfg, obs_format) for a in self.possible_agents}
        self.action_spaces: dict[str, spaces.Discrete] = {a: spaces.Discrete(NUM_ACTIONS) for a in self.possible_agents}
        low, high = state_bounds(cfg)
        self.state_space = spaces.Box(np.tile(low, cfg.n_per_team), np.tile(high, cfg.n_per_team), dtype=np.float32)
        self._seed_rng = np.random.default_rng(seed)
        self.batch: SwarmBatch | None = None
        self._view: RedView | None = None
        self._gone: set[str] = set()  # "keep": destroyed UAVs still listed in `agents`
        self._window: LiveWindow | None = None  # "human": the live view
        self.last_step: StepOut | None = None
        """The simulator's full result of the latest step (events for recorders), None after reset."""
        self.render_labels: Any = None
        """Per-red-agent text drawn by `render` (sequence of n, or mapping agent/index -> str)."""

    # ---- spaces ------------------------------------------------------------------------
    def observation_space(self, agent: str) -> spaces.Space:  # a Box when obs_format="flat"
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
            self.batch = SwarmBatch(self.cfg, num_envs=1, seed=int(self._seed_rng.integers(2**31)), autoreset=False)
            self._view = self.batch.reset()
        else:
            self._view = self.batch.reset(mask=np.ones(1, bool))
        self.agents = self.possible_agents[:]
        self._gone = set()
        self.last_step = None
        return {a: self._observe(a) for a in self.agents}, {a: self._info(a) for a in self.agents}

    def step(self, actions: dict[str, Any]):
        """actions: {agent: int in 0..5} for live agents (missing ones: no-op; a UAV that has
        left is ignored).

        -> (observations, rewards, terminations, truncations, infos), keyed by the agents that
        were in `agents` before this step."""
        if self.batch is None:
            raise RuntimeError("step called before reset")
        if not self.agents:
            raise RuntimeError("the episode is over; call reset")
        joint = np.full((1, self.cfg.n_per_team), NOOP, np.int64)
        for agent, action in actions.items():
            if agent not in self._index:
                raise ValueError(f"action for unknown agent {agent!r}; possible agents: {self.possible_agents}")
            a = _check_action(agent, action)
            if agent in self.agents and agent not in self._gone:
                joint[0, self._index[agent]] = a

        out = self.batch.step(joint)
        assert out.view is not None  # the batch observes unless told not to
        self.last_step, self._view = out, out.view
        listed = self.agents
        alive = out.view.alive[0]
        done, truncated = bool(out.done[0]), bool(out.truncated[0])
        tr = out.transition
        obs, rew, term, trunc, infos = {}, {}, {}, {}, {}
        for agent in listed:
            i = self._index[agent]
            was_gone = agent in self._gone
            died = not alive[i] and not was_gone
            obs[agent] = self._observe(agent)
            rew[agent] = 0.0 if was_gone else float(out.reward[0, i])
            leaves = died and self.dead_agents == "remove"
            term[agent] = leaves or (done and (not truncated or not alive[i]))
            trunc[agent] = done and truncated  # dead ones too: the time limit ends it for all
            infos[agent] = self._info(agent)
            if died:
                infos[agent]["death"] = "shot" if tr.shot_down[0, i] else "crash"
            if done:
                infos[agent].update(
                    outcome=int(out.outcome[0]),
                    red_win=bool(out.outcome[0] > 0),
                    red_lost=int(out.red_lost[0]),
                    blue_lost=int(out.blue_lost[0]),
                    length=int(out.length[0]),
                )
        if done:
            self.agents = []
        elif self.dead_agents == "keep":
            self._gone |= {a for a in listed if not alive[self._index[a]]}
        else:
            self.agents = [a for a in listed if alive[self._index[a]]]
        if self.render_mode == "human":
            self.render()
        return obs, rew, term, trunc, infos

    def _observe(self, agent: str):
        assert self._view is not None  # called by reset and step, which set it
        i = self._index[agent]
        if agent in self._gone or (self.dead_agents == "keep" and not self._view.alive[0, i]):
            o = np.zeros(self._view.obs.shape[-1], np.float32)
        else:
            o = self._view.obs[0, i].copy()
        if self.obs_format == "flat":
            return o
        if self.obs_format == "rllib":
            return {"observations": o, "action_mask": self.action_mask(agent)}
        return {"observation": o, "action_mask": self.action_mask(agent)}

    def action_mask(self, agent: str) -> np.ndarray:
        """(6,) int8, 1 = available, of `agent` now: a destroyed UAV has only the no-op."""
        i = self._index[self._known(agent)]
        if self._view is None:
            raise RuntimeError("action_mask called before reset")
        return self._view.action_mask[0, i].copy()

    def _info(self, agent: str) -> dict:
        return {"action_mask": self.action_mask(agent)} if self.obs_format == "flat" else {}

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

    def render(self, *args: Any, **kwargs: Any) -> np.ndarray | None:
        """(H, W, 3) uint8 frame in "rgb_array" mode; in "human" mode the frame goes to a live
        window (None is returned; on a machine without a display, a warning once and nothing
        shown); None, with a warning, without a render mode. Extra arguments (RLlib passes
        some) are ignored."""
        if self.render_mode is None:
            gymnasium.logger.warn("render called without a render_mode; pass render_mode='rgb_array'")
            return None
        if self._view is None:
            return None
        frame = render_arena(self.snapshot(), self.cfg, labels=self.render_labels)
        if self.render_mode == "rgb_array":
            return frame
        if self._window is None:
            self._window = LiveWindow(self.metadata["render_fps"])
        self._window.show(frame)
        return None

    def close(self) -> None:
        if self._window is not None:
            self._window.close()
            self._window = None


def _check_action(agent: str, action: Any) -> int:
    a = np.asarray(action)
    if a.ndim != 0 or a.dtype.kind not in "iu":
        raise ValueError(f"action for agent {agent!r} must be an integer in 0..{NUM_ACTIONS - 1}, got {action!r}")
    if not 0 <= int(a) < NUM_ACTIONS:
        raise ValueError(
            f"action for agent {agent!r} must be in 0..{NUM_ACTIONS - 1} ({', '.join(ACTION_NAMES)}), got {int(a)}"
        )
    return int(a)


def _observation_space(cfg: SwarmConfig, obs_format: str) -> spaces.Space:
    low, high = observation_bounds(cfg)
    box = spaces.Box(low, high, dtype=np.float32)
    if obs_format == "flat":
        return box
    if obs_format == "rllib":
        return spaces.Dict({"observations": box, "action_mask": spaces.Box(0, 1, (NUM_ACTIONS,), np.int8)})
    return spaces.Dict({"observation": box, "action_mask": spaces.Box(0, 1, (NUM_ACTIONS,), np.int8)})
