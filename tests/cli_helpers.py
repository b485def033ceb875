"""Running `python -m pipeline <command>` in a test: in this process (`cli`, a second or more
faster than a fresh interpreter importing torch) or as the user runs it (`pipeline`, a
subprocess: for what only a process shows, its exit status at interpreter exit, a closed pipe).

    cli(*argv) -> Result(returncode, stdout, stderr)        pipeline.cli.main in this process
    pipeline(*argv, timeout=600) -> subprocess.CompletedProcess   `python -m pipeline` from the repository

An exception that escapes `main` is what the interpreter would print: its traceback on stderr
and status 1; argparse's SystemExit gives its status (2 for a bad flag)."""

from __future__ import annotations

import io
import os
import subprocess
import sys
import traceback
from contextlib import redirect_stderr, redirect_stdout
from dataclasses import dataclass
from pathlib import Path

from pipeline.cli import main

REPO = Path(__file__).resolve().parents[1]


@dataclass(frozen=True)
class Result:
    returncode: int
    stdout: str
    stderr: str


def cli(*argv: str) -> Result:
    out, err = io.StringIO(), io.StringIO()
    with redirect_stdout(out), redirect_stderr(err):
        try:
            code = main(list(argv))
        except SystemExit as exit:
            code = exit.code if isinstance(exit.code, int) else int(exit.code is not None)
        except Exception:
            traceback.print_exc()
            code = 1
    return Result(code, out.getvalue(), err.getvalue())


def pipeline(*argv: str, timeout: float = 600) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "pipeline", *argv],
        cwd=REPO,
        capture_output=True,
        text=True,
        timeout=timeout,
        env={**os.environ, "PYTHONPATH": str(REPO), "MPLBACKEND": "Agg"},
    )
