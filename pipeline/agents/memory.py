"""A recurrent learner's hidden states, held by whoever flies it, per arena.

One learner acts at once in training, in greedy evaluation and as an opponent in leagues and
cross-play, each on its own batch of arenas, and a population or league calls a team on a
changing subset of its arenas (the arenas that drew it). So the hidden state is not the
learner's: each caller holds a `Memory` (`learner.memory()`) and passes it to every `act`,
which reads the state of the view's arenas from it and writes their next one back.

A `Memory` maps an arena's id in its stream (`RedView.arena`, from `SwarmState.arena`) to the
episode it last acted in and its hidden state [2, n, H] (the actor's, then the value's). An
arena starts from zeros at its episode's start (t = 0), and wherever it is new or its stored
episode is not the view's, so the state never leaks from one episode into the next, nor from
one batch of episodes into another that reuses the arena ids. Arenas the call leaves out keep
their state. No loop over arenas: a sorted id array and `searchsorted`.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import torch


class Memory:
    """Each arena's (episode, hidden [2, n, H]) (module docstring)."""

    def __init__(self, n_agents: int, width: int):
        self.arena = np.zeros(0, np.int64)  # [K] sorted ids of the arenas seen
        self.episode = np.zeros(0, np.int64)  # [K] the episode each last acted in
        self.hidden = np.zeros((0, 2, n_agents, width), np.float32)  # [K, 2, n, H] its state after it

    def __len__(self) -> int:
        return len(self.arena)

    def recall(self, arena: np.ndarray, episode: np.ndarray, t: np.ndarray) -> np.ndarray:
        """[E, 2, n, H] the state the arenas act from: zeros at an episode's start, for an arena
        not seen before, or seen in another episode."""
        out = np.zeros((len(arena), *self.hidden.shape[1:]), np.float32)
        at, seen = self._find(arena)
        if seen.any():
            keep = seen & (self.episode[at] == episode) & (np.asarray(t) > 0)
            out[keep] = self.hidden[at[keep]]
        return out

    def store(self, arena: np.ndarray, episode: np.ndarray, hidden: np.ndarray) -> None:
        """Set the state [E, 2, n, H] of each arena (distinct ids), in `episode` [E]."""
        arena, episode = np.asarray(arena, np.int64), np.asarray(episode, np.int64)
        at, seen = self._find(arena)
        self.episode[at[seen]] = episode[seen]
        self.hidden[at[seen]] = hidden[seen]
        if not seen.all():
            new = ~seen
            ids = np.concatenate([self.arena, arena[new]])
            order = np.argsort(ids, kind="stable")
            self.arena = ids[order]
            self.episode = np.concatenate([self.episode, episode[new]])[order]
            self.hidden = np.concatenate([self.hidden, hidden[new].astype(np.float32)])[order]

    def _find(self, arena: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(row, seen) [E]: where each id is stored, and whether it is."""
        if not len(self.arena):
            return np.zeros(len(arena), np.int64), np.zeros(len(arena), bool)
        at = np.minimum(np.searchsorted(self.arena, arena), len(self.arena) - 1)
        return at, self.arena[at] == arena

    # ---- checkpoint ----------------------------------------------------------------------
    def state_dict(self) -> dict[str, torch.Tensor]:
        """As tensors (a checkpoint holds tensors only): a run that flies a recurrent team
        resumes its hidden states bit for bit."""
        return {k: torch.from_numpy(getattr(self, k).copy()) for k in ("arena", "episode", "hidden")}

    def load_state_dict(self, d: dict[str, Any]) -> None:
        """A `state_dict`, its tensors or their numpy copies (`league._convert`)."""
        if tuple(d["hidden"].shape[1:]) != self.hidden.shape[1:]:
            raise ValueError(
                f"a memory of hidden states {tuple(d['hidden'].shape[1:])}, expected {self.hidden.shape[1:]}"
            )
        self.arena = _array(d["arena"], np.int64)
        self.episode = _array(d["episode"], np.int64)
        self.hidden = _array(d["hidden"], np.float32)


def _array(x: Any, dtype) -> np.ndarray:
    """A copy of a tensor or array as a numpy array of `dtype`."""
    return np.array(x.numpy() if isinstance(x, torch.Tensor) else x, dtype)
