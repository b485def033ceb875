"""The stage registry of `python -m pipeline reproduce` (DESIGN.md section 7):

    pretrain_skills -> train_high, baselines, obstacles, ablations, interval_sweep -> figures
                       train_high, baselines, obstacles -> policies (published policies)
    the committed policies -> crossplay (against the opponent panel)

Each module is a short declaration: the runs it needs (a grid of configs x seeds built from
the profile's budgets), the upstream runs each consumes, and what it writes. The run
functions are in `stages/runs.py`, the shared config builders in `stages/_common.py`.
"""

from . import ablations, baselines, crossplay, figures, interval_sweep, obstacles, policies, pretrain_skills, train_high

ALL = [pretrain_skills, train_high, baselines, obstacles, ablations, interval_sweep, figures, policies, crossplay]
