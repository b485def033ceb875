"""Stable-Baselines3 (and sb3-contrib's MaskablePPO) over SuperSuit's vector envs.

The scenario already speaks SuperSuit's language: `uav_swarm_v0.parallel_env(obs_format="flat",
dead_agents="keep")` gives a Box observation and a fixed team (the black-death convention), so
`pettingzoo_env_to_vec_env_v1` + `concat_vec_envs_v1(..., base_class="stable_baselines3")` turn
it into an SB3 VecEnv with one row per red UAV (arena-major: rows k*n .. k*n+n-1 are arena k's
red_0 .. red_{n-1}); one policy over the rows is parameter sharing. What the libraries lack, and
`MaskedVecEnv` adds on top of that vector env:

- seeding. SuperSuit's SB3 wrapper forwards `seed()` to a gymnasium vector env that has none,
  so `PPO(..., seed=s)` and `venv.reset(seed=s)` raise AttributeError, and even where it did not,
  it never hands the seed to the reset. Unseeded, every arena is a cloudpickle copy of one env
  with one constructor seed, so all arenas start the same episodes. Here a seed (`seed()`, the
  `reset(seed=)` argument, or the constructor's, default 0) reaches SuperSuit's reset, which
  gives arena k the simulator stream seed + k.
- action masks. In "flat" mode the mask of each row's next observation is in its info (after an
  episode ends SuperSuit merges the next episode's reset info over the final step's, so the
  mask there is already the new episode's); MaskablePPO asks the VecEnv for `action_masks`
  instead, via `has_attr`/`env_method`. A destroyed UAV's row has only the no-op.
- time limits. SuperSuit's SB3 wrapper folds truncation into `done`, so PPO would treat the
  time limit as a terminal state; the info here carries SB3's "TimeLimit.truncated", so SB3
  bootstraps from `terminal_observation` as it does for its own vector envs.

VecMonitor / VecNormalize go outside `MaskedVecEnv` (they pass `action_masks` through).
SuperSuit's multiprocessing (num_cpus > 1) seeds process i's arenas seed + i + j, which overlap
unless each process holds one arena (num_cpus = num_vec_envs). dead_agents="keep" is the black
death that `black_death_v3` would add; that wrapper (SuperSuit 3.11) needs every agent both
terminated and truncated to end an episode, so over this env it steps past the end and fails.
"""

from __future__ import annotations

from typing import Any

import gymnasium
import numpy as np
import supersuit as ss
from stable_baselines3.common.vec_env import VecEnvWrapper
from stable_baselines3.common.vec_env.base_vec_env import (
    VecEnvIndices,
    VecEnvObs,
    VecEnvStepReturn,
)
from supersuit.vector.multiproc_vec import ProcConcatVec, decompress_info
from supersuit.vector.sb3_vector_wrapper import SB3VecEnvWrapper

from pipeline.env import uav_swarm_v0

MASK_METHOD = "action_masks"  # the name sb3-contrib's get_action_masks looks up


class MaskedVecEnv(VecEnvWrapper):
    """SuperSuit's SB3 vector env of uav_swarm_v0, made seedable, mask-aware and time-limit-aware.

    venv: the result of `concat_vec_envs_v1(..., base_class="stable_baselines3")` (or of
    base_class="gymnasium", or a bare `pettingzoo_env_to_vec_env_v1`), over an env with
    dead_agents="keep". seed: the seed of the first reset when none is given (None: a fresh
    one from numpy's global generator, as SB3 does for `seed(None)`).
    """

    def __init__(self, venv: Any, seed: int | None = 0):
        if isinstance(venv, gymnasium.vector.VectorEnv):
            venv = SB3VecEnvWrapper(venv)
        if not isinstance(venv, SB3VecEnvWrapper):
            raise TypeError(
                "MaskedVecEnv wraps SuperSuit's vector env (concat_vec_envs_v1(..., "
                "base_class='stable_baselines3') or a gymnasium VectorEnv from SuperSuit), "
                f"got {type(venv).__name__}; put VecMonitor/VecNormalize outside it"
            )
        # Step and reset go to the gymnasium vector env underneath: it still tells termination
        # from truncation, and its reset takes the seed.
        self._vector = venv.venv
        super().__init__(venv)
        self._next_seed: int | None = _draw_seed() if seed is None else int(seed)
        self._next_options: dict | None = None
        self._masks: np.ndarray | None = None
        self._mask_source = "no reset yet"

    # ---- seeding -----------------------------------------------------------------------
    def seed(self, seed: int | None = None) -> list[int]:
        """Sets the seed of the next reset: SB3's `set_random_seed` calls this before `learn`'s
        first reset, and nothing else would reach SuperSuit. -> [seed]; arena k gets seed + k."""
        self._next_seed = _draw_seed() if seed is None else int(seed)
        return [self._next_seed]

    def set_options(self, options: list[dict] | dict | None = None) -> None:
        # SuperSuit hands one options dict to every arena (the env accepts and ignores it).
        self._next_options = options[0] if isinstance(options, list) else options

    # ---- episode -----------------------------------------------------------------------
    def reset(self, seed: int | None = None, options: dict | None = None) -> VecEnvObs:
        seed = self._next_seed if seed is None else int(seed)
        options = self._next_options if options is None else options
        self._next_seed, self._next_options = None, None
        obs, infos = self._vector.reset(seed=seed, options=options)
        if isinstance(self._vector, ProcConcatVec):
            # SuperSuit's multiprocessing vector env returns its reset infos still compressed.
            infos = decompress_info(self.num_envs, self._vector.idx_starts, infos)
        self.reset_infos = self.venv.reset_infos = list(infos)
        self._keep_masks(obs, infos)
        return obs

    def step_async(self, actions: np.ndarray) -> None:
        self._vector.step_async(actions)

    def step_wait(self) -> VecEnvStepReturn:
        obs, rewards, terms, truncs, infos = self._vector.step_wait()
        terms, truncs = np.asarray(terms, bool), np.asarray(truncs, bool)
        infos = list(infos)
        for i, info in enumerate(infos):
            info["TimeLimit.truncated"] = bool(truncs[i] and not terms[i])
        self._keep_masks(obs, infos)
        return obs, np.asarray(rewards, np.float32), terms | truncs, infos

    # ---- masks -------------------------------------------------------------------------
    def _keep_masks(self, obs: Any, infos: list[dict]) -> None:
        if all("action_mask" in info for info in infos):
            self._masks = np.stack([info["action_mask"] for info in infos]).astype(bool)
            self._mask_source = "infos"
        elif isinstance(obs, dict) and "action_mask" in obs:  # obs_format="dict"
            self._masks = np.asarray(obs["action_mask"]).astype(bool)
            self._mask_source = "observations"
        else:
            self._masks = None
            self._mask_source = (
                "no action_mask in the infos or observations: build the env with obs_format='flat' (or 'dict')"
            )

    def action_masks(self) -> np.ndarray:
        """(num_envs, 6) bool, True = available, of the observation the agents act on now."""
        if self._masks is None:
            raise RuntimeError(f"no action masks: {self._mask_source}")
        return self._masks.copy()

    def has_attr(self, attr_name: str) -> bool:
        return attr_name == MASK_METHOD or self.venv.has_attr(attr_name)

    def env_method(self, method_name: str, *method_args, indices: VecEnvIndices = None, **method_kwargs) -> list[Any]:
        if method_name == MASK_METHOD:
            masks = self.action_masks()
            return [masks[i] for i in self._get_indices(indices)]
        return self.venv.env_method(method_name, *method_args, indices=indices, **method_kwargs)


def make_vec_env(num_vec_envs: int = 1, seed: int | None = 0, num_cpus: int = 0, **kw: Any) -> MaskedVecEnv:
    """The SB3-ready vector env of `num_vec_envs` arenas, one row per red UAV.

    kw: `uav_swarm_v0.parallel_env`'s keywords; obs_format defaults to "flat" (SB3's
    MlpPolicy; "dict" needs MultiInputPolicy) and dead_agents must be "keep", since SuperSuit's
    vector env needs a fixed set of agents.
    """
    kw.setdefault("obs_format", "flat")
    if kw.setdefault("dead_agents", "keep") != "keep":
        raise ValueError(
            f"dead_agents must be 'keep' for SuperSuit's vector env (a fixed set of agents), got {kw['dead_agents']!r}"
        )
    if kw["obs_format"] == "rllib":
        raise ValueError("obs_format='rllib' is RLlib's layout; use 'flat' (or 'dict') with SB3")
    env = uav_swarm_v0.parallel_env(**kw)
    venv = ss.concat_vec_envs_v1(
        ss.pettingzoo_env_to_vec_env_v1(env), num_vec_envs, num_cpus=num_cpus, base_class="stable_baselines3"
    )
    return MaskedVecEnv(venv, seed=seed)


def _draw_seed() -> int:
    return int(np.random.randint(0, 2**31 - 1))
