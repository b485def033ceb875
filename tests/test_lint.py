"""The code passes its checkers, configured in pyproject.toml: ruff (lint and format), the
import-linter contracts (the layers of the house, no cycles inside a package) and mypy.
A mistake they catch fails the suite, not a reviewer's eye."""

from __future__ import annotations

import shutil
import subprocess
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]


def tool(name: str) -> str:
    found = shutil.which(name, path=str(Path(sys.executable).parent)) or shutil.which(name)
    assert found, f"{name} is in the dev extra: make install"
    return found


def check(*command: str, timeout: int = 300) -> None:
    result = subprocess.run(command, cwd=REPO, capture_output=True, text=True, timeout=timeout)
    assert result.returncode == 0, result.stdout[-6000:] + result.stderr[-3000:]


def test_ruff_is_clean():
    check(tool("ruff"), "check", "--no-cache", "pipeline", "stages", "tests")


def test_ruff_format_leaves_the_code_as_it_is():
    check(tool("ruff"), "format", "--check", "--no-cache", "pipeline", "stages", "tests")


def test_the_layers_are_kept_and_no_package_has_a_cycle():
    check(tool("lint-imports"), "--no-cache")


def test_mypy_is_clean():
    # its cache stays in the repository's .mypy_cache (git-ignored); a fresh clone pays ~12 s of CPU,
    # torch, pandas and the other big libraries being read as Any (pyproject.toml, [tool.mypy])
    check(tool("mypy"))
