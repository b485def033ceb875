"""Learners on primitive actions (i-DDPG, MADDPG), their training loop and evaluation.

`LEARNERS` maps an algorithm name to its class; every learner shares `DDPGLearner` and
differs only in `critic_input` (what the critic sees).
"""

from __future__ import annotations

from pipeline.env import NUM_ACTIONS, SwarmConfig, obs_dim, state_dim

from .base import DDPGConfig, DDPGLearner
from .iddpg import IDDPG
from .maddpg import MADDPG

LEARNERS: dict[str, type[DDPGLearner]] = {"iddpg": IDDPG, "maddpg": MADDPG}


def make_learner(algo: str, cfg: DDPGConfig, env: SwarmConfig, seed: int) -> DDPGLearner:
    """A learner sized for the red team of scenario `env`."""
    if algo not in LEARNERS:
        raise ValueError(f"unknown algorithm {algo!r}; known: {sorted(LEARNERS)}")
    return LEARNERS[algo](cfg, env.n_per_team, obs_dim(env), state_dim(env), NUM_ACTIONS, seed)


__all__ = ["DDPGConfig", "DDPGLearner", "IDDPG", "LEARNERS", "MADDPG", "make_learner"]
