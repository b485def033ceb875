"""A population of blue teams: each arena's episode is flown by one member, drawn when the
episode starts (robust-swarm training, issue 23).

    SwarmConfig(enemy="mix:heuristic+pursuit+flank*2")   # flank twice as often as the others

The member of arena e's episode k is a function of (seed, e, k) alone, drawn from the arena's
own stream (`rng.OPPONENT`), so a run stays deterministic and an arena replayed alone meets the
same member. Each step every member flies the arenas that drew it, in one batched call over
their sub-state (a loop over the few members, never over arenas); a member may be a
registered scripted team or a published policy (`policy:<sha256>`, which needs `pipeline.zoo`
loaded). A stateful member (h-MADDPG's macro clock) keys its memory by arena id, so the
changing subsets it is called with are no problem.
"""

from __future__ import annotations

import numpy as np

from pipeline.env import rng
from pipeline.env.config import SwarmConfig
from pipeline.env.policies import TeamPolicy, get_enemy
from pipeline.env.registry import ENEMY_LOADERS, mix_members
from pipeline.env.state import SwarmState, select_arenas


class Population:
    """Members (name, team policy) with weights, as one team policy `fn(cfg, state, side)`."""

    def __init__(self, members: list[tuple[str, TeamPolicy]], weights: list[int]):
        if not members or len(members) != len(weights) or min(weights) < 1:
            raise ValueError("a population needs members, each with a positive integer weight")
        self.names = [name for name, _ in members]
        self.teams = [team for _, team in members]
        w = np.asarray(weights, np.float64)
        self.edges = np.cumsum(w)[:-1] / w.sum()  # member k owns [edges[k-1], edges[k])
        self.__name__ = "mix:" + "+".join(self.names)

    def members_of(self, state: SwarmState) -> np.ndarray:
        """[E] the member index flying each arena's current episode."""
        u = rng.uniform(state.seed, state.arena, state.episode, 0, 0, rng.OPPONENT)
        return np.searchsorted(self.edges, u, side="right")

    def __call__(self, cfg: SwarmConfig, state: SwarmState, side: int) -> np.ndarray:
        who = self.members_of(state)
        out = np.zeros((len(who), cfg.n_per_team), np.int64)
        for k, team in enumerate(self.teams):
            idx = np.flatnonzero(who == k)
            if idx.size == len(who):
                return np.asarray(team(cfg, state, side), np.int64)
            if idx.size:
                out[idx] = team(cfg, select_arenas(state, idx), side)
        return out


def load_mix(ref: str, cfg: SwarmConfig | None) -> Population:
    """The loader of `mix:` enemy names: every member resolved (fresh, for stateful ones)."""
    members = mix_members(ref)
    if members is None:
        raise ValueError(f"malformed population mix:{ref}")
    return Population([(name, get_enemy(name, cfg)) for name, _ in members], [w for _, w in members])


ENEMY_LOADERS["mix"] = load_mix
