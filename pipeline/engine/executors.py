"""Executors: where runs execute. One interface, two back ends.

    ex.submit(job) -> handle            start a run (a worker.Job)
    ex.wait(handles, timeout) -> [(handle, RunResult), ...]
                                        the runs among `handles` that have finished, after
                                        waiting at most `timeout` seconds for the first one
    ex.close(cancel=False)              release the workers
    ex.jobs                             how many runs it executes at once

`LocalExecutor(jobs)` is a process pool on this machine (spawned workers, one thread each).
`RayExecutor(address)` sends the same `worker.execute` to a Ray cluster as one task per run;
its workers must be able to import `pipeline` and the stages' run functions, and, without a
remote, see the results directory at the same absolute path (a shared file system).
`RemoteExecutor(inner, remote)` (what `make_executor(..., remote=...)` gives) adds a remote
cache (remote.py): over a local pool it pushes each run once it is done; over Ray the
workers need no shared disk: each runs in a node-local scratch folder, pulls the runs and
policy files its run consumes (the driver pushes those it has first) and pushes the run, and
the driver pulls each finished run, checked, before reporting it done, so no stage's after
hook reads a run that is not in the driver's results.
None changes what a run computes, so a stage never knows which one ran it.

Neither leaves anything running after its driver (the process that made the executor) dies,
`kill -9` included: a local pool's workers and its fork server watch the driver and exit
(worker.DriverLink), after which multiprocessing's resource tracker exits too; a local Ray
instance that a RayExecutor started gets a reaper process that SIGKILLs what is left of it
(gcs_server, raylet, its agents, its workers) when the driver's end of its stdin closes.
"""

from __future__ import annotations

import concurrent.futures as cf
import contextlib
import dataclasses
import importlib
import multiprocessing
import multiprocessing.forkserver
import os
import select
import signal
import subprocess
import sys
import time
from pathlib import Path
from typing import Any, Protocol

from pipeline.core.io import environ
from pipeline.engine import worker
from pipeline.engine.cache import LOG, run_dir
from pipeline.engine.remote import Remote, RemoteError, named_hashes
from pipeline.engine.worker import Job, RunResult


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

    spec = job.spec
    return RunResult(
        spec.key(), spec.label, False, f"{type(err).__name__}: {err}", str(run_dir(job.results, spec.key()) / LOG)
    )


# ---- nothing outlives the driver ------------------------------------------------------------

_link: tuple[int, worker.DriverLink, int] | None = None  # (pid, link, write end) of this driver


def driver_link() -> worker.DriverLink:
    """This process's `worker.DriverLink`, made once: the read end of a pipe whose write end
    stays open here until the process dies (os.pipe's fds are not inherited by anything this
    process starts, and the pipe is never written), with this process's pid and start time."""
    global _link
    if _link is None or _link[0] != os.getpid():
        r, w = os.pipe()
        _link = (os.getpid(), worker.DriverLink(os.getpid(), worker.proc_start_time(os.getpid()), r), w)
    return _link[1]


FORKSERVER_PRELOAD = ["pipeline.engine.worker"]
"""What the fork server imports before it forks a worker: the worker module first (it watches
the driver), then (`preload_of`) the module of the first run it is given and the modules that
module names in its `WORKER_PRELOAD`, so that no worker pays for them (stages.runs: torch,
~2.5 s, and torch._dynamo, ~1.5 s more, which torch.optim imports on an optimiser's first
construction; the engine's toy graph needs neither optimiser nor dynamo). Imported with one
BLAS/OpenMP thread (`_start_forkserver`), they start no thread, so forking from there is safe.
A run of another module imports it in its worker."""


def preload_of(job: Job) -> list[str]:
    """The fork server's modules for a pool whose first run is `job` (`FORKSERVER_PRELOAD`)."""
    module = job.spec.fn.split(":")[0]
    extra = getattr(importlib.import_module(module), "WORKER_PRELOAD", ())
    return list(dict.fromkeys([*FORKSERVER_PRELOAD, module, *extra]))


def _start_forkserver(link: worker.DriverLink) -> None:
    """Start multiprocessing's fork server now (if it is not running) with worker.DRIVER_ENV
    naming this driver, so the fork server (which imports pipeline.engine.worker first) watches
    it, and with one thread for the math libraries it preloads (`FORKSERVER_PRELOAD`); the
    variables are this process's only while the fork server starts."""
    changes = {worker.DRIVER_ENV: f"{link.pid}:{link.start}", **dict.fromkeys(worker.THREAD_VARS, "1")}
    with environ(changes):
        multiprocessing.forkserver.ensure_running()


def process_table() -> dict[int, tuple[int, int]]:
    """{pid: (parent pid, start time)} of every live process (zombies left out), from /proc."""
    try:
        names = os.listdir("/proc")
    except OSError:  # not Linux: nothing to guard by pid
        return {}
    stats = ((int(name), worker.proc_stat(int(name))) for name in names if name.isdigit())
    return {pid: stat for pid, stat in stats if stat is not None}


def _children(pid: int) -> dict[int, int]:
    """{pid: start time} of the live children of `pid`."""
    return {p: start for p, (ppid, start) in process_table().items() if ppid == pid}


def _descendants(roots: dict[int, int]) -> dict[int, int]:
    """{pid: start time} of those of `roots` still alive (the same process: the same start
    time) and of every live descendant of them."""
    table = process_table()
    kids: dict[int, list[int]] = {}
    for p, (ppid, _) in table.items():
        kids.setdefault(ppid, []).append(p)
    out = {p: s for p, s in roots.items() if p in table and table[p][1] == s}
    stack = list(out)
    while stack:
        for c in kids.get(stack.pop(), []):
            if c not in out:
                out[c] = table[c][1]
                stack.append(c)
    return out


REAP_INTERVAL = 0.5  # seconds between two looks of the reaper at the processes it guards


def _reaper(tokens: list[str]) -> None:
    """The reaper's main (`python -c ...`, started by `_start_reaper`): guard the processes
    named by `tokens` ("pid:start") and their descendants, looking again every REAP_INTERVAL
    (a process that has left the tree, e.g. a raylet's agent whose raylet died, stays guarded);
    when stdin reads EOF (the driver closed it or died), SIGKILL every guarded process left."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # ^C is the driver's to handle
    guarded = {int(p): int(s) for p, s in (t.split(":") for t in tokens)}
    while True:
        guarded = _descendants(guarded)  # the new ones in, the dead ones out
        ready, _, _ = select.select([0], [], [], REAP_INTERVAL)
        if ready and not os.read(0, 4096):
            break
    deadline = time.monotonic() + 5.0
    while time.monotonic() < deadline:
        left = _descendants(guarded)
        guarded.update(left)
        if not left:
            return
        for pid in left:
            with contextlib.suppress(OSError):
                os.kill(pid, signal.SIGKILL)
        time.sleep(0.05)


def _start_reaper(roots: dict[int, int]) -> subprocess.Popen:
    """A reaper process (`_reaper`) for `roots` and their descendants as they are now; its
    stdin's write end is only this process's, so it fires when this process dies. In a
    session of its own, so a signal to the driver's process group leaves it to do its job."""
    tokens = [f"{p}:{s}" for p, s in _descendants(roots).items()]
    package_root = str(Path(__file__).resolve().parents[2])
    env = {**os.environ, "PYTHONPATH": os.pathsep.join(filter(None, [package_root, os.environ.get("PYTHONPATH")]))}
    return subprocess.Popen(
        [
            sys.executable,
            "-c",
            "import sys; from pipeline.engine.executors import _reaper; _reaper(sys.argv[1:])",
            *tokens,
        ],
        stdin=subprocess.PIPE,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
        env=env,
        start_new_session=True,
    )


class LocalExecutor:
    """A `ProcessPoolExecutor` of `jobs` workers on this machine.

    Workers come from a fork server ("forkserver", the default) that has imported
    `pipeline.engine.worker` and the first run's module (`FORKSERVER_PRELOAD`) and run
    nothing, so each starts clean and cheaply; "spawn" starts each from a fresh interpreter. Either way a worker
    takes the driver's environment as it was when the pool started and sets one
    BLAS/OpenMP/torch thread before the run's module is imported. A worker that dies (SIGKILL, out of memory, segfault) breaks the pool: the
    runs in flight at that moment are reported failed and the next submit starts a fresh
    pool, so the remaining runs go on. As with any multiprocessing code, a script that drives
    the engine itself needs the `if __name__ == "__main__":` guard (`python -m pipeline` has it).
    If the driver dies, the workers and the fork server exit at once (`driver_link`,
    worker.DriverLink), leaving their runs partial; the resource tracker follows them.
    """

    def __init__(self, jobs: int | None = None, context: str = "forkserver"):
        self.jobs = int(jobs or available_cpus())
        if self.jobs < 1:
            raise ValueError(f"--jobs must be >= 1, got {jobs}")
        if context not in ("forkserver", "spawn"):
            raise ValueError(f"context must be 'forkserver' or 'spawn', got {context!r}")
        self._context = multiprocessing.get_context(context)
        self._pool: cf.ProcessPoolExecutor | None = None
        self._jobs: dict[cf.Future, Job] = {}

    def _ensure_pool(self, job: Job) -> cf.ProcessPoolExecutor:
        if self._pool is None:
            link = driver_link()
            if self._context.get_start_method() == "forkserver":
                # the preload of the fork server's first start stands for the rest of this process
                self._context.set_forkserver_preload(preload_of(job))
                _start_forkserver(link)
            self._pool = cf.ProcessPoolExecutor(
                max_workers=self.jobs,
                mp_context=self._context,
                initializer=worker.init_worker,
                initargs=(dict(os.environ), link),
            )
        return self._pool

    def submit(self, job: Job) -> cf.Future:
        try:
            fut = self._ensure_pool(job).submit(worker.execute, job)
        except cf.process.BrokenProcessPool:
            self._discard_pool()
            fut = self._ensure_pool(job).submit(worker.execute, job)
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
                out.append(
                    (
                        fut,
                        _crashed(
                            job,
                            RuntimeError(
                                f"a worker process died (killed or crashed) while this run was in flight ({err})"
                            ),
                        ),
                    )
                )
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
    A local instance this executor started (the processes `ray.init` started) goes with the
    driver: `close` shuts it down, and if the driver dies first a reaper process
    (`_start_reaper`) SIGKILLs what is left of it (otherwise Ray's agents linger ~60 s).
    """

    def __init__(self, jobs: int | None = None, address: str | None = None, **init_kwargs: Any):
        ray = self._ray = _import_ray()
        self._owns = False
        self._reaper: subprocess.Popen | None = None
        if not ray.is_initialized():
            init_kwargs.setdefault("include_dashboard", False)
            init_kwargs.setdefault("log_to_driver", False)
            before = _children(os.getpid())
            ray.init(address=address, **init_kwargs)
            self._owns = True
            started = {p: s for p, s in _children(os.getpid()).items() if before.get(p) != s}
            if started:  # a local instance of our own (joining one starts nothing)
                self._reaper = _start_reaper(started)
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
        if self._reaper is not None:  # whatever the shutdown left: SIGKILL, then it exits
            assert self._reaper.stdin is not None  # started with stdin=PIPE
            with contextlib.suppress(OSError):
                self._reaper.stdin.close()
            with contextlib.suppress(subprocess.TimeoutExpired):
                self._reaper.wait(timeout=10)
            self._reaper = None


class RemoteExecutor:
    """`inner` with the remote cache `remote` (module docstring). `scratch` (a Ray cluster
    without a shared disk: the default for Ray) runs each job in its worker's scratch folder,
    `scratch_dir` where given (else the worker's default, `worker.scratch_folder`); otherwise
    the workers write the driver's results folder and the driver pushes each finished run.
    A run the remote holds done is pulled (checked) instead of sent. A run whose push or
    pull fails is reported failed, with the reason."""

    def __init__(self, inner: Executor, remote: Remote, scratch: bool = False, scratch_dir: str | None = None):
        self.inner, self.remote, self.scratch, self.scratch_dir = inner, remote, scratch, scratch_dir
        self.jobs = inner.jobs
        self._jobs: dict[Any, Job] = {}
        self._settled: dict[object, RunResult] = {}  # handles of jobs not sent: pulled, or refused
        self._shared: set[str] = set()  # keys the remote holds as the driver's results do
        self._policies_pushed = False

    def submit(self, job: Job) -> Any:
        pulled = self._pulled(job)
        if pulled is not None:
            handle = object()
            self._settled[handle] = pulled
            return handle
        if self.scratch:
            try:
                self._share_inputs(job)
            except Exception as err:  # noqa: BLE001 - the run fails, the others go on
                handle = object()
                self._settled[handle] = _crashed(job, RuntimeError(f"could not push what it consumes: {err}"))
                return handle
            job = dataclasses.replace(job, remote=self.remote.url, scratch=self.scratch_dir)
        handle = self.inner.submit(job)
        self._jobs[handle] = job
        return handle

    def _pulled(self, job: Job) -> RunResult | None:
        """The run pulled, checked, if the remote holds it done: a stage planned in a later
        round (`graph._replan`) has runs that `sync.pull_plan` could not see. None: run it."""
        spec = job.spec
        try:
            if not self.remote.pull_run(spec.key(), job.results):
                return None
        except RemoteError as err:  # refused (quarantined) or unreadable: trained instead
            print(f"{spec.label} ({spec.key()}): {err}; it will be trained", file=sys.stderr, flush=True)
            return None
        self._shared.add(spec.key())
        return RunResult(spec.key(), spec.label, True, "", str(run_dir(job.results, spec.key()) / LOG), 0.0)

    def _share_inputs(self, job: Job) -> None:
        """Push the inputs of `job` and the driver's policy files, where the remote lacks them."""
        for inp in job.spec.inputs.values():
            key = inp.key()
            if key not in self._shared:
                self.remote.push_run(run_dir(job.results, key), key)
                self._shared.add(key)
        if not self._policies_pushed and named_hashes(job.spec.config):
            from pipeline.zoo.policy import stores  # only a run that names policy files needs them

            self.remote.push_policies([Path(job.results) / "policies", *stores()])
            self._policies_pushed = True

    def wait(self, handles: list[Any], timeout: float) -> list[tuple[Any, RunResult]]:
        settled = [(h, self._settled.pop(h)) for h in handles if h in self._settled]
        if settled:
            return settled
        out = []
        for handle, res in self.inner.wait(handles, timeout):
            job = self._jobs.pop(handle)
            out.append((handle, self._settle(job, res) if res.ok else res))
        return out

    def _settle(self, job: Job, res: RunResult) -> RunResult:
        """A finished run made the driver's: pulled (checked) from the remote, or pushed to it."""
        key = job.spec.key()
        rdir = run_dir(job.results, key)
        try:
            if self.scratch:
                if not self.remote.pull_run(key, job.results):
                    raise RemoteError(f"its worker reported it done, but {self.remote.shown} has no DONE of it")
                res = dataclasses.replace(res, log=str(rdir / LOG))
            else:
                self.remote.push_run(rdir, key)
        except Exception as err:  # noqa: BLE001 - the run fails, the others go on
            where = "pull it from" if self.scratch else "push it to"
            return dataclasses.replace(res, ok=False, error=f"could not {where} {self.remote.shown}: {err}")
        self._shared.add(key)
        return res

    def close(self, cancel: bool = False) -> None:
        self.inner.close(cancel)


def make_executor(
    name: str, jobs: int | None = None, address: str | None = None, remote: Remote | None = None
) -> Executor:
    """`name`'s executor; with a remote, a RemoteExecutor over it (Ray: scratch folders)."""
    if name == "local":
        inner: Executor = LocalExecutor(jobs)
    elif name == "ray":
        inner = RayExecutor(jobs, address=address)
    else:
        raise ValueError(f"unknown executor {name!r} (known: local, ray)")
    return inner if remote is None else RemoteExecutor(inner, remote, scratch=name == "ray")
