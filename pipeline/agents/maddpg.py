"""MADDPG with shared parameters (paper section 3.4, eq. 4-5).

Centralised critic, decentralised actors: agent i's critic sees the agent-specific global
state s_i (paper section 4.5; with `SwarmConfig(state_mode="concat")` the concatenation
(o_1, ..., o_n) instead) and the joint action (a_1, ..., a_n) of every red agent, in agent
order. The actor still acts on o_i alone. Everything else is the shared DDPG family in
`base.py`.
"""

from __future__ import annotations

import torch

from pipeline.agents.base import DDPGLearner


class MADDPG(DDPGLearner):
    """Centralised critic Q(s_i, a_1, ..., a_n)."""

    name = "maddpg"
    uses_state = True
    uses_obs = False

    def critic_part_dims(self) -> list[int]:
        return [self.state_dim, self.n * self.n_actions]

    def critic_input(self, obs: torch.Tensor, state: torch.Tensor | None, joint: torch.Tensor) -> list[torch.Tensor]:
        """(s_i, a_1, ..., a_n): the joint action flattened in agent order."""
        assert state is not None  # uses_state: the replay buffer keeps the state
        b, rows, n, a = joint.shape
        return [state, joint.reshape(b, rows, n * a)]
