"""The smoke reproduce shared by the smoke test files (test_stages_smoke*.py).

    smoke(tmp_path_factory) -> (results, stderr of the reproduce)   module scope: a copy of
        the one smoke reproduce of this session, for the module to change as it likes

`make reproduce PROFILE=smoke` runs once per session, as the user runs it (a subprocess), into
a folder every xdist worker of the session sees; a file lock makes the first worker build it
and the others wait for it (it uses both cores meanwhile)."""

from __future__ import annotations

import fcntl
import os
import shutil
from pathlib import Path

import pytest
from cli_helpers import pipeline


def _session_root(tmp_path_factory) -> Path:
    # every worker's basetemp is <session>/popen-gwN; without xdist the basetemp is the session's
    base = tmp_path_factory.getbasetemp()
    return base.parent if os.environ.get("PYTEST_XDIST_WORKER") else base


def _build(root: Path) -> tuple[Path, str]:
    """The smoke results under `root`, built by whoever takes the lock first."""
    results, log, status = root / "smoke" / "results", root / "smoke" / "stderr.txt", root / "smoke" / "status"
    results.parent.mkdir(parents=True, exist_ok=True)
    with open(root / "smoke.lock", "w") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)
        if not status.exists():
            first = pipeline("reproduce", "--profile", "smoke", "--results", str(results), "--jobs", "2")
            log.write_text(first.stderr)
            status.write_text(str(first.returncode))
    assert status.read_text() == "0", log.read_text()[-3000:]
    return results, log.read_text()


@pytest.fixture(scope="session")
def smoke_build(tmp_path_factory) -> tuple[Path, str]:
    return _build(_session_root(tmp_path_factory))


@pytest.fixture(scope="module")
def smoke(smoke_build, tmp_path_factory) -> tuple[Path, str]:
    built, stderr = smoke_build
    results = tmp_path_factory.mktemp("smoke") / "results"
    shutil.copytree(built, results, symlinks=True)
    return results, stderr
