"""h-MADDPG, the high level: MADDPG over the five macros (paper sections 4.1, 5.1; eq. 6-7;
Algorithm 1).

Every `interval` primitive steps the shared actor picks a macro for every red UAV at once from
its local observation o_i (a softmax-policy sample while training, the argmax in evaluation),
masked to the available macros (-inf logits, paper section 4.4); the frozen pretrained low
level (`skills.py`) then flies each UAV inside its macro's primitive subset for the interval
(`pipeline.hierarchy.MacroBatch`). Agent i's critic sees the agent-specific global state s_i and
the joint macro choice (omega_1, ..., omega_n), exactly MADDPG's critic with macros for
actions; death masking as in the other learners.

A transition is one decision (Algorithm 1 line 14): (s_t, o_t, omega_t, R_t, s_{t+n}, o_{t+n}),
R_t the extrinsic reward summed over the interval (line 13). The critic's target is eq. 7,

    y = R_t + gamma * (1 - done) * Q'(s_{t+n}, omega'_1, ..., omega'_n),  omega'_j ~ target actor,

with gamma, not gamma^n, as the paper writes it. `smdp_discount=True` uses the semi-MDP
form instead [ours, a switch]: the in-interval rewards discounted, R_t = sum_k gamma^k
r_{t+k}, and the bootstrap factor gamma^k with k the primitive steps the interval actually took.

Everything else (networks, Gumbel-softmax actor loss of eq. 6, masks, soft targets) is
MADDPG's (`maddpg.py`, `base.py`). Its experience comes from
`pipeline.training.collectors.MacroCollector` (`collector = "macro"`); docs/algorithm1.md maps
Algorithm 1 to the code.
"""

from __future__ import annotations

import numpy as np
import torch

from pipeline.agents.buffer import Batch
from pipeline.agents.configs import HIGH_LEVEL_LEARNER as HIGH_LEVEL_LEARNER  # re-exported, as
from pipeline.agents.configs import REWARD_MODES as REWARD_MODES  # re-exported, as
from pipeline.agents.configs import HierarchyConfig  # the hierarchy's config: torch-free in configs.py
from pipeline.agents.maddpg import MADDPG
from pipeline.env import RedView
from pipeline.hierarchy import NUM_MACROS, MacroView


class HMADDPG(MADDPG):
    """MADDPG's critic Q(s_i, omega_1, ..., omega_n) over macros; eq. 7's discount."""

    name = "hmaddpg"
    uses_state = True
    action_count = NUM_MACROS
    collector = "macro"

    def __init__(
        self,
        cfg,
        n_agents: int,
        obs_dim: int,
        state_dim: int,
        n_actions: int,
        seed: int,
        smdp_discount: bool = False,
        device: str | None = None,
    ):
        if n_actions != NUM_MACROS:
            raise ValueError(f"the h-MADDPG high level chooses among {NUM_MACROS} macros, got {n_actions}")
        super().__init__(cfg, n_agents, obs_dim, state_dim, n_actions, seed, device)
        self.smdp_discount = smdp_discount

    def discount(self, b: Batch) -> torch.Tensor:
        """[B]: gamma (eq. 7), or gamma ** steps with `smdp_discount`; zero where done."""
        if not self.smdp_discount:
            return super().discount(b)
        if b.steps is None:
            raise ValueError("smdp_discount needs the steps of each transition in the batch")
        return self.cfg.gamma ** b.steps.float() * (1.0 - b.done)


def high_view(view: MacroView) -> RedView:
    """A MacroView as the high level's RedView: the macro mask in place of the action mask
    (and the arenas, episodes and times of its state, for a recurrent high level's memory)."""
    s = view.swarm
    return RedView(
        obs=view.obs,
        state=view.state,
        action_mask=view.macro_mask,
        alive=view.alive,
        arena=s.arena,
        episode=s.episode,
        t=s.t,
    )


def interval_reward(out, hcfg: HierarchyConfig) -> np.ndarray:
    """R_t [E, n] of one MacroStepOut: the plain sum (eq. 7) or the discounted one (SMDP),
    per agent or the team's mean given to every agent."""
    r = out.reward_discounted if hcfg.smdp_discount else out.reward
    if hcfg.reward == "team":
        r = np.broadcast_to(r.mean(axis=1, keepdims=True), r.shape)
    return np.ascontiguousarray(r, np.float32)
