"""Fixtures for the engine tests: the toy graph (pipeline.engine.toy), a quiet reproduce and
a snapshot of a directory tree.

    toy_reproduce(results, profile="smoke", jobs=2, executor="local", stages=None, overrides=None,
                  select=None, only=None)
        -> (Summary, Plan, stderr text); runs the toy graph in this process's driver, the
        runs themselves in spawned workers.
    snapshot(path) -> {relative path: (size, mtime_ns, sha256)} of every file, {} if absent.
    outputs(results, plan) -> {stage/name: DONE manifest of the run}: what a run produced.
"""

from __future__ import annotations

import hashlib
import io
import json
import os
from pathlib import Path

import pytest

from pipeline.engine import build_plan, check_configs, execute, get_profile
from pipeline.engine.cache import DONE, run_dir
from pipeline.engine.toy import toy_stages

REPO = Path(__file__).resolve().parents[2]


@pytest.fixture
def toy_reproduce():
    def go(results, profile="smoke", jobs=2, executor="local", stages=None, overrides=None, select=None, only=None):
        prof = get_profile(profile, overrides)
        plan = build_plan(stages if stages is not None else toy_stages(), prof, select, only)
        check_configs(plan)
        err = io.StringIO()
        summary = execute(plan, results, executor, jobs, stream=err, tty=False)
        return summary, plan, err.getvalue()

    return go


def snapshot(path: Path) -> dict[str, tuple[int, int, str]]:
    out = {}
    if not path.exists():
        return out
    for root, dirs, files in os.walk(path):
        for name in dirs + files:
            p = Path(root) / name
            rel = p.relative_to(path).as_posix()
            if p.is_symlink():
                out[rel] = (0, 0, "link:" + os.readlink(p))
            elif p.is_file():
                out[rel] = (p.stat().st_size, p.stat().st_mtime_ns, hashlib.sha256(p.read_bytes()).hexdigest())
            else:
                out[rel] = (0, p.stat().st_mtime_ns, "dir")
    return out


def outputs(results: Path, plan) -> dict[str, dict]:
    return {
        spec.label: json.loads((run_dir(results, key) / DONE).read_text())["files"] for key, spec in plan.runs.items()
    }


@pytest.fixture(name="snapshot")
def _snapshot():
    return snapshot


@pytest.fixture(name="outputs")
def _outputs():
    return outputs
