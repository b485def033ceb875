"""IPPO with shared parameters (de Witt et al. 2020; issue 36): PPO whose value sees the local
observation, V(o_i). Everything else is the shared PPO family in `ppo.py`."""

from __future__ import annotations

from pipeline.agents.ppo import PPOLearner


class IPPO(PPOLearner):
    """Independent value V(o_i)."""

    name = "ippo"
    uses_state = False
