"""The torch-free side of `pipeline.agents` (configs.py): its names and kinds hold for the learner
classes, every config is still found where it was defined, and the package loads no torch."""

import subprocess
import sys

from pipeline import agents
from pipeline.agents import configs
from pipeline.agents.learners import LEARNERS


def test_the_names_and_their_kinds_are_the_classes():
    assert tuple(LEARNERS) == configs.LEARNER_NAMES
    assert configs.HIERARCHICAL == tuple(name for name, cls in LEARNERS.items() if cls.collector == "macro")
    assert configs.ON_POLICY == tuple(name for name, cls in LEARNERS.items() if cls.on_policy)
    assert all(cls.name == name for name, cls in LEARNERS.items())


def test_every_config_is_found_where_it_was_defined():
    from pipeline.agents.base import DDPGConfig
    from pipeline.agents.hmaddpg import HIGH_LEVEL_LEARNER, HierarchyConfig
    from pipeline.agents.hmappo import HIGH_LEVEL_PPO
    from pipeline.agents.ppo import PPOConfig
    from pipeline.training.pretrain import PretrainConfig

    assert (DDPGConfig, PPOConfig, HierarchyConfig) == (configs.DDPGConfig, configs.PPOConfig, configs.HierarchyConfig)
    assert (HIGH_LEVEL_LEARNER, HIGH_LEVEL_PPO) == (configs.HIGH_LEVEL_LEARNER, configs.HIGH_LEVEL_PPO)
    assert PretrainConfig.__module__ == "pipeline.training.config"
    assert (
        agents.LEARNERS is LEARNERS and agents.IPPO is LEARNERS["ippo"] and agents.HIERARCHICAL is configs.HIERARCHICAL
    )


def test_the_package_and_the_run_configs_load_no_torch():
    probe = (
        "import sys\n"
        "import pipeline.agents, pipeline.training.config\n"
        "print(sorted(m for m in ('torch', 'pandas') if m in sys.modules))\n"
    )
    result = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True, timeout=60)
    assert result.stdout.strip() == "[]", result.stderr
