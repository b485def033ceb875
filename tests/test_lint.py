"""The code passes its linter (ruff, configured in pyproject.toml): unused imports and names,
undefined names, syntax-level mistakes fail the suite, not a reviewer's eye."""

from __future__ import annotations

import shutil
import subprocess
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]


def test_ruff_is_clean():
    ruff = shutil.which("ruff", path=str(Path(sys.executable).parent)) or shutil.which("ruff")
    assert ruff, "ruff is in the dev extra: make install"
    result = subprocess.run([ruff, "check", "--no-cache", "pipeline", "stages", "tests"], cwd=REPO,
                            capture_output=True, text=True, timeout=120)
    assert result.returncode == 0, result.stdout + result.stderr
