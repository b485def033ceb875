"""The policy stores' layout and where they are searched besides the repository: a store
holds `<sha256>/policy.pt` (`POLICY_FILE`, any folder depth in the repository's) and
`skills/<sha256>.pt` (`SKILLS_DIR`); the folders of $PIPELINE_POLICIES (`STORE_ENV`,
os.pathsep-separated) are searched first, first match wins (`pipeline.zoo.policy.stores`).

Here, below torch, because the engine, `reproduce` and `status` only point the zoo at a folder
(the workers a block starts inherit the variable), move its files or count them, and should
not load torch to do it: the toy graph's drivers and workers start without it.

    with searched_first(results / "policies"):   # the zoo searches it first in the block
        ...
"""

from __future__ import annotations

import contextlib
import os
from pathlib import Path

from pipeline.core.io import environ

STORE_ENV = "PIPELINE_POLICIES"
POLICY_FILE = "policy.pt"
SKILLS_DIR = "skills"


def searched_first(folder: str | os.PathLike) -> contextlib.AbstractContextManager:
    """$PIPELINE_POLICIES with `folder` before the folders it names while the block runs,
    then as it was."""
    return environ({STORE_ENV: os.pathsep.join(filter(None, [str(Path(folder)), os.environ.get(STORE_ENV)]))})
