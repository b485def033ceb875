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

The ring lives on the host by default: a learner on a GPU takes each sampled array over in one
transfer (`Batch.to`). With `device=` it is a set of torch tensors on that device instead [an
option, for a GPU with memory to spare beside the other runs]: a step's rows go over as they
are added, the sampled indices in one transfer, and sampling gathers there. Either way the
rows, the samples and the float16 rounding are the same.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Any

import numpy as np
import torch

from pipeline.core.device import to_device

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

    def to(self, device: torch.device) -> Batch:
        """The batch on `device`, one transfer per array (`to_device`: none where it is there
        already); a state that is a view of the observations (`state="concat"`) is made again
        from the transferred observations instead of travelling n times over."""
        arrays = {f.name: getattr(self, f.name) for f in dataclasses.fields(self) if f.name not in _FOLLOWERS}
        moved = {k: to_device(v, device) for k, v in arrays.items() if isinstance(v, torch.Tensor)}
        return dataclasses.replace(
            self,
            **moved,
            state=_follow(self.state, self.obs, moved["obs"]),
            next_state=_follow(self.next_state, self.next_obs, moved["next_obs"]),
        )


_FOLLOWERS = ("state", "next_state")
"""The fields `Batch.to` moves after the observations they may view."""


def _follow(state: torch.Tensor | None, obs: torch.Tensor, moved_obs: torch.Tensor) -> torch.Tensor | None:
    """`state` on the device of `moved_obs`: rebuilt from it where `state` views `obs`."""
    if state is None:
        return None
    if state.data_ptr() == obs.data_ptr():  # the concatenated observations, expanded
        if moved_obs is obs:
            return state
        b, n, d = moved_obs.shape
        return moved_obs.reshape(b, 1, n * d).expand(b, n, n * d)
    return to_device(state, moved_obs.device)


def _fields(
    rows: int,
    num_envs: int,
    n_agents: int,
    obs_dim: int,
    state_dim: int,
    n_actions: int,
    state: str,
    dtype: str,
    steps: bool,
) -> dict[str, tuple[tuple[int, ...], np.dtype]]:
    """Each array of the ring: its shape and dtype."""
    shape = (rows, num_envs, n_agents)
    fdt = np.dtype(dtype)
    fields = {
        "obs": (shape + (obs_dim,), fdt),
        "action_mask": (shape + (n_actions,), np.dtype(np.bool_)),
        "alive": (shape, np.dtype(np.bool_)),
        "action": (shape, np.dtype(np.int8)),
        "reward": (shape, np.dtype(np.float32)),
        "done": (shape[:2], np.dtype(np.bool_)),
    }
    if state == "store":
        fields["state"] = (shape + (state_dim,), fdt)
    if steps:  # macro transitions: steps each one took
        fields["steps"] = (shape[:2], np.dtype(np.int16))
    return fields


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
        device: str | None = None,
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
        fields = _fields(self.rows, num_envs, n_agents, obs_dim, state_dim, n_actions, state, dtype, steps)
        self.dtypes = {k: dt for k, (_, dt) in fields.items()}
        self.device = None if device is None else torch.device(device)
        # np.zeros is lazy: pages cost memory once written
        self.arrays: dict[str, Any] = {k: self._zeros(sh, dt) for k, (sh, dt) in fields.items()}
        # Flat views [rows * E, ...] of the same memory, for fast gathers.
        self._flat = {k: self._tensor(v).reshape((-1,) + tuple(v.shape[2:])) for k, v in self.arrays.items()}

    @staticmethod
    def footprint(
        capacity: int,
        num_envs: int,
        n_agents: int,
        obs_dim: int,
        state_dim: int,
        n_actions: int,
        state: str = "store",
        dtype: str = "float16",
        steps: bool = False,
    ) -> int:
        """Bytes the ring of these arguments takes once every row is written (the device ring
        takes them at once)."""
        fields = _fields(capacity // num_envs, num_envs, n_agents, obs_dim, state_dim, n_actions, state, dtype, steps)
        return sum(int(np.prod(shape)) * dt.itemsize for shape, dt in fields.values())

    def _zeros(self, shape: tuple[int, ...], dtype: np.dtype) -> Any:
        if self.device is None:
            return np.zeros(shape, dtype)
        return torch.zeros(shape, dtype=torch.from_numpy(np.zeros(0, dtype)).dtype, device=self.device)

    def _tensor(self, v: Any) -> torch.Tensor:
        return torch.from_numpy(v) if self.device is None else v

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
        put = _store if self.device is None else _store_tensor
        a = self.arrays
        put(a["obs"][j], view.obs)
        if self.state_mode == "store":
            put(a["state"][j], view.state)
        put(a["action_mask"][j], view.action_mask)
        put(a["alive"][j], view.alive)
        put(a["action"][j], action)
        put(a["reward"][j], reward)
        put(a["done"][j], done)
        if "steps" in a:
            if steps is None:
                raise ValueError("this buffer keeps the steps of each transition: pass steps=")
            put(a["steps"][j], steps)
        self.written += 1

    def sample(self, batch_size: int, rng: np.random.Generator) -> Batch:
        if len(self) == 0:
            raise ValueError("cannot sample from a buffer with fewer than two rows")
        first = max(0, self.written - self.rows)
        k = rng.integers(0, len(self), size=batch_size)
        row, env = first + k // self.num_envs, k % self.num_envs
        now = torch.from_numpy((row % self.rows) * self.num_envs + env)
        nxt = torch.from_numpy(((row + 1) % self.rows) * self.num_envs + env)
        if self.device is not None:  # one transfer of both index vectors
            now, nxt = to_device(torch.stack([now, nxt]), self.device).unbind(0)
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
        if self.device is None:
            return {k: v[idx] for k, v in self.arrays.items()}
        where = torch.from_numpy(idx).to(self.device)
        return {k: v.index_select(0, where).cpu().numpy() for k, v in self.arrays.items()}

    def import_rows(self, start: int, arrays: dict[str, np.ndarray]) -> None:
        """Write exported rows back at their absolute position; `written` follows the last one."""
        if set(arrays) != set(self.arrays):
            raise ValueError(f"buffer rows have fields {sorted(arrays)}, expected {sorted(self.arrays)}")
        count = len(next(iter(arrays.values())))
        idx = np.arange(start, start + count) % self.rows
        for k, v in arrays.items():
            expected = tuple(self.arrays[k].shape[1:])
            if v.shape[1:] != expected or v.dtype != self.dtypes[k]:
                raise ValueError(
                    f"buffer field {k!r}: got {v.dtype}{v.shape}, expected {self.dtypes[k]}(*, {expected})"
                )
            if self.device is None:
                self.arrays[k][idx] = v
            else:
                self.arrays[k][torch.from_numpy(idx).to(self.device)] = torch.from_numpy(v).to(self.device)
        self.written = max(self.written, start + count)


def _store(dst: np.ndarray, src: np.ndarray) -> None:
    """dst[...] = src. float32 -> float16 goes through torch: its vectorised conversion is
    about 20x faster than numpy's and rounds the same way (IEEE round-to-nearest-even)."""
    src = np.asarray(src)
    if src.dtype == np.float32 and dst.dtype == np.float16 and src.shape == dst.shape:
        torch.from_numpy(dst).copy_(torch.from_numpy(src))
    else:
        dst[...] = src


def _store_tensor(dst: torch.Tensor, src: np.ndarray) -> None:
    """dst[...] = src for a ring on a device: one transfer, converted as numpy would (float32
    -> float16 rounds to nearest even there too)."""
    dst.copy_(torch.from_numpy(np.ascontiguousarray(src)))
