"""h-MAPPO, the high level (issue 36): MAPPO over the five macros, in the place of h-MADDPG's
MADDPG, with everything else of the hierarchy as h-MADDPG has it (`hmaddpg.py`): the same
frozen skills and macro clock (`HierarchyConfig`: interval, Cruise fallback, fire interrupt),
the same collector (`collectors.MacroCollector`: one row per macro decision, R_t the interval's
extrinsic reward, `hmaddpg.interval_reward`) and the same discount: gamma per decision, eq. 7
as the paper writes it, or gamma^k for the k primitive steps a decision took with
`HierarchyConfig.smdp_discount`. The rollout keeps the macro the policy sampled and its
log-probability (float32), not the macro that ran where it fell back to Cruise."""

from __future__ import annotations

from pipeline.agents.configs import HIGH_LEVEL_PPO as HIGH_LEVEL_PPO  # re-exported: torch-free in configs.py
from pipeline.agents.mappo import MAPPO
from pipeline.hierarchy import NUM_MACROS


class HMAPPO(MAPPO):
    """MAPPO's V(s_i) and policy over macros."""

    name = "hmappo"
    action_count = NUM_MACROS
    collector = "macro"

    def __init__(self, cfg, n_agents: int, obs_dim: int, state_dim: int, n_actions: int, seed: int, **options):
        if n_actions != NUM_MACROS:
            raise ValueError(f"the h-MAPPO high level chooses among {NUM_MACROS} macros, got {n_actions}")
        super().__init__(cfg, n_agents, obs_dim, state_dim, n_actions, seed, **options)
