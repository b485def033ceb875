"""The five macro actions and the hierarchy glue (DESIGN.md section 5; paper sections 3.3, 4).

- `macros`: ids, availability masks, primitive subsets, targets, intrinsic rewards;
- `intrinsic`: the scale-independent intrinsic observation of the low level;
- `scripted`: a human-rule low level per macro;
- `references`: macro-level reference policies (expert, escape-then-chase, chase-fire, random);
- `runner`: `MacroBatch`, macros every `interval` primitive steps over a SwarmBatch, and
  `MacroTeam`, a macro policy flown as a team policy on the same timing (`MacroTiming`);
- `calibrate`: win/draw/loss of the reference policies.
"""

from pipeline.hierarchy.intrinsic import FEATURES as INTRINSIC_FEATURES
from pipeline.hierarchy.intrinsic import INTRINSIC_DIM, intrinsic_observation
from pipeline.hierarchy.macros import (
    CHASE,
    CRUISE,
    ESCAPE,
    FIRE,
    MACRO_NAMES,
    NUM_MACROS,
    SUBSETS,
    SUPPORT,
    Targets,
    intrinsic_reward,
    low_level_mask,
    macro_mask,
    macro_targets,
)
from pipeline.hierarchy.references import REFERENCES, ExpertRules, chase_fire, escape_then_chase, expert, random_policy
from pipeline.hierarchy.runner import MacroBatch, MacroStepOut, MacroTeam, MacroTiming, MacroView, PrimitiveStep
from pipeline.hierarchy.scripted import scripted_low_level, with_obstacle_guard

__all__ = [
    "CHASE",
    "CRUISE",
    "ESCAPE",
    "FIRE",
    "INTRINSIC_DIM",
    "INTRINSIC_FEATURES",
    "MACRO_NAMES",
    "NUM_MACROS",
    "REFERENCES",
    "SUBSETS",
    "SUPPORT",
    "ExpertRules",
    "MacroBatch",
    "MacroStepOut",
    "MacroTeam",
    "MacroTiming",
    "MacroView",
    "PrimitiveStep",
    "Targets",
    "chase_fire",
    "escape_then_chase",
    "expert",
    "intrinsic_observation",
    "intrinsic_reward",
    "low_level_mask",
    "macro_mask",
    "macro_targets",
    "random_policy",
    "scripted_low_level",
    "with_obstacle_guard",
]
