"""Learners (i-DDPG, MADDPG on primitive actions; the h-MADDPG high level over macros), their
networks, Gumbel sampling and the replay buffer. The loops that drive them are in
`pipeline.training`, the low-level skills in `pipeline.hierarchy`.

`LEARNERS` maps an algorithm name to its class; every learner shares `DDPGLearner` and
differs only in `critic_input` (what the critic sees), its action set (`action_count`) and
how a run collects its experience (`collector`: primitive steps or macro decisions).
"""

from __future__ import annotations

from pipeline.agents.base import DDPGConfig, DDPGLearner
from pipeline.agents.hmaddpg import HMADDPG, HierarchyConfig
from pipeline.agents.iddpg import IDDPG
from pipeline.agents.maddpg import MADDPG
from pipeline.env import SwarmConfig, obs_dim, state_dim

LEARNERS: dict[str, type[DDPGLearner]] = {"iddpg": IDDPG, "maddpg": MADDPG, "hmaddpg": HMADDPG}
HIERARCHICAL = tuple(name for name, cls in LEARNERS.items() if cls.collector == "macro")
"""Learners that choose macros (their `collector` is "macro": a run steps them over a
MacroBatch, `pipeline.training.collectors.MacroCollector`)."""


def make_learner(algo: str, cfg: DDPGConfig, env: SwarmConfig, seed: int, **options) -> DDPGLearner:
    """A learner sized for the red team of scenario `env`; `options` go to its constructor."""
    if algo not in LEARNERS:
        raise ValueError(f"unknown algorithm {algo!r}; known: {sorted(LEARNERS)}")
    cls = LEARNERS[algo]
    return cls(cfg, env.n_per_team, obs_dim(env), state_dim(env), cls.action_count, seed, **options)


__all__ = [
    "DDPGConfig",
    "DDPGLearner",
    "HIERARCHICAL",
    "HMADDPG",
    "HierarchyConfig",
    "IDDPG",
    "LEARNERS",
    "MADDPG",
    "make_learner",
]
