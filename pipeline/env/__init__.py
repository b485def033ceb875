"""The UAV swarm confrontation scenario: batched simulator, observations, PettingZoo face."""

from .batch import StepOut, SwarmBatch
from .config import ACTION_NAMES, NUM_ACTIONS, SwarmConfig
from .observe import RedView, obs_dim, state_dim
from .policies import ENEMY_POLICIES, get_enemy, register_enemy


def parallel_env(cfg: SwarmConfig | None = None, render_mode: str | None = None, **kwargs):
    """The PettingZoo ParallelEnv over the red team (imported lazily: pettingzoo is heavy)."""
    from .parallel import SwarmParallelEnv
    return SwarmParallelEnv(cfg, render_mode=render_mode, **kwargs)


__all__ = ["ACTION_NAMES", "ENEMY_POLICIES", "NUM_ACTIONS", "RedView", "StepOut", "SwarmBatch",
           "SwarmConfig", "get_enemy", "obs_dim", "parallel_env", "register_enemy", "state_dim"]
