"""The scenario as a PettingZoo environment module, the way PettingZoo's own environments are
shipped, so its test suite and the libraries built on it find what they expect:

    from pipeline.env import uav_swarm_v0
    env = uav_swarm_v0.parallel_env(n_per_team=3, obstacles=True, max_cycles=200)
    aec = uav_swarm_v0.env(obs_format="flat", dead_agents="keep")

Keywords: every `SwarmConfig` field (n_per_team, obstacles, enemy, ...); `max_cycles`, the
episode length, which is `max_steps` (giving both with different values is an error);
`render_mode` ("human" or "rgb_array"); `obs_format` ("dict", "flat" or "rllib") and
`dead_agents` ("remove" or "keep"), described in `pipeline.env.parallel`; and `seed`, the
stream of a first `reset()` without one.
"""

from __future__ import annotations

from typing import Any

from pettingzoo.utils import parallel_to_aec, wrappers

from pipeline.core.errors import ConfigError
from pipeline.env.config import SwarmConfig
from pipeline.env.parallel import SwarmParallelEnv

ENV_KEYS = ("render_mode", "obs_format", "dead_agents", "seed")


def config_of(**kw: Any) -> tuple[SwarmConfig, dict[str, Any]]:
    """(the scenario, the env's own keywords) of `parallel_env(**kw)`'s keywords."""
    own = {k: kw.pop(k) for k in ENV_KEYS if k in kw}
    max_cycles = kw.pop("max_cycles", None)
    if max_cycles is not None:
        if "max_steps" in kw and kw["max_steps"] != max_cycles:
            raise ConfigError(
                f"max_cycles={max_cycles!r} and max_steps={kw['max_steps']!r} disagree: "
                f"both are the episode length; give one"
            )
        kw["max_steps"] = max_cycles
    return SwarmConfig(**kw), own


def parallel_env(**kw: Any) -> SwarmParallelEnv:
    """The ParallelEnv over the red team (PettingZoo's parallel API)."""
    cfg, own = config_of(**kw)
    return SwarmParallelEnv(cfg, **own)


def raw_env(**kw: Any):
    """The AEC env, unwrapped (PettingZoo's `raw_env` convention)."""
    return parallel_to_aec(parallel_env(**kw))


def env(**kw: Any):
    """The AEC env with PettingZoo's usual checks (order enforcing, out-of-bounds actions)."""
    return wrappers.OrderEnforcingWrapper(wrappers.AssertOutOfBoundsWrapper(raw_env(**kw)))
