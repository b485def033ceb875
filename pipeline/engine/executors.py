"""Executors: where runs execute. One interface, two back ends.

    ex.submit(job) -> handle            start a run (a worker.Job)
    ex.wait(handles, timeout) -> [(handle, RunResult), ...]
                                        the runs among `handles` that have finished, after
                                        waiting at most `timeout` seconds for the first one
    ex.close(cancel=False)              release the workers
    ex.jobs                             how many runs it executes at once

`LocalExecutor(jobs)` is a process pool on this machine (spawned workers, one thread each).
`RayExecutor(address)` sends the same `worker.execute` to a Ray cluster as one task per run;
its workers must see the results directory at the same absolute path (a shared file system)
and must be able to import `pipeline` and the stages' run functions.
Neither changes what a run computes, so a stage never knows which one ran it.
"""

from __future__ import annotations

import concurrent.futures as cf
import multiprocessing
import os
from typing import Any, Protocol

from . import worker
from .worker import Job, RunResult


class Executor(Protocol):
    jobs: int

    def submit(self, job: Job) -> Any: ...

    def wait(self, handles: list[Any], timeout: float) -> list[tuple[Any, RunResult]]: ...

    def close(self, cancel: bool = False) -> None: ...


def available_cpus() -> int:
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # pragma: no cover - not Linux
        return os.cpu_count() or 1


def _crashed(job: Job, err: BaseException) -> RunResult:
    from .cache import LOG, run_dir

    spec = job.spec
    return RunResult(spec.key(), spec.label, False, f"{type(err).__name__}: {err}",
                     str(run_dir(job.results, spec.key()) / LOG))


class LocalExecutor:
    """A `ProcessPoolExecutor` of `jobs` workers on this machine.

    Workers come from a fork server ("forkserver", the default) that has imported only
    `pipeline.engine.worker`, never torch, so each starts clean and cheaply; "spawn" starts
    each from a fresh interpreter. Either way a worker takes the driver's environment as it
    was when the pool started and sets one BLAS/OpenMP/torch thread before the run's module
    is imported. A worker that dies (SIGKILL, out of memory, segfault) breaks the pool: the
    runs in flight at that moment are reported failed and the next submit starts a fresh
    pool, so the remaining runs go on. As with any multiprocessing code, a script that drives
    the engine itself needs the `if __name__ == "__main__":` guard (`python -m pipeline` has it).
    """

    def __init__(self, jobs: int | None = None, context: str = "forkserver"):
        self.jobs = int(jobs or available_cpus())
        if self.jobs < 1:
            raise ValueError(f"--jobs must be >= 1, got {jobs}")
        if context not in ("forkserver", "spawn"):
            raise ValueError(f"context must be 'forkserver' or 'spawn', got {context!r}")
        self._context = multiprocessing.get_context(context)
        if context == "forkserver":
            self._context.set_forkserver_preload(["pipeline.engine.worker"])
        self._pool: cf.ProcessPoolExecutor | None = None
        self._jobs: dict[cf.Future, Job] = {}

    def _ensure_pool(self) -> cf.ProcessPoolExecutor:
        if self._pool is None:
            self._pool = cf.ProcessPoolExecutor(max_workers=self.jobs, mp_context=self._context,
                                                initializer=worker.init_worker, initargs=(dict(os.environ),))
        return self._pool

    def submit(self, job: Job) -> cf.Future:
        try:
            fut = self._ensure_pool().submit(worker.execute, job)
        except cf.process.BrokenProcessPool:
            self._discard_pool()
            fut = self._ensure_pool().submit(worker.execute, job)
        self._jobs[fut] = job
        return fut

    def _discard_pool(self) -> None:
        if self._pool is not None:
            self._pool.shutdown(wait=False, cancel_futures=True)
            self._pool = None

    def wait(self, handles: list[cf.Future], timeout: float) -> list[tuple[cf.Future, RunResult]]:
        if not handles:
            return []
        done, _ = cf.wait(handles, timeout=timeout, return_when=cf.FIRST_COMPLETED)
        out = []
        broken = False
        for fut in done:
            job = self._jobs.pop(fut)
            try:
                out.append((fut, fut.result()))
            except cf.process.BrokenProcessPool as err:
                broken = True
                out.append((fut, _crashed(job, RuntimeError(
                    f"a worker process died (killed or crashed) while this run was in flight ({err})"))))
            except Exception as err:  # noqa: BLE001 - e.g. a job that does not pickle
                out.append((fut, _crashed(job, err)))
        if broken:
            self._discard_pool()
        return out

    def close(self, cancel: bool = False) -> None:
        if self._pool is not None:
            self._pool.shutdown(wait=not cancel, cancel_futures=cancel)
            self._pool = None


def _import_ray():
    try:
        import ray
    except ImportError:
        raise RuntimeError("--executor ray needs Ray: pip install -e '.[ray]' (or pip install ray)") from None
    return ray


class RayExecutor:
    """One Ray task per run, each asking for one CPU.

    address None starts a local Ray instance (or joins the one RAY_ADDRESS names); "auto"
    joins the running cluster. `jobs` caps the runs in flight (default: the cluster's CPUs).
    Ray's own retries of a task whose worker died resume the run from its checkpoint.
    """

    def __init__(self, jobs: int | None = None, address: str | None = None, **init_kwargs: Any):
        ray = self._ray = _import_ray()
        self._owns = False
        if not ray.is_initialized():
            init_kwargs.setdefault("include_dashboard", False)
            init_kwargs.setdefault("log_to_driver", False)
            ray.init(address=address, **init_kwargs)
            self._owns = True
        self._task = ray.remote(num_cpus=1)(worker.execute)
        cpus = int(ray.cluster_resources().get("CPU", 1))
        self.jobs = int(jobs or max(cpus, 1))
        self._jobs: dict[Any, Job] = {}

    def submit(self, job: Job) -> Any:
        ref = self._task.remote(job)
        self._jobs[ref] = job
        return ref

    def wait(self, handles: list[Any], timeout: float) -> list[tuple[Any, RunResult]]:
        if not handles:
            return []
        ray = self._ray
        ready, rest = ray.wait(list(handles), num_returns=1, timeout=timeout)
        if ready and rest:
            more, _ = ray.wait(rest, num_returns=len(rest), timeout=0)
            ready += more
        out = []
        for ref in ready:
            job = self._jobs.pop(ref)
            try:
                out.append((ref, ray.get(ref)))
            except Exception as err:  # noqa: BLE001 - worker crash, lost node, ...
                out.append((ref, _crashed(job, err)))
        return out

    def close(self, cancel: bool = False) -> None:
        if cancel:
            for ref in list(self._jobs):
                try:
                    self._ray.cancel(ref, force=True)
                except Exception:  # noqa: BLE001 - already finished
                    pass
        self._jobs.clear()
        if self._owns:
            self._ray.shutdown()
            self._owns = False


def make_executor(name: str, jobs: int | None = None, address: str | None = None) -> Executor:
    if name == "local":
        return LocalExecutor(jobs)
    if name == "ray":
        return RayExecutor(jobs, address=address)
    raise ValueError(f"unknown executor {name!r} (known: local, ray)")
