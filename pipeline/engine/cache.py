"""The content-addressed run cache: one directory per run key.

    results/cache/<key>/
      spec.json      written first: key, stage, name, fn, resolved config, seed, code version,
                     the keys of its inputs, the command that asked for it
      ...            the run's outputs: anything the run writes (the run owns its directory)
      ckpt/          the run's checkpoints (ctx.checkpoint_dir); removed once the run is done
      progress.json  {"env_steps": ..., "total": ...}, written by ctx.report_progress
      run.log        the worker's stdout and stderr, one section per attempt
      DONE           written last, atomically (temp file + os.replace): a sha256 manifest
                     of every output file, the run's digest and its inputs' digests

A run is *done* only when DONE parses, names the directory's key and its manifest matches
the files on disk (the same set of output files, each with the same size and sha256), and
no input it consumed has been rebuilt with different content since (below). A directory
without DONE (an interrupted run) is *partial* and resumes in place from its checkpoint. A
directory whose DONE is there but fails the check (corrupt: changed, missing or extra
outputs, an unreadable DONE; or stale) is partial too, but is never resumed: `reproduce`
moves it aside whole to `<results>/quarantine/<key>-<n>/` (`quarantine`) and runs it again
in a fresh directory, so no file from before it can be blessed by a new DONE.
`spec.json`, `progress.json`, `run.log`, `DONE`, `ckpt/` and dot files are not outputs.

Digests. A run's *digest* says what its consumers read of it: `fn.digest(run_dir) -> str`
where the run function has that attribute (a learner run: its evaluation table without the
timing columns, and its final weights), else a hash of the manifest's sha256s. It is
computed once, when the run finishes, and kept in DONE ("digest"). When a run starts,
`prepare` reads the digest of each input from the input's DONE (computing it for a DONE
written before digests existed) and keeps it in spec.json; `finish` copies those into DONE
("inputs": {name: {"key", "digest", "manifest"}}, "manifest" the hash of the input's DONE
manifest). A done run whose recorded input digest differs from that input's current DONE
digest is *stale* (`input_change`): the input was rebuilt with different content. An input
rebuilt to the same content (same digest: only timing columns or a recording changed) makes
nothing stale. A DONE without "inputs" (written before this) is never stale.
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import os
import shutil
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from pipeline.core.io import LOCK_FILE, FolderBusy, folder_lock, sha256_file
from pipeline.engine.spec import RunSpec, canonical_json, resolve

SPEC, PROGRESS, LOG, DONE, CKPT = "spec.json", "progress.json", "run.log", "DONE", "ckpt"
RESERVED = frozenset({SPEC, PROGRESS, LOG, DONE, CKPT})
CACHE_DIR = "cache"
QUARANTINE_DIR = "quarantine"  # <results>/quarantine/<key>-<n>/: corrupt or stale runs, moved aside
DONE_FORMAT = 2  # 2: "digest" and "inputs" (format 1 DONEs still read)
INPUT_DIGESTS = "input_digests"  # spec.json: the inputs' digests when the run started


def cache_root(results: str | os.PathLike) -> Path:
    return Path(results) / CACHE_DIR


def run_dir(results: str | os.PathLike, spec_or_key: RunSpec | str) -> Path:
    key = spec_or_key if isinstance(spec_or_key, str) else spec_or_key.key()
    return cache_root(results) / key


def write_atomic(path: Path, text: str) -> None:
    """Write `text` to `path` so a reader sees the old file or the new one, never a torn one."""
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    with open(tmp, "w") as f:
        f.write(text)
        f.flush()
        os.fsync(f.fileno())
    os.replace(tmp, path)


def _fsync_dir(path: Path) -> None:
    try:
        fd = os.open(path, os.O_RDONLY)
    except OSError:  # pragma: no cover - platforms without directory fds
        return
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def output_files(rdir: Path) -> list[str]:
    """Relative paths of the run's output files, sorted (reserved names and dot files left out)."""
    out = []
    for root, dirs, files in os.walk(rdir):
        rel_root = Path(root).relative_to(rdir)
        top = rel_root == Path(".")
        dirs[:] = sorted(d for d in dirs if not d.startswith(".") and not (top and d in RESERVED))
        for name in files:
            if name.startswith(".") or (top and name in RESERVED):
                continue
            out.append((rel_root / name).as_posix())
    return sorted(out)


def manifest(rdir: Path) -> dict[str, dict[str, Any]]:
    return {rel: {"size": (rdir / rel).stat().st_size, "sha256": sha256_file(rdir / rel)} for rel in output_files(rdir)}


@dataclass(frozen=True)
class RunState:
    """`state` is "done", "partial" or "missing"; `reason` says why a directory is partial."""

    state: str
    reason: str = ""
    env_steps: int | None = None
    total: int | None = None
    seconds: float | None = None  # a done run: how long its last attempt took (DONE)
    rebuild: bool = False  # partial with a DONE that fails the check: quarantine, run afresh
    done: dict | None = field(default=None, repr=False, compare=False)  # a done run: its parsed DONE


def read_progress(rdir: Path) -> dict[str, Any]:
    try:
        return json.loads((rdir / PROGRESS).read_text())
    except (OSError, ValueError):
        return {}


def inspect(rdir: Path, key: str | None = None, verify: bool = True) -> RunState:
    """The state of a run directory, checking DONE's manifest against the files (see module doc)."""
    key = key or rdir.name
    if not rdir.is_dir():
        return RunState("missing")
    progress = read_progress(rdir)
    steps, total = progress.get("env_steps"), progress.get("total")

    def partial(reason: str, rebuild: bool = True) -> RunState:
        return RunState("partial", reason, steps, total, rebuild=rebuild)

    done_path = rdir / DONE
    if not done_path.exists():
        return partial("no DONE marker (interrupted or still running)", rebuild=False)
    try:
        done = json.loads(done_path.read_text())
        files = done["files"]
        if not isinstance(files, dict):
            raise TypeError("files is not a mapping")
    except (OSError, ValueError, KeyError, TypeError) as err:
        return partial(f"corrupt: DONE is unreadable ({err})")
    if done.get("key") != key:
        return partial(f"corrupt: DONE names key {done.get('key')!r}, the directory is {key!r}")
    on_disk = output_files(rdir)
    missing = sorted(set(files) - set(on_disk))
    extra = sorted(set(on_disk) - set(files))
    if missing:
        return partial(
            f"corrupt: output {missing[0]!r} listed in DONE is missing"
            + (f" (and {len(missing) - 1} more)" if len(missing) > 1 else "")
        )
    if extra:
        return partial(
            f"corrupt: output {extra[0]!r} is not in DONE's manifest"
            + (f" (and {len(extra) - 1} more)" if len(extra) > 1 else "")
        )
    for rel, entry in files.items():
        path = rdir / rel
        if path.stat().st_size != entry.get("size"):
            return partial(f"corrupt: output {rel!r} has changed size since DONE was written")
        if verify and sha256_file(path) != entry.get("sha256"):
            return partial(f"corrupt: output {rel!r} does not match its checksum in DONE")
    return RunState("done", "", done.get("env_steps", steps), total, done.get("seconds"), done=done)


def status(spec: RunSpec, results: str | os.PathLike, verify: bool = True) -> str:
    """ "done", "partial" or "missing" for a spec under `results` (its own files only; see
    `graph.plan_status` for the inputs' digests)."""
    return inspect(run_dir(results, spec), spec.key(), verify).state


# ---- digests ------------------------------------------------------------------------------


def manifest_hash(files: dict[str, dict[str, Any]]) -> str:
    """One hash of a DONE manifest (names, sizes, sha256s): equal iff the files are."""
    return hashlib.sha256(canonical_json(files).encode()).hexdigest()


def default_digest(files: dict[str, dict[str, Any]]) -> str:
    """The digest of a run whose function declares none: the sha256s of its outputs."""
    return (
        "files:"
        + hashlib.sha256(canonical_json({rel: e.get("sha256") for rel, e in files.items()}).encode()).hexdigest()
    )


def compute_digest(rdir: Path, fn_path: str | None, files: dict[str, dict[str, Any]]) -> str:
    """The digest of the run in `rdir` (module doc): `fn.digest(rdir)` where the run function
    `fn_path` declares one, else `default_digest(files)`."""
    fn = resolve(fn_path) if fn_path else None
    digest = getattr(fn, "digest", None)
    if digest is None:
        return default_digest(files)
    out = digest(rdir)
    if not isinstance(out, str) or not out:
        raise TypeError(f"{fn_path}.digest({rdir}) returned {out!r}, not a non-empty string")
    return out


def read_done(rdir: Path) -> dict:
    done = json.loads((rdir / DONE).read_text())
    if not isinstance(done, dict) or not isinstance(done.get("files"), dict):
        raise ValueError(f"{rdir / DONE} has no manifest")
    return done


def done_digest(rdir: Path, done: dict) -> str:
    """The digest a done run's DONE holds, computed now for a DONE written before digests."""
    digest = done.get("digest")
    if isinstance(digest, str) and digest:
        return digest
    fn_path = None
    try:
        fn_path = json.loads((rdir / SPEC).read_text()).get("fn")
    except (OSError, ValueError):
        pass
    return compute_digest(rdir, fn_path, done["files"])


def input_record(rdir: Path, key: str) -> dict[str, str]:
    """What a consumer keeps of one input (a done run in `rdir`): {"key", "digest", "manifest"}."""
    done = read_done(rdir)
    return {"key": key, "digest": done_digest(rdir, done), "manifest": manifest_hash(done["files"])}


def input_change(recorded: Any, key: str, rdir: Path, done: dict) -> str:
    """Why the done input `key` (in `rdir`, DONE `done`) is not what a consumer recorded of it
    (`recorded`, from the consumer's DONE "inputs"), or "" when it is the same content."""
    if not isinstance(recorded, dict):
        return "its DONE does not record it"
    if recorded.get("key") != key:
        return f"its DONE records key {recorded.get('key')!r}"
    if recorded.get("manifest") == manifest_hash(done["files"]):
        return ""  # the very same files: nothing to compute
    try:
        current = done_digest(rdir, done)
    except Exception as err:  # noqa: BLE001 - an old DONE whose outputs the digest cannot read
        return f"its digest cannot be computed ({type(err).__name__}: {err})"
    if recorded.get("digest") == current:
        return ""  # rebuilt, to the same content
    return "it was rebuilt with different content since this run used it"


def stale_reason(spec: RunSpec, state: RunState, results: str | os.PathLike, input_states: dict[str, RunState]) -> str:
    """ "stale: ..." when a done run consumed an input that has since been rebuilt with
    different content; "" otherwise. Inputs that are not done are not compared (they run
    first, and the consumer is compared again once they are done: `graph.execute`)."""
    recorded = (state.done or {}).get("inputs")
    if not isinstance(recorded, dict):
        return ""  # a DONE from before digests: nothing to compare
    for name, inp in spec.inputs.items():
        ist = input_states.get(inp.key())
        if ist is None or ist.state != "done" or ist.done is None:
            continue
        why = input_change(recorded.get(name), inp.key(), run_dir(results, inp.key()), ist.done)
        if why:
            return f"stale: its input {name!r} ({inp.label}, {inp.key()}): {why}"
    return ""


# ---- moving a run aside ------------------------------------------------------------------


def quarantine_root(results: str | os.PathLike) -> Path:
    return Path(results) / QUARANTINE_DIR


def quarantine(results: str | os.PathLike, key: str, src: Path | None = None) -> Path:
    """Move results/cache/<key>/ (or `src`, a folder pulled for that key that failed its
    check: remote.py) whole to results/quarantine/<key>-<n>/ (n the first free integer from
    1) and return where it went. Nothing in it is changed or removed; nothing that reads runs
    looks there. The caller holds the results lock (graph.ResultsLock)."""
    src = run_dir(results, key) if src is None else src
    base = quarantine_root(results)
    base.mkdir(parents=True, exist_ok=True)
    n = 1
    while (base / f"{key}-{n}").exists() or (base / f"{key}-{n}").is_symlink():
        n += 1
    dst = base / f"{key}-{n}"
    with _unless_in_use(src):
        shutil.move(str(src), str(dst))  # a rename on one file system
    _fsync_dir(src.parent)
    _fsync_dir(base)
    return dst


@contextlib.contextmanager
def _unless_in_use(rdir: Path):
    """Hold the run folder's lock (pipeline.core.io.folder_lock, which a worker holds while it runs
    the folder) around a move; an OSError if another live process holds it. A folder without
    a .lock file has no holder: none is created there (the folder is moved as it is)."""
    if not (rdir / LOCK_FILE).exists():
        yield
        return
    try:
        lock = folder_lock(rdir)
        lock.__enter__()
    except FolderBusy as err:
        raise OSError(f"{rdir} is in use by another process ({err})") from None
    try:
        yield
    finally:
        lock.__exit__(None, None, None)


# ---- the writing side (used inside the worker) ------------------------------------------


def prepare(rdir: Path, spec: RunSpec, command: str) -> None:
    """Start (or restart) a run: spec.json first (with the digests of its inputs, read from
    their DONEs now), a stale DONE removed. Outputs and ckpt/ stay: the run owns them and
    resumes from its checkpoint."""
    inputs = {name: input_record(rdir.parent / inp.key(), inp.key()) for name, inp in spec.inputs.items()}
    rdir.mkdir(parents=True, exist_ok=True)
    (rdir / CKPT).mkdir(exist_ok=True)
    write_atomic(
        rdir / SPEC, json.dumps({**spec.to_json(), "command": command, INPUT_DIGESTS: inputs}, indent=2) + "\n"
    )
    try:
        (rdir / DONE).unlink()
    except FileNotFoundError:
        pass
    _fsync_dir(rdir)


def finish(rdir: Path, key: str, seconds: float, keep_checkpoints: bool = False) -> dict:
    """Mark a run done: hash its outputs, compute its digest (the run function named in
    spec.json), write DONE atomically (last) with the inputs' digests `prepare` recorded,
    then drop ckpt/."""
    files = manifest(rdir)
    progress = read_progress(rdir)
    spec = json.loads((rdir / SPEC).read_text())
    done = {
        "format": DONE_FORMAT,
        "key": key,
        "files": files,
        "seconds": round(seconds, 3),
        "env_steps": progress.get("env_steps"),
        "finished": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
        "digest": compute_digest(rdir, spec.get("fn"), files),
    }
    if isinstance(spec.get(INPUT_DIGESTS), dict):  # absent: a spec.json from before digests
        done["inputs"] = spec[INPUT_DIGESTS]
    write_atomic(rdir / DONE, json.dumps(done, indent=1, sort_keys=True) + "\n")
    _fsync_dir(rdir)
    if not keep_checkpoints:
        shutil.rmtree(rdir / CKPT, ignore_errors=True)
    return done


@dataclass
class RunContext:
    """What a run function gets besides its config and seed.

    run_dir         write the outputs here (anything but the reserved names above)
    inputs          upstream run directories, by the names the spec gave them (all done)
    checkpoint_dir  run_dir/ckpt: save resumable state here; it survives a kill and is
                    removed once the run is done. A run must end with the same outputs
                    whether or not it resumed.
    key             the run's cache key
    memo_dir        <cache>/.memo (pipeline.engine.memo): results of pure pieces of a run,
                    shared by the runs of this cache; None: no memo (the same outputs, slower)
    code_version    the run's stage's code_version, for a memo entry's parts
    """

    run_dir: Path
    inputs: dict[str, Path]
    checkpoint_dir: Path
    key: str
    memo_dir: Path | None = None
    code_version: str = ""
    min_interval: float = 0.5
    _last_write: float = field(default=0.0, repr=False)
    _pending: tuple[int, int | None] | None = field(default=None, repr=False)

    def report_progress(self, env_steps: int, total: int | None = None, force: bool = False) -> None:
        """Record the environment steps done so far, of `total` when known (throttled to one
        write per `min_interval` seconds; the engine writes the last value when the run ends)."""
        self._pending = (int(env_steps), None if total is None else int(total))
        now = time.monotonic()
        if force or now - self._last_write >= self.min_interval:
            self.flush()

    def flush(self) -> None:
        if self._pending is None:
            return
        steps, total = self._pending
        self._pending, self._last_write = None, time.monotonic()
        write_atomic(
            self.run_dir / PROGRESS, json.dumps({"env_steps": steps, "total": total, "time": time.time()}) + "\n"
        )
