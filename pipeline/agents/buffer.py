"""Replay buffer for E arenas stepped together: a numpy ring of batched rows.

Row j holds what all E arenas saw and did at batched step j: the red view (observation,
critic state, action mask, alive flags) and the action, reward and episode end that
followed. The next view of a transition is row j + 1, so observations are stored once
[ours]; where row j ended an episode, row j + 1 already shows the next episode, but a
terminal transition never bootstraps, so that next view is multiplied by zero. The time
limit is a rule of the game and t/T is observed, so it is a true terminal as well.

Observations and states are stored as float16 by default [ours] to halve the memory
(10v10 at 500k transitions: 4.9 GB instead of 9.8 GB); features are normalised to O(1), so
the rounding (about 5e-4 relative) is far below anything the networks resolve. With
`state="concat"` the critic state (o_1, ..., o_n) is rebuilt from the stored observations and
with `state="none"` (i-DDPG) it is not kept at all. With `zero_dead_state` a sampled stored
state is zero where its agent is dead (the learner's death mask, applied to the gathered
float16 rows: the same values, for a fraction of the cost of masking the float32 batch).

For the h-MADDPG high level a row is one macro decision of every arena (its view, the macros,
R_t summed over the interval) and, with `steps=True`, the primitive steps each transition took
(for SMDP discounting); the next row is the next decision's view, as above.

Rows are exported and imported by range, so a checkpoint writes only the rows added since
the previous one (see `pipeline/core/checkpoint.py`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

STATE_MODES = ("store", "concat", "none")


@dataclass(frozen=True)
class Batch:
    """A minibatch of B transitions with every agent, as float32/bool/long tensors."""

    obs: torch.Tensor  # [B, n, obs_dim]
    state: torch.Tensor | None  # [B, n, state_dim] (None when the learner needs none)
    action: torch.Tensor  # [B, n] long
    action_mask: torch.Tensor  # [B, n, A] bool
    alive: torch.Tensor  # [B, n] bool
    reward: torch.Tensor  # [B, n]
    done: torch.Tensor  # [B] float, 1 = the episode ended with this transition
    next_obs: torch.Tensor  # [B, n, obs_dim]
    next_state: torch.Tensor | None
    next_action_mask: torch.Tensor  # [B, n, A] bool
    next_alive: torch.Tensor  # [B, n] bool
    steps: torch.Tensor | None = None  # [B] primitive steps the transition took (macro buffers)
    state_zeroed: bool = False  # state/next_state already hold zeros where the agent is dead


class ReplayBuffer:
    """Ring of `capacity // num_envs` batched rows of `num_envs` transitions each."""

    def __init__(
        self,
        capacity: int,
        num_envs: int,
        n_agents: int,
        obs_dim: int,
        state_dim: int,
        n_actions: int,
        state: str = "store",
        dtype: str = "float16",
        steps: bool = False,
        zero_dead_state: bool = False,
    ):
        if state not in STATE_MODES:
            raise ValueError(f"state must be one of {STATE_MODES}, got {state!r}")
        if capacity < 2 * num_envs:
            raise ValueError(f"capacity {capacity} must hold at least two rows of {num_envs} arenas")
        self.rows = capacity // num_envs
        self.num_envs, self.n_agents, self.state_mode = num_envs, n_agents, state
        self.zero_dead_state = zero_dead_state and state == "store"
        self.obs_dim, self.state_dim = obs_dim, state_dim
        self.written = 0  # batched rows ever added
        shape = (self.rows, num_envs, n_agents)
        fdt = np.dtype(dtype)
        self.arrays: dict[str, np.ndarray] = {  # np.zeros is lazy: pages cost memory once written
            "obs": np.zeros(shape + (obs_dim,), fdt),
            "action_mask": np.zeros(shape + (n_actions,), np.bool_),
            "alive": np.zeros(shape, np.bool_),
            "action": np.zeros(shape, np.int8),
            "reward": np.zeros(shape, np.float32),
            "done": np.zeros(shape[:2], np.bool_),
        }
        if state == "store":
            self.arrays["state"] = np.zeros(shape + (state_dim,), fdt)
        if steps:  # macro transitions: steps each one took
            self.arrays["steps"] = np.zeros(shape[:2], np.int16)
        # Flat torch views [rows * E, ...] sharing the numpy memory, for fast gathers.
        self._flat = {k: torch.from_numpy(v.reshape((-1,) + v.shape[2:])) for k, v in self.arrays.items()}

    @property
    def capacity(self) -> int:
        return self.rows * self.num_envs

    def __len__(self) -> int:
        """Transitions that can be sampled (the newest row waits for its next view)."""
        return max(min(self.written, self.rows) - 1, 0) * self.num_envs

    def add(
        self, view, action: np.ndarray, reward: np.ndarray, done: np.ndarray, steps: np.ndarray | None = None
    ) -> None:
        """One batched step: the view it acted on, actions [E, n], rewards [E, n], done [E]
        (and, in a buffer made with `steps=True`, the primitive steps [E] it took)."""
        j = self.written % self.rows
        a = self.arrays
        _store(a["obs"][j], view.obs)
        if self.state_mode == "store":
            _store(a["state"][j], view.state)
        a["action_mask"][j] = view.action_mask
        a["alive"][j] = view.alive
        a["action"][j] = action
        a["reward"][j] = reward
        a["done"][j] = done
        if "steps" in a:
            if steps is None:
                raise ValueError("this buffer keeps the steps of each transition: pass steps=")
            a["steps"][j] = steps
        self.written += 1

    def sample(self, batch_size: int, rng: np.random.Generator) -> Batch:
        if len(self) == 0:
            raise ValueError("cannot sample from a buffer with fewer than two rows")
        first = max(0, self.written - self.rows)
        k = rng.integers(0, len(self), size=batch_size)
        row, env = first + k // self.num_envs, k % self.num_envs
        now = torch.from_numpy((row % self.rows) * self.num_envs + env)
        nxt = torch.from_numpy(((row + 1) % self.rows) * self.num_envs + env)
        f = self._flat

        def get(name: str, idx: torch.Tensor) -> torch.Tensor:
            return f[name].index_select(0, idx)

        obs, next_obs = get("obs", now).float(), get("obs", nxt).float()
        return Batch(
            obs=obs,
            state=self._state(now, obs),
            action=get("action", now).long(),
            action_mask=get("action_mask", now),
            alive=get("alive", now),
            reward=get("reward", now),
            done=f["done"].index_select(0, now).float(),
            next_obs=next_obs,
            next_state=self._state(nxt, next_obs),
            next_action_mask=get("action_mask", nxt),
            next_alive=get("alive", nxt),
            steps=f["steps"].index_select(0, now).long() if "steps" in f else None,
            state_zeroed=self.zero_dead_state,
        )

    def _state(self, idx: torch.Tensor, obs: torch.Tensor) -> torch.Tensor | None:
        if self.state_mode == "store":
            state = self._flat["state"].index_select(0, idx)
            if self.zero_dead_state:  # x * 1 = x and x * 0 = +-0, in float16 as in float32
                state.mul_(self._flat["alive"].index_select(0, idx)[..., None])
            return state.float()
        if self.state_mode == "concat":
            b, n, d = obs.shape
            return obs.reshape(b, 1, n * d).expand(b, n, n * d)
        return None

    # ---- persistence -----------------------------------------------------------------
    def export_rows(self, start: int, stop: int) -> dict[str, np.ndarray]:
        """Copies of batched rows [start, stop) (absolute row numbers still in the ring)."""
        if not (max(0, self.written - self.rows) <= start <= stop <= self.written):
            raise ValueError(
                f"rows [{start}, {stop}) are not in the buffer "
                f"(it holds [{max(0, self.written - self.rows)}, {self.written}))"
            )
        idx = np.arange(start, stop) % self.rows
        return {k: v[idx] for k, v in self.arrays.items()}

    def import_rows(self, start: int, arrays: dict[str, np.ndarray]) -> None:
        """Write exported rows back at their absolute position; `written` follows the last one."""
        if set(arrays) != set(self.arrays):
            raise ValueError(f"buffer rows have fields {sorted(arrays)}, expected {sorted(self.arrays)}")
        count = len(next(iter(arrays.values())))
        idx = np.arange(start, start + count) % self.rows
        for k, v in arrays.items():
            if v.shape[1:] != self.arrays[k].shape[1:] or v.dtype != self.arrays[k].dtype:
                raise ValueError(
                    f"buffer field {k!r}: got {v.dtype}{v.shape}, "
                    f"expected {self.arrays[k].dtype}(*, {self.arrays[k].shape[1:]})"
                )
            self.arrays[k][idx] = v
        self.written = max(self.written, start + count)


def _store(dst: np.ndarray, src: np.ndarray) -> None:
    """dst[...] = src. float32 -> float16 goes through torch: its vectorised conversion is
    about 20x faster than numpy's and rounds the same way (IEEE round-to-nearest-even)."""
    src = np.asarray(src)
    if src.dtype == np.float32 and dst.dtype == np.float16 and src.shape == dst.shape:
        torch.from_numpy(dst).copy_(torch.from_numpy(src))
    else:
        dst[...] = src
