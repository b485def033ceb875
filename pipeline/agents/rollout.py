"""The on-policy learners' memory: one rollout of `length` batched steps of every arena.

The counterpart of `buffer.ReplayBuffer` for the PPO family, with the same `add` (a
collector calls either the same way), kept whole and cleared after each update. Row t holds
what all E arenas saw at batched step t (observation, the state where the value reads it,
action mask, alive flags), what the policy sampled there and its log-probability (float32:
the ratio of PPO needs them exactly), and the reward and episode end that followed; for the
h-MAPPO high level a row is one macro decision and keeps the primitive steps it took.
Observations are float32 here: a rollout is small (10v10: 64 x 64 x 10 rows) and is read once.

`rollout(last)` adds the view after the last row (for the value's bootstrap) and hands the
rows to the learner as torch tensors. The rows written so far are part of every checkpoint
(`state_dict`), so a run killed mid-rollout resumes bit for bit.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch


@dataclass(frozen=True)
class Rollout:
    """T batched steps of E arenas with n agents, as CPU tensors."""

    obs: torch.Tensor  # [T + 1, E, n, obs_dim] (row T: the view after the rollout)
    state: torch.Tensor | None  # [T + 1, E, n, state_dim] where the value reads it
    action_mask: torch.Tensor  # [T, E, n, A] bool
    alive: torch.Tensor  # [T, E, n] bool
    last_alive: torch.Tensor  # [E, n] bool, of the view after the rollout
    action: torch.Tensor  # [T, E, n] long, what the policy sampled
    logp: torch.Tensor  # [T, E, n] float32, its log-probability under the acting policy
    reward: torch.Tensor  # [T, E, n]
    done: torch.Tensor  # [T, E] float, 1 = the episode ended with this row
    steps: torch.Tensor | None = None  # [T, E] primitive steps of each decision (macro rollouts)


class RolloutBuffer:
    """`length` rows of E arenas (module docstring)."""

    def __init__(
        self,
        length: int,
        num_envs: int,
        n_agents: int,
        obs_dim: int,
        state_dim: int,
        n_actions: int,
        keep_state: bool,
        keep_steps: bool = False,
    ):
        self.length, self.num_envs = length, num_envs
        shape = (length, num_envs, n_agents)
        self.arrays: dict[str, np.ndarray] = {
            "obs": np.zeros((*shape, obs_dim), np.float32),
            "action_mask": np.zeros((*shape, n_actions), bool),
            "alive": np.zeros(shape, bool),
            "action": np.zeros(shape, np.int64),
            "logp": np.zeros(shape, np.float32),
            "reward": np.zeros(shape, np.float32),
            "done": np.zeros(shape[:2], np.float32),
        }
        if keep_state:
            self.arrays["state"] = np.zeros((*shape, state_dim), np.float32)
        if keep_steps:
            self.arrays["steps"] = np.zeros(shape[:2], np.int32)
        self.t = 0

    def __len__(self) -> int:
        """Transitions (arena-steps or arena-decisions) held."""
        return self.t * self.num_envs

    @property
    def full(self) -> bool:
        return self.t == self.length

    def add(
        self,
        view,
        action: np.ndarray,
        reward: np.ndarray,
        done: np.ndarray,
        steps: np.ndarray | None = None,
        *,
        policy_action: np.ndarray,
        logp: np.ndarray,
    ) -> None:
        """One batched step: the view acted on, what the policy sampled there (`action`, what
        ran, is the replay's; a rollout keeps the sample), and what followed."""
        if self.full:
            raise RuntimeError("the rollout is full: the learner updates and clears it first")
        a, t = self.arrays, self.t
        a["obs"][t] = view.obs
        a["action_mask"][t] = view.action_mask
        a["alive"][t] = view.alive
        a["action"][t] = policy_action
        a["logp"][t] = logp
        a["reward"][t] = reward
        a["done"][t] = done
        if "state" in a:
            a["state"][t] = view.state
        if "steps" in a:
            if steps is None:
                raise ValueError("this rollout keeps each decision's primitive steps")
            a["steps"][t] = steps
        self.t += 1

    def rollout(self, last) -> Rollout:
        """The rows written, with the view `last` after them, as tensors."""
        a, t = self.arrays, self.t

        def rows(name: str) -> torch.Tensor | None:
            return torch.from_numpy(a[name][:t].copy()) if name in a else None

        def with_last(name: str) -> torch.Tensor | None:
            if name not in a:
                return None
            return torch.from_numpy(np.concatenate([a[name][:t], np.asarray(getattr(last, name), np.float32)[None]]))

        return Rollout(
            obs=with_last("obs"),
            state=with_last("state"),
            action_mask=rows("action_mask"),
            alive=rows("alive"),
            last_alive=torch.from_numpy(np.asarray(last.alive, bool).copy()),
            action=rows("action"),
            logp=rows("logp"),
            reward=rows("reward"),
            done=rows("done"),
            steps=rows("steps"),
        )

    def clear(self) -> None:
        self.t = 0

    # ---- checkpoint ----------------------------------------------------------------------
    def state_dict(self) -> dict:
        """The rows written so far, as tensors (a checkpoint holds tensors only)."""
        return {"t": self.t, **{k: torch.from_numpy(v[: self.t].copy()) for k, v in self.arrays.items()}}

    def load_state_dict(self, d: dict) -> None:
        t = int(d["t"])
        for k, v in self.arrays.items():
            if k not in d or tuple(d[k].shape[1:]) != v.shape[1:]:
                raise ValueError(f"a rollout checkpoint of another shape (its {k!r})")
            v[:t] = d[k].numpy()
        self.t = t
