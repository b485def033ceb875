"""The on-policy learners' memory: one rollout of `length` batched steps of every arena.

The counterpart of `buffer.ReplayBuffer` for the PPO family, with the same `add` (a
collector calls either the same way), kept whole and cleared after each update. Row t holds
what all E arenas saw at batched step t (observation, the state where the value reads it,
action mask, alive flags), what the policy sampled there and its log-probability (float32:
the ratio of PPO needs them exactly), and the reward and episode end that followed; for the
h-MAPPO high level a row is one macro decision and keeps the primitive steps it took.
Observations are float32 here: a rollout is small (10v10: 64 x 64 x 10 rows) and is read once.

A recurrent learner's rows also keep the hidden states its actor and value acted from
([2, n, H] per arena, float32; `hidden`), so that its update can run the networks again over
chunks of rows from the states stored with their first rows (`sequences`, `ppo.py`).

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
    hidden: torch.Tensor | None = None  # [T, E, 2, n, H] float32 the states acted from (recurrent)
    teacher: torch.Tensor | None = None  # [T, E, n] long, the teacher's action (kickstarting)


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
        hidden: int | None = None,
        teacher: bool = False,
    ):
        """`hidden`: the width H of a recurrent learner's states (kept per row), else None;
        `teacher`: keep the teacher's action of each row (`PPOConfig.teacher`)."""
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
        if hidden is not None:
            self.arrays["hidden"] = np.zeros((*shape[:2], 2, n_agents, hidden), np.float32)
        if teacher:
            self.arrays["teacher"] = np.zeros(shape, np.int64)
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
        hidden: np.ndarray | None = None,
        teacher: np.ndarray | None = None,
    ) -> None:
        """One batched step: the view acted on, what the policy sampled there (`action`, what
        ran, is the replay's; a rollout keeps the sample), the states [E, 2, n, H] it acted
        from where it is recurrent, the teacher's actions [E, n] where it has one, and what
        followed."""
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
        if "hidden" in a:
            if hidden is None:
                raise ValueError("this rollout keeps the hidden states a recurrent policy acted from")
            a["hidden"][t] = hidden
        if "teacher" in a:
            if teacher is None:
                raise ValueError("this rollout keeps the teacher's action of each row")
            a["teacher"][t] = teacher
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
            hidden=rows("hidden"),
            teacher=rows("teacher"),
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


def sequences(r: Rollout, length: int, rows: dict[str, torch.Tensor]) -> dict[str, torch.Tensor]:
    """Per-row tensors [T, E, ...] of a recurrent rollout as C * E sequences of `length` rows of
    one arena, [C * E, length, ...] (sequence c * E + e holds rows c * length .. (c + 1) *
    length - 1 of arena e; C = ceil(T / length)), with `h0` [C * E, 2, n, H] the states stored
    with each sequence's first row and `reset` [C * E, length] where an episode begins (the row
    after a done). Rows past T pad the last chunk: zeros (their `live` weight too), and ones in
    the action mask ("mask"), so that their logits stay finite."""
    T, E = r.done.shape
    C = -(-T // length)
    assert r.hidden is not None  # a recurrent learner's rollout keeps the states it acted from

    def cut(x: torch.Tensor, fill: float | bool = 0) -> torch.Tensor:
        if C * length > T:
            x = torch.cat([x, torch.full((C * length - T, *x.shape[1:]), fill, dtype=x.dtype)])
        return x.reshape(C, length, *x.shape[1:]).transpose(1, 2).reshape(C * E, length, *x.shape[2:])

    start = torch.cat([torch.zeros(1, E), r.done[:-1]]) > 0
    out = {k: cut(v, True if k == "mask" else 0) for k, v in rows.items()}
    return {**out, "reset": cut(start), "h0": r.hidden[::length].reshape(C * E, *r.hidden.shape[2:])}
