"""Learners (i-DDPG, MADDPG on primitive actions; the h-MADDPG high level over macros), the
pretrained low-level skills, their training loops and evaluation.

`LEARNERS` maps an algorithm name to its class; every learner shares `DDPGLearner` and
differs only in `critic_input` (what the critic sees) and its action set (`action_count`).
"""

from __future__ import annotations

from pipeline.env import SwarmConfig, obs_dim, state_dim

from .base import DDPGConfig, DDPGLearner
from .hmaddpg import HMADDPG, HierarchyConfig
from .iddpg import IDDPG
from .maddpg import MADDPG

LEARNERS: dict[str, type[DDPGLearner]] = {"iddpg": IDDPG, "maddpg": MADDPG, "hmaddpg": HMADDPG}
HIERARCHICAL = ("hmaddpg",)
"""Learners that choose macros (and run in `hrun.py` over a MacroBatch)."""


def make_learner(algo: str, cfg: DDPGConfig, env: SwarmConfig, seed: int, **options) -> DDPGLearner:
    """A learner sized for the red team of scenario `env`; `options` go to its constructor."""
    if algo not in LEARNERS:
        raise ValueError(f"unknown algorithm {algo!r}; known: {sorted(LEARNERS)}")
    cls = LEARNERS[algo]
    return cls(cfg, env.n_per_team, obs_dim(env), state_dim(env), cls.action_count, seed, **options)


__all__ = ["DDPGConfig", "DDPGLearner", "HIERARCHICAL", "HMADDPG", "HierarchyConfig", "IDDPG", "LEARNERS",
           "MADDPG", "make_learner"]
