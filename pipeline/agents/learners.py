"""Every learner class by its name (`LEARNERS`), and `make_learner`: the torch side of
`pipeline.agents`, imported when a learner is first asked for (the package's `__getattr__`).
The names and their kinds are `configs.py`'s, without torch; a test holds them to the classes.
"""

from __future__ import annotations

from pipeline.agents.base import DDPGLearner
from pipeline.agents.configs import LearnerConfig
from pipeline.agents.hmaddpg import HMADDPG
from pipeline.agents.hmappo import HMAPPO
from pipeline.agents.iddpg import IDDPG
from pipeline.agents.ippo import IPPO
from pipeline.agents.maddpg import MADDPG
from pipeline.agents.mappo import MAPPO
from pipeline.agents.ppo import PPOLearner
from pipeline.env import SwarmConfig, obs_dim, state_dim

Learner = DDPGLearner | PPOLearner

LEARNERS: dict[str, type[Learner]] = {
    "iddpg": IDDPG,
    "maddpg": MADDPG,
    "hmaddpg": HMADDPG,
    "ippo": IPPO,
    "mappo": MAPPO,
    "hmappo": HMAPPO,
}


def make_learner(algo: str, cfg: LearnerConfig, env: SwarmConfig, seed: int, **options) -> Learner:
    """A learner sized for the red team of scenario `env` (`cfg` of its family: a run's
    `TrainConfig.learner_config`); `options` go to its constructor."""
    if algo not in LEARNERS:
        raise ValueError(f"unknown algorithm {algo!r}; known: {sorted(LEARNERS)}")
    cls = LEARNERS[algo]
    return cls(cfg, env.n_per_team, obs_dim(env), state_dim(env), cls.action_count, seed, **options)  # type: ignore[arg-type]
