"""The UAV swarm confrontation scenario: batched simulator, observations, PettingZoo face."""

from pipeline.env.batch import StepOut, SwarmBatch
from pipeline.env.config import ACTION_NAMES, NUM_ACTIONS, SCALES, SwarmConfig
from pipeline.env.observe import RedView, obs_dim, state_dim
from pipeline.env.policies import ENEMY_POLICIES, get_enemy, register_enemy
from pipeline.env import population, tactics  # noqa: F401  (register the panel's tactics and the mix: loader)


def parallel_env(cfg: SwarmConfig | None = None, render_mode: str | None = None, **kwargs):
    """The PettingZoo ParallelEnv over the red team (imported lazily: pettingzoo is heavy)."""
    from pipeline.env.parallel import SwarmParallelEnv

    return SwarmParallelEnv(cfg, render_mode=render_mode, **kwargs)


__all__ = [
    "ACTION_NAMES",
    "ENEMY_POLICIES",
    "NUM_ACTIONS",
    "RedView",
    "SCALES",
    "StepOut",
    "SwarmBatch",
    "SwarmConfig",
    "get_enemy",
    "obs_dim",
    "parallel_env",
    "register_enemy",
    "state_dim",
]
