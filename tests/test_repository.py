"""What git must never track: the cache and the run folders under results/, whatever they are.
A symlinked results/cache once got committed (a trailing-slash rule ignores directories only),
and checking that commit out deleted the real cache it replaced."""

from __future__ import annotations

import shutil
import subprocess
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
pytestmark = pytest.mark.skipif(shutil.which("git") is None, reason="needs git")


def untracked(repo: Path) -> set[str]:
    out = subprocess.run(["git", "status", "--porcelain", "--untracked-files=all"], cwd=repo,
                         capture_output=True, text=True, check=True).stdout
    return {line[3:] for line in out.splitlines()}


def test_caches_and_run_folders_are_ignored_even_as_symlinks(tmp_path):
    repo = tmp_path / "clone"
    (repo / "results" / "quick").mkdir(parents=True)
    shutil.copy(REPO / ".gitignore", repo / ".gitignore")
    subprocess.run(["git", "init", "-q"], cwd=repo, check=True)
    elsewhere = tmp_path / "real_cache"
    (elsewhere / "0123456789abcdef").mkdir(parents=True)
    (elsewhere / "0123456789abcdef" / "DONE").write_text("{}")
    for link in (".venv", "results/cache", "results/runs", "results/quarantine", "results/quick/cache", "results/quick/runs",
                 "results/quick/quarantine"):
        (repo / link).symlink_to(elsewhere, target_is_directory=True)
    (repo / "results" / "runs.parquet").write_bytes(b"published")
    assert untracked(repo) == {".gitignore", "results/runs.parquet"}
