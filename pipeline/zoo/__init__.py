"""Published policies (`policy.py`): export a finished run's greedy policy, load it, fly it
as red or blue, and name it as an enemy (`SwarmConfig(enemy="policy:<sha256>")`, resolved by
the loader this package registers with the scenario)."""

from pipeline.env.registry import ENEMY_LOADERS
from pipeline.zoo.policy import (
    POLICY_FILE,
    POLICY_FORMAT,
    SKILLS_DIR,
    Entry,
    Policy,
    PolicyError,
    catalog,
    export_policy,
    file_sha256,
    find_policy,
    find_skills,
    load_enemy,
    load_policy,
    published,
    resolve,
    stores,
    with_enemy,
)

ENEMY_LOADERS["policy"] = load_enemy

__all__ = [
    "POLICY_FILE",
    "POLICY_FORMAT",
    "SKILLS_DIR",
    "Entry",
    "Policy",
    "PolicyError",
    "catalog",
    "export_policy",
    "file_sha256",
    "find_policy",
    "find_skills",
    "load_enemy",
    "load_policy",
    "published",
    "resolve",
    "stores",
    "with_enemy",
]
