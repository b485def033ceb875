"""i-DDPG: independent DDPG learners with shared parameters (paper section 5.1 baseline).

Each agent's critic sees only its own observation and action, Q(o_i, a_i): the other agents
are part of the environment. Everything else is the shared DDPG family in `base.py`.
"""

from __future__ import annotations

import torch

from pipeline.agents.base import DDPGLearner


class IDDPG(DDPGLearner):
    """Independent critic Q(o_i, a_i)."""

    name = "iddpg"
    uses_state = False

    def critic_part_dims(self) -> list[int]:
        return [self.obs_dim, self.n_actions]

    def critic_input(self, obs: torch.Tensor, state: torch.Tensor | None, joint: torch.Tensor) -> list[torch.Tensor]:
        """(o_i, a_i): agent i's own slot of its row of the joint action."""
        b, _, n, a = joint.shape
        own = torch.diagonal(joint.expand(b, n, n, a), dim1=1, dim2=2).transpose(1, 2)  # [B, n, A]
        return [obs, own]
