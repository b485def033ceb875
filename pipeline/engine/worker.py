"""What runs inside a worker process (local pool or Ray): one run, start to DONE.

`execute(job)` is the only entry point. It caps the math libraries at one thread, writes
spec.json, sends the process's stdout and stderr to the run's log, calls
`fn(config, seed, ctx)`, and on success writes DONE last. A failing run returns its error
(the traceback is in its log) and leaves no DONE; it never raises.
"""

from __future__ import annotations

import contextlib
import io
import os
import sys
import time
import traceback
from dataclasses import dataclass
from pathlib import Path

from . import cache
from .spec import RunSpec, resolve

THREAD_VARS = ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS", "NUMEXPR_NUM_THREADS",
               "VECLIB_MAXIMUM_THREADS")


@dataclass(frozen=True)
class Job:
    """A run as shipped to a worker. `results` is absolute, so any worker's cwd will do."""

    spec: RunSpec
    results: str
    command: str = ""
    keep_checkpoints: bool = False


@dataclass(frozen=True)
class RunResult:
    key: str
    label: str
    ok: bool
    error: str = ""
    log: str = ""
    seconds: float = 0.0


def limit_threads() -> None:
    """One thread for BLAS/OpenMP and torch in this process (several runs share the cores).

    Called before the run's module is imported, so the environment variables take effect
    when torch or numpy load; torch is also capped directly if it is already loaded."""
    for var in THREAD_VARS:
        os.environ[var] = "1"
    torch = sys.modules.get("torch")
    if torch is not None:
        torch.set_num_threads(1)
        with contextlib.suppress(RuntimeError):  # only settable before the first parallel op
            torch.set_num_interop_threads(1)


def init_worker(environ: dict[str, str] | None = None) -> None:
    """Process-pool initializer: runs in each fresh worker before any task. `environ` is the
    driver's environment (a fork server's own may be older)."""
    if environ is not None:
        os.environ.clear()
        os.environ.update(environ)
    limit_threads()


@contextlib.contextmanager
def _redirect_output(log_path: Path):
    """Send fds 1 and 2 (C code, subprocesses) and sys.stdout/sys.stderr to the log file."""
    for stream in (sys.stdout, sys.stderr):
        with contextlib.suppress(Exception):
            stream.flush()
    log_fd = os.open(log_path, os.O_WRONLY | os.O_CREAT | os.O_APPEND, 0o644)
    saved_fds = (os.dup(1), os.dup(2))
    saved_streams = (sys.stdout, sys.stderr)
    os.dup2(log_fd, 1)
    os.dup2(log_fd, 2)
    text = io.TextIOWrapper(os.fdopen(os.dup(log_fd), "wb", buffering=0), line_buffering=True,
                            write_through=True)
    sys.stdout = sys.stderr = text
    try:
        yield
    finally:
        with contextlib.suppress(Exception):
            text.flush()
        sys.stdout, sys.stderr = saved_streams
        os.dup2(saved_fds[0], 1)
        os.dup2(saved_fds[1], 2)
        for fd in (*saved_fds, log_fd):
            os.close(fd)
        with contextlib.suppress(Exception):
            text.close()


def execute(job: Job) -> RunResult:
    """Run one job to DONE (see module docstring)."""
    spec = job.spec
    key, label = spec.key(), spec.label
    rdir = cache.run_dir(job.results, key)
    log = rdir / cache.LOG
    t0 = time.perf_counter()
    try:
        limit_threads()
        cache.prepare(rdir, spec, job.command)
    except Exception as err:  # noqa: BLE001 - reported, never raised
        return RunResult(key, label, False, f"could not prepare {rdir}: {err}", str(log), 0.0)
    ctx = cache.RunContext(
        run_dir=rdir,
        inputs={name: cache.run_dir(job.results, inp.key()) for name, inp in spec.inputs.items()},
        checkpoint_dir=rdir / cache.CKPT,
        key=key,
    )
    with _redirect_output(log):
        print(f"==== {label} key={key} pid={os.getpid()} started {time.strftime('%Y-%m-%d %H:%M:%S')}",
              flush=True)
        try:
            fn = resolve(spec.fn)
            limit_threads()  # the module may have imported torch just now
            fn(spec.config, spec.seed, ctx)
            ctx.flush()
            seconds = time.perf_counter() - t0
            cache.finish(rdir, key, seconds, keep_checkpoints=job.keep_checkpoints)
        except (Exception, SystemExit) as err:  # noqa: BLE001 - reported, never raised
            traceback.print_exc()
            with contextlib.suppress(Exception):
                ctx.flush()
            message = f"{type(err).__name__}: {err}".strip().splitlines()
            print(f"==== {label} FAILED after {time.perf_counter() - t0:.1f}s", flush=True)
            return RunResult(key, label, False, message[0] if message else type(err).__name__, str(log),
                             time.perf_counter() - t0)
        print(f"==== {label} done in {seconds:.1f}s", flush=True)
    return RunResult(key, label, True, "", str(log), seconds)
