"""The seed table (`pipeline.env.rng`): its values are pinned (a changed value changes every
published number), its uses are disjoint, and the modules that still spell a value agree."""

from __future__ import annotations

from pipeline.env import SwarmConfig, rng
from pipeline.training import evaluate, train

SCALES = range(1, 1001)  # every n_per_team SwarmConfig accepts
RUN_SEEDS = range(10)


def test_the_values_are_those_every_published_number_was_made_with():
    assert [rng.train_sim_seed(s) for s in (0, 1, 4)] == [1, 1001, 4001]
    assert [rng.pretrain_sim_seed(s) for s in (0, 1, 4)] == [2, 1002, 4002]
    assert [rng.eval_seed(SwarmConfig(n_per_team=n)) for n in (3, 5, 10)] == [10_003, 10_005, 10_010]
    assert rng.CALIBRATION_SEED == 20_000
    assert [rng.skill_eval_seed(SwarmConfig(n_per_team=n)) for n in (3, 10)] == [30_003, 30_010]
    assert (rng.JITTER_X, rng.SHOT, rng.TEAM_POLICY, rng.MACRO_POLICY, rng.RANDOM_LOW_LEVEL) == (1, 6, 10, 40, 50)


def test_no_two_uses_share_a_seed():
    uses = [
        {rng.train_sim_seed(s) for s in RUN_SEEDS},
        {rng.pretrain_sim_seed(s) for s in RUN_SEEDS},
        {rng.EVAL_SEED_BASE + n for n in SCALES},
        {rng.CALIBRATION_SEED},
        {rng.SKILL_EVAL_SEED_BASE + n for n in SCALES},
    ]
    assert sum(map(len, uses)) == len(set().union(*uses))


def test_no_two_purposes_share_a_stream():
    simulator = [rng.JITTER_X, rng.JITTER_Y, rng.JITTER_HEADING, rng.OBSTACLE_X, rng.OBSTACLE_Y, rng.SHOT]
    normal = [p + 1000 for p in (rng.JITTER_X, rng.JITTER_Y)]
    teams = [rng.TEAM_POLICY + side for side in (0, 1)]
    salted = [base + 100 * salt for base in (rng.MACRO_POLICY, rng.RANDOM_LOW_LEVEL) for salt in range(9)]
    streams = simulator + normal + teams + salted
    assert len(streams) == len(set(streams))


def test_the_old_names_are_the_table():
    assert train.train_sim_seed is rng.train_sim_seed and evaluate.eval_seed is rng.eval_seed
