"""The TorchRL peer of our MAPPO in `make bench` (issue 36, "a peer in the bench"): TorchRL's
own multi-agent PPO pipeline, as its multi-agent PPO tutorial builds it, on our scenario,
timed the way `pipeline.analysis.throughput` times ours.

    peer_throughput(10, seconds=2.0)  # {"env_steps_per_s": ..., "update_share": ..., ...}

The pipeline, piece by piece, with our MAPPO's settings (`train_config("mappo").ppo`):

- env: `num_envs` (64, our arenas) copies of `uav_swarm_v0.parallel_env(n_per_team=n)`, each
  through `PettingZooWrapper(use_mask=False, done_on_any=False)` with `dead_agents="keep"`
  (BenchMARL's convention, docs/clients.md): the team keeps its shape, so the loss needs no
  per-agent mask, which the tutorial's loss has no place for. The same seed flies the same
  episode under "keep" as under "remove", so the simulator's work is the same as ours.
- copies in a `SerialEnv`, not a `ParallelEnv`: the budget is one core, as ours runs (one
  process, one torch thread). A `ParallelEnv` of N workers would time-slice them on that core
  and add its shared-memory hand-offs and pipe round trips to every step, so it can only be
  slower there; on many cores it would be measuring more CPUs than ours gets. 64 copies batch
  the policy's forward pass as widely as our 64 arenas do; the rest of a step is paid per
  copy whatever their number (profiled at 3v3, our env's own step is about a third of it, the
  wrapper's and SerialEnv's TensorDict and spec work the rest).
- collector: `Collector` (0.15's name for `SyncDataCollector`), frames_per_batch = rollout x
  copies = 4,096 arena-steps (64 steps of each copy, our rollout), random exploration.
- networks: actor and critic `MultiAgentMLP(depth=2, num_cells=64, share_params=True)`, ReLU
  as our `networks.MLP`; the actor decentralised on the agent's observation into a
  `ProbabilisticActor` with `MaskedCategorical` on ("red", "action_mask"); the critic
  centralised over every agent's observation (the tutorial's MAPPO; ours reads the
  agent-specific global state, of about the same width). No agent one-hot, as the tutorial.
- loss: `ClipPPOLoss(clip_epsilon=0.2, entropy_coeff=0.01, critic_coeff=1, clip_value=0.2,
  loss_critic_type="smooth_l1", normalize_advantage=False)` with `ValueEstimators.GAE`
  (gamma 0.99, lambda 0.95) run once per batch under no_grad; the batch through a
  `ReplayBuffer(LazyTensorStorage, SamplerWithoutReplacement)` as the tutorial does, 5 epochs
  of 1 minibatch, Adam at 5e-4, the gradient norm clipped at 10.
  Where it differs from ours, at the same cost: no value normalisation (TorchRL's loss has none),
  a Huber delta of 1 rather than 10, one clip over both networks rather than one each.

Measured: frames of the collector per second of wall time, updates included, after a warm-up
batch, best of `repeats` windows of whole batches (each at least `seconds`), one torch thread;
and per second of this process's CPU time, as `training_throughput` reports ours (a ratio of
those holds on a machine that other jobs load, where a 10v10 batch takes tens of seconds of
wall time and a window is one batch). Everything runs in this process, so its CPU time is all
the pipeline's.

torchrl is the optional `clients` extra and costs about 1.6 s to import, so this module is
imported only where the peer runs (`pipeline.cli.bench`'s peer part, its test).
"""

from __future__ import annotations

import logging
import os
import time
import warnings
from typing import Any

import torch
from tensordict.nn import TensorDictModule
from torchrl.collectors import Collector
from torchrl.data import LazyTensorStorage, ReplayBuffer, SamplerWithoutReplacement
from torchrl.envs import SerialEnv
from torchrl.envs.libs.pettingzoo import PettingZooWrapper
from torchrl.modules import MaskedCategorical, MultiAgentMLP, ProbabilisticActor
from torchrl.objectives import ClipPPOLoss, ValueEstimators

from pipeline.agents.ppo import PPOConfig
from pipeline.env import uav_swarm_v0
from pipeline.training.config import train_config

GROUP = "red"  # TorchRL's default grouping of red_0..red_{n-1}
OBS = (GROUP, "observation", "observation")  # the "dict" format's inner Box

# its INFO lines (the buffer's storage, at each build) would interleave with the bench's table
logging.getLogger("torchrl").setLevel(logging.WARNING)


def _wrapped(n: int, seed: int) -> Any:
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # "tested with PettingZoo 1.24.3 only"
        return PettingZooWrapper(
            env=uav_swarm_v0.parallel_env(n_per_team=n, dead_agents="keep"),
            use_mask=False,
            done_on_any=False,
            seed=seed,
        )


class Peer:
    """The built pipeline; `batch()` collects one batch and runs its update."""

    def __init__(self, n: int, num_envs: int = 64, frames_per_batch: int | None = None, ppo: PPOConfig | None = None):
        ppo = ppo or train_config("mappo").ppo
        assert ppo is not None
        self.ppo = ppo
        self.frames_per_batch = frames_per_batch or ppo.rollout * num_envs
        torch.manual_seed(0)
        env = SerialEnv(num_envs, [lambda i=i: _wrapped(n, i) for i in range(num_envs)])
        obs_dim = env.observation_spec[OBS].shape[-1]
        action_spec = env.full_action_spec[GROUP, "action"]
        layers = {"depth": len(ppo.hidden), "num_cells": list(ppo.hidden), "activation_class": torch.nn.ReLU}
        self.actor_net = MultiAgentMLP(obs_dim, action_spec.space.n, n, centralized=False, share_params=True, **layers)
        self.critic_net = MultiAgentMLP(obs_dim, 1, n, centralized=True, share_params=True, **layers)
        actor = ProbabilisticActor(
            TensorDictModule(self.actor_net, in_keys=[OBS], out_keys=[(GROUP, "logits")]),
            in_keys={"logits": (GROUP, "logits"), "mask": (GROUP, "action_mask")},
            out_keys=[(GROUP, "action")],
            distribution_class=MaskedCategorical,
            return_log_prob=True,
            log_prob_key=(GROUP, "log_prob"),
        )
        critic = TensorDictModule(self.critic_net, in_keys=[OBS], out_keys=[(GROUP, "state_value")])
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # "missing transforms": none are needed here
            self.collector = Collector(env, actor, frames_per_batch=self.frames_per_batch, total_frames=-1)
        self.batches = iter(self.collector)
        self.buffer = ReplayBuffer(
            storage=LazyTensorStorage(self.frames_per_batch),
            sampler=SamplerWithoutReplacement(),
            batch_size=self.frames_per_batch // ppo.minibatches,
        )
        self.loss = ClipPPOLoss(
            actor,
            critic,
            clip_epsilon=ppo.clip,
            entropy_coeff=ppo.entropy_coef,
            critic_coeff=ppo.value_coef,
            loss_critic_type="smooth_l1",
            clip_value=ppo.clip if ppo.value_clip else None,
            normalize_advantage=False,  # the tutorial's: it would normalise across the agents
        )
        # the wrapper's per-agent flags already have the reward's shape, which GAE needs
        self.loss.set_keys(
            reward=(GROUP, "reward"),
            action=(GROUP, "action"),
            sample_log_prob=(GROUP, "log_prob"),
            value=(GROUP, "state_value"),
            done=(GROUP, "done"),
            terminated=(GROUP, "terminated"),
        )
        self.loss.make_value_estimator(ValueEstimators.GAE, gamma=ppo.gamma, lmbda=ppo.gae_lambda)
        self.optim = torch.optim.Adam(self.loss.parameters(), ppo.lr, eps=ppo.adam_eps)
        self.update_time = 0.0

    def batch(self) -> int:
        """Collect a batch and learn from it; -> its frames (arena-steps)."""
        data = next(self.batches)
        t0 = time.perf_counter()
        with torch.no_grad():
            self.loss.value_estimator(
                data,
                params=self.loss.critic_network_params,
                target_params=self.loss.target_critic_network_params,
            )
        self.buffer.extend(data.reshape(-1))
        for _ in range(self.ppo.epochs):
            for _ in range(self.ppo.minibatches):
                losses = self.loss(self.buffer.sample())
                (losses["loss_objective"] + losses["loss_critic"] + losses["loss_entropy"]).backward()
                if self.ppo.grad_clip > 0:
                    torch.nn.utils.clip_grad_norm_(self.loss.parameters(), self.ppo.grad_clip)
                self.optim.step()
                self.optim.zero_grad()
        self.collector.update_policy_weights_()
        self.update_time += time.perf_counter() - t0
        return data.numel()

    def close(self) -> None:
        self.collector.shutdown()


def peer_throughput(
    scale: int,
    seconds: float = 2.0,
    num_envs: int = 64,
    frames_per_batch: int | None = None,
    threads: int = 1,
    repeats: int = 3,
) -> dict:
    """The peer at `scale` (n v n): env-steps/s of its best window, after one warm-up batch."""
    torch.set_num_threads(threads)
    peer = Peer(scale, num_envs, frames_per_batch)
    try:
        peer.batch()  # first-touch allocations, the buffer's lazy storage
        best: tuple[float, float] = (0.0, 0.0)
        best_cpu = 0.0
        for _ in range(repeats):
            frames, update0, cpu0, t0 = 0, peer.update_time, time.process_time(), time.perf_counter()
            while True:
                frames += peer.batch()
                wall = time.perf_counter() - t0
                if wall >= seconds:
                    break
            best = max(best, (frames / wall, (peer.update_time - update0) / wall))
            best_cpu = max(best_cpu, frames / (time.process_time() - cpu0))
    finally:
        peer.close()
    return {
        "scale": scale,
        "num_envs": num_envs,
        "frames_per_batch": peer.frames_per_batch,
        "env_steps_per_s": best[0],
        "update_share": best[1],
        "env_steps_per_cpu_s": best_cpu,
        "load_avg_1min": os.getloadavg()[0],
    }
