"""Learners, their networks, Gumbel sampling and their memories. The loops that drive them are
in `pipeline.training`, the low-level skills in `pipeline.hierarchy`.

Two families side by side, each a base class and one small file per learner:
- off-policy, `DDPGLearner` (`base.py`, replay in `buffer.py`): i-DDPG and MADDPG on primitive
  actions, the h-MADDPG high level over macros; they differ in `critic_input` (what the critic
  sees);
- on-policy, `PPOLearner` (`ppo.py`, rollouts in `rollout.py`; issue 36): IPPO and MAPPO on
  primitive actions, the h-MAPPO high level over macros; they differ in what the value sees.

`LEARNERS` maps an algorithm name to its class. Every learner also names its action set
(`action_count`), how a run collects its experience (`collector`: primitive steps or macro
decisions) and its memory (`on_policy`); `train.Run` drives either kind the same way.

Importing the package loads no torch: the configs and the learners' names (`configs.py`) are
here at once, the classes, `LEARNERS` and `make_learner` (`learners.py`) on first use (PEP 562),
so that the command line builds `train --help` from the configs without the learners.
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

from pipeline.agents.configs import (
    HIERARCHICAL,
    LEARNER_NAMES,
    ON_POLICY,
    DDPGConfig,
    HierarchyConfig,
    LearnerConfig,
    PPOConfig,
)

if TYPE_CHECKING:
    from pipeline.agents.learners import (
        HMADDPG,
        HMAPPO,
        IDDPG,
        IPPO,
        LEARNERS,
        MADDPG,
        MAPPO,
        DDPGLearner,
        Learner,
        PPOLearner,
        make_learner,
    )

_TORCH_SIDE = (
    "DDPGLearner",
    "HMADDPG",
    "HMAPPO",
    "IDDPG",
    "IPPO",
    "LEARNERS",
    "Learner",
    "MADDPG",
    "MAPPO",
    "PPOLearner",
    "make_learner",
)
"""The names `learners.py` gives, imported with it when one is first asked for."""


def __getattr__(name: str) -> Any:
    if name in _TORCH_SIDE:
        return getattr(importlib.import_module("pipeline.agents.learners"), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


__all__ = [
    "DDPGConfig",
    "DDPGLearner",
    "HIERARCHICAL",
    "HMADDPG",
    "HMAPPO",
    "HierarchyConfig",
    "IDDPG",
    "IPPO",
    "LEARNERS",
    "LEARNER_NAMES",
    "Learner",
    "LearnerConfig",
    "MADDPG",
    "MAPPO",
    "ON_POLICY",
    "PPOConfig",
    "PPOLearner",
    "make_learner",
]
