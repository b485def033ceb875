"""MAPPO with shared parameters (Yu et al. 2022; issue 36): PPO whose value sees the
agent-specific global state s_i (paper section 4.5, the state MADDPG's critic sees; with
`SwarmConfig(state_mode="concat")` the concatenation (o_1, ..., o_n)). The policy still acts on
o_i alone. Everything else is the shared PPO family in `ppo.py`."""

from __future__ import annotations

from pipeline.agents.ppo import PPOLearner


class MAPPO(PPOLearner):
    """Centralised value V(s_i)."""

    name = "mappo"
    uses_state = True
