"""What runs inside a worker process (local pool or Ray): one run, start to DONE.

`execute(job)` is the only entry point. It caps the math libraries at one thread, writes
spec.json, sends the process's stdout and stderr to the run's log, calls
`fn(config, seed, ctx)`, and on success writes DONE last. A failing run returns its error
(the traceback is in its log) and leaves no DONE; it never raises.

One process at a time runs a run folder: `execute` holds the folder's OS lock
(`pipeline.core.io.folder_lock`, released by the kernel when its holder dies) from before spec.json
until after DONE. A folder that another live process holds is not touched at all: the run is
reported failed, "another process is running" it.

A worker never outlives the driver that started it. The pool's initializer (`init_worker`)
gets a `DriverLink`: the read end of a pipe whose only write end the driver holds, and the
driver's pid and start time. A watchdog thread (`watch_driver`) exits the process with
`os._exit` as soon as the pipe reads EOF or that pid no longer is the same process (a
`kill -9` of the driver included); the run in flight is left partial, to resume. A worker
forked by a fork server also asks the kernel for SIGKILL when the fork server dies
(PR_SET_PDEATHSIG), and the fork server, which imports this module first, watches the driver
the same way when the driver started it with `DRIVER_ENV` set (`executors.LocalExecutor`).
"""

from __future__ import annotations

import contextlib
import ctypes
import dataclasses
import io
import json
import os
import select
import signal
import sys
import tempfile
import threading
import time
import traceback
from dataclasses import dataclass
from multiprocessing import context, reduction
from pathlib import Path

from pipeline.core.io import FolderBusy, folder_lock
from pipeline.core.stores import searched_first
from pipeline.engine.memo import MEMO_DIR
from pipeline.engine import cache, remote
from pipeline.engine.spec import RunSpec, resolve

THREAD_VARS = (
    "OMP_NUM_THREADS",
    "MKL_NUM_THREADS",
    "OPENBLAS_NUM_THREADS",
    "NUMEXPR_NUM_THREADS",
    "VECLIB_MAXIMUM_THREADS",
)


@dataclass(frozen=True)
class Job:
    """A run as shipped to a worker. `results` is absolute, so any worker's cwd will do.

    With `remote` (a remote cache's URL, remote.py) the worker never touches `results`, the
    driver's folder, which it may not see: it runs in `scratch` (`scratch_folder`), pulls
    what the run consumes from the remote and pushes the run there once it is done."""

    spec: RunSpec
    results: str
    command: str = ""
    keep_checkpoints: bool = False
    remote: str | None = None
    scratch: str | None = None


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


def init_worker(environ: dict[str, str] | None = None, driver: "DriverLink | None" = None) -> None:
    """Process-pool initializer: runs in each fresh worker before any task. `environ` is the
    driver's environment (a fork server's own may be older); `driver` ties this worker's life
    to the driver's (module docstring)."""
    if driver is not None:
        parent = os.getppid()
        if parent != driver.pid:  # forked by a fork server: go when it goes
            _set_pdeathsig()
            if os.getppid() != parent:  # it went before we asked
                os._exit(DRIVER_GONE_EXIT)
        watch_driver(driver)
    if environ is not None:
        os.environ.clear()
        os.environ.update(environ)
    limit_threads()


# ---- a worker never outlives its driver ---------------------------------------------------

DRIVER_ENV = "PIPELINE_ENGINE_DRIVER"  # "<pid>:<start time>", set only while a fork server starts
DRIVER_GONE_EXIT = 75  # the exit status of a process whose driver is gone
WATCH_INTERVAL = 1.0  # seconds between two looks at /proc/<driver pid>/stat
_PR_SET_PDEATHSIG = 1
_watching: set[int] = set()  # the pids (this process, after forks) that have a watchdog
_in_flight: list[str] = []  # the label of the run this worker is executing, if any


def proc_stat(pid: int) -> tuple[int, int] | None:
    """(parent pid, start time) of live process `pid` (/proc/<pid>/stat fields 4 and 22, the
    start in clock ticks since boot), or None if there is no such process or it is a zombie."""
    try:
        with open(f"/proc/{pid}/stat", "rb") as f:
            stat = f.read()
    except OSError:
        return None
    fields = stat[stat.rindex(b")") + 2 :].split()
    if fields[0] in (b"Z", b"X"):
        return None
    return int(fields[1]), int(fields[19])


def proc_start_time(pid: int) -> int | None:
    """The start time of process `pid` (`proc_stat`): with the pid, a process's identity."""
    stat = proc_stat(pid)
    return None if stat is None else stat[1]


class DriverLink:
    """What a worker watches to know its driver is alive: `fd`, the read end of a pipe whose
    write end only the driver holds (it reads EOF the moment the driver dies, however), and
    the driver's `pid` and `start` time (`proc_start_time`), which a reused pid cannot match.

    Pickled into a pool's initializer arguments while multiprocessing starts a worker, the
    fd travels with the worker (multiprocessing.reduction.DupFd); unpickled elsewhere it
    becomes None and only the pid is watched."""

    def __init__(self, pid: int, start: int | None, fd: int | None = None):
        self.pid, self.start, self.fd = pid, start, fd

    def __reduce__(self):
        if self.fd is None or context.get_spawning_popen() is None:
            return DriverLink, (self.pid, self.start, None)
        return _rebuild_link, (self.pid, self.start, reduction.DupFd(self.fd))

    def alive(self) -> bool:
        return proc_start_time(self.pid) == self.start


def _rebuild_link(pid: int, start: int | None, dup) -> DriverLink:
    return DriverLink(pid, start, dup.detach())


def _set_pdeathsig() -> None:
    """Ask the kernel to SIGKILL this process when its parent thread dies (Linux only). Only
    for a fork server's children: a fork server forks from its one (main) thread."""
    with contextlib.suppress(Exception):
        libc = ctypes.CDLL(None, use_errno=True)
        arg = ctypes.c_ulong
        libc.prctl(ctypes.c_int(_PR_SET_PDEATHSIG), arg(signal.SIGKILL), arg(0), arg(0), arg(0))


def _driver_gone(link: DriverLink, grace: float) -> None:
    time.sleep(grace)
    label = _in_flight[-1] if _in_flight else None
    if label is not None:  # fd 2 is the run's log: say why the attempt ends here
        with contextlib.suppress(Exception):
            os.write(
                2,
                f"==== {label} abandoned at {time.strftime('%Y-%m-%d %H:%M:%S')}: its driver (pid "
                f"{link.pid}) is gone; left partial, to resume\n".encode(),
            )
    os._exit(DRIVER_GONE_EXIT)


def _identity(fd: int) -> tuple[int, int]:
    st = os.fstat(fd)
    return st.st_dev, st.st_ino


def _watch(link: DriverLink, grace: float) -> None:
    pipe = None
    if link.fd is not None:
        try:
            pipe = _identity(link.fd)
        except OSError:
            link.fd = None
    while True:
        if link.fd is not None:
            try:
                if _identity(link.fd) != pipe:  # closed and reused by the run: never read it
                    raise OSError("the driver pipe's fd is no longer the pipe")
                ready, _, _ = select.select([link.fd], [], [], WATCH_INTERVAL)
                if ready and not os.read(link.fd, 1):
                    _driver_gone(link, grace)  # EOF: every write end is closed
            except OSError:
                link.fd = None
        else:
            time.sleep(WATCH_INTERVAL)
        if link.start is not None and not link.alive():
            _driver_gone(link, grace)


def watch_driver(link: DriverLink, grace: float = 0.0) -> None:
    """Start a daemon thread that ends this process (os._exit) `grace` seconds after it sees
    the driver gone; once per process (a forked child starts its own: threads do not survive
    a fork)."""
    if os.getpid() in _watching:
        return
    _watching.add(os.getpid())
    threading.Thread(target=_watch, args=(link, grace), name="pipeline-driver-watchdog", daemon=True).start()


def _watch_from_environment() -> None:
    """In a fork server that preloads this module: watch the driver that `DRIVER_ENV` names,
    when it is this process's parent (the driver sets it only while it starts its fork
    server). Removed from the environment, so the workers forked from here never see it."""
    value = os.environ.pop(DRIVER_ENV, None)
    if not value:
        return
    try:
        pid, start = (int(v) for v in value.split(":"))
    except ValueError:
        return
    if pid == os.getppid() and proc_start_time(pid) == start:
        # the workers see the driver go first (their pipe) and exit on their own, noting it in
        # their runs' logs; a worker still there after the grace is SIGKILLed (PR_SET_PDEATHSIG).
        # This thread never forks, imports or takes a lock a child could inherit held.
        watch_driver(DriverLink(pid, start), grace=WATCH_INTERVAL)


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
    text = io.TextIOWrapper(os.fdopen(os.dup(log_fd), "wb", buffering=0), line_buffering=True, write_through=True)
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
    """Run one job to DONE (see module docstring), holding its run folder's lock throughout;
    a folder another live process holds is reported failed and left untouched."""
    if job.remote is not None:
        return _execute_in_scratch(job)
    spec = job.spec
    key, label = spec.key(), spec.label
    rdir = cache.run_dir(job.results, key)
    try:
        rdir.mkdir(parents=True, exist_ok=True)
        lock = folder_lock(rdir)
        lock.__enter__()
    except FolderBusy as err:
        return RunResult(
            key, label, False, f"another process is running this run's folder: {err}", str(rdir / cache.LOG), 0.0
        )
    except Exception as err:  # noqa: BLE001 - reported, never raised
        return RunResult(
            key, label, False, f"could not lock {rdir}: {type(err).__name__}: {err}", str(rdir / cache.LOG), 0.0
        )
    _in_flight.append(label)
    try:
        return _execute(job)
    finally:
        _in_flight.pop()
        lock.__exit__(None, None, None)


SCRATCH_ENV = "PIPELINE_SCRATCH"  # a node's scratch folder for runs with a remote (default: in the temp dir)


def scratch_folder(job: Job) -> Path:
    """Where a job with a remote runs on this node: its `scratch`, else $PIPELINE_SCRATCH,
    else a folder of this user's in the temp dir. Runs stay there after their push, so the
    runs of the node that consume them pull nothing."""
    default = Path(tempfile.gettempdir()) / f"pipeline-scratch-{os.getuid()}"
    return Path(job.scratch or os.environ.get(SCRATCH_ENV) or default).resolve()


def _execute_in_scratch(job: Job) -> RunResult:
    """`execute` for a job with a remote: pull its inputs and the policy files its config
    names into the scratch folder, run it there, push it."""
    spec = job.spec
    key, label = spec.key(), spec.label
    scratch = scratch_folder(job)
    log = str(cache.run_dir(scratch, key) / cache.LOG)
    shown = remote.redact(job.remote or "")
    try:
        rem = _remote(job.remote or "")
        _fetch_inputs(rem, spec, scratch)
        store = _pull_policies(rem, spec.config, scratch / remote.POLICIES)
    except Exception as err:  # noqa: BLE001 - reported, never raised
        return RunResult(key, label, False, f"could not pull what it consumes from {shown}: {err}", log)
    with _policy_store(store):
        res = execute(dataclasses.replace(job, results=str(scratch), remote=None, scratch=None))
    if not res.ok:
        return res
    try:
        rem.push_run(cache.run_dir(scratch, key), key)
    except Exception as err:  # noqa: BLE001
        return dataclasses.replace(res, ok=False, error=f"could not push it to {shown}: {err}")
    return res


_remotes: dict[tuple[int, str], "remote.Remote"] = {}  # (pid, url): a Ray worker runs many runs


def _remote(url: str) -> "remote.Remote":
    if (os.getpid(), url) not in _remotes:
        _remotes[(os.getpid(), url)] = remote.open_remote(url)
    return _remotes[(os.getpid(), url)]


def _fetch_inputs(rem: "remote.Remote", spec: RunSpec, scratch: Path) -> None:
    """The runs `spec` consumes into `scratch`, and, where the remote holds them, the runs
    those consumed: a learner run's final.pt names its skills file by its absolute path (in
    the scratch folder, the same path on every node of a cluster), which exporting it reads."""
    direct = [inp.key() for inp in spec.inputs.values()]
    stack, seen = list(direct), set()
    while stack:
        key = stack.pop()
        if key in seen:
            continue
        seen.add(key)
        try:
            rem.fetch_run(key, scratch)
        except remote.RemoteError:
            if key in direct:
                raise
            continue
        with contextlib.suppress(OSError, ValueError, AttributeError):
            stack.extend(json.loads((cache.run_dir(scratch, key) / cache.SPEC).read_text()).get("inputs", {}).values())


def _pull_policies(rem: "remote.Remote", config: dict, store: Path) -> Path | None:
    """The policy files `config` names, and the skills files those fly, pulled into `store`;
    the store if it holds any."""
    pulled = rem.pull_policies(remote.named_hashes(config), store)
    if not pulled:
        return None
    from pipeline.zoo.policy import catalog_of  # a run that names policies imports torch anyway

    wanted = set(pulled)
    skills = sorted({e.skills_sha256 for e in catalog_of(store) if e.sha256 in wanted and e.skills_sha256})
    rem.pull_policies(skills, store)
    return store


def _policy_store(store: Path | None) -> contextlib.AbstractContextManager:
    """The zoo searches `store` first while the run runs (a Ray worker runs many runs)."""
    return contextlib.nullcontext() if store is None else searched_first(store)


def _execute(job: Job) -> RunResult:
    """`execute` once the run folder's lock is held."""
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
        memo_dir=cache.cache_root(job.results) / MEMO_DIR,
        code_version=spec.code_version,
    )
    with _redirect_output(log):
        print(f"==== {label} key={key} pid={os.getpid()} started {time.strftime('%Y-%m-%d %H:%M:%S')}", flush=True)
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
            return RunResult(
                key, label, False, message[0] if message else type(err).__name__, str(log), time.perf_counter() - t0
            )
        print(f"==== {label} done in {seconds:.1f}s", flush=True)
    return RunResult(key, label, True, "", str(log), seconds)


_watch_from_environment()  # a fork server preloading this module watches its driver (DRIVER_ENV)
