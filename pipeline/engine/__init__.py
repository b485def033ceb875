"""The stage graph, the content-addressed run cache and the executors behind `reproduce`.

A stage (stages/<name>.py) declares runs; the engine computes each run once, caches it under
results/cache/<key>/, resumes it after a kill, and fans runs out over a local process pool
or a Ray cluster. See spec.py (what a stage declares), cache.py (the run directory),
profiles.py (budgets), graph.py (execution), executors.py (where runs execute), remote.py
(a remote cache shared between machines) and sync.py (a plan's runs pulled from one).

Public names:
    RunSpec, Stage, StageContext     spec.py
    RunContext                       cache.py: what a run function gets
    Profile, get_profile, PROFILES   profiles.py
    build_plan, reproduce            graph.py
"""

from pipeline.engine.cache import RunContext
from pipeline.engine.graph import Plan, Summary, build_plan, check_configs, execute, plan_status, reproduce
from pipeline.engine.profiles import BUDGET_KEYS, PROFILES, Profile, get_profile
from pipeline.engine.spec import RunSpec, Stage, StageContext, load_stages

__all__ = [
    "BUDGET_KEYS",
    "PROFILES",
    "Plan",
    "Profile",
    "RunContext",
    "RunSpec",
    "Stage",
    "StageContext",
    "Summary",
    "build_plan",
    "check_configs",
    "execute",
    "get_profile",
    "load_stages",
    "plan_status",
    "reproduce",
]
