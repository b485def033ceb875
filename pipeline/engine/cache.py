"""The content-addressed run cache: one directory per run key.

    results/cache/<key>/
      spec.json      written first: key, stage, name, fn, resolved config, seed, code version,
                     the keys of its inputs, the command that asked for it
      ...            the run's outputs: anything the run writes (the run owns its directory)
      ckpt/          the run's checkpoints (ctx.checkpoint_dir); removed once the run is done
      progress.json  {"env_steps": ..., "total": ...}, written by ctx.report_progress
      run.log        the worker's stdout and stderr, one section per attempt
      DONE           written last, atomically (temp file + os.replace): a sha256 manifest
                     of every output file

A run is *done* only when DONE parses, names the directory's key and its manifest matches
the files on disk (the same set of output files, each with the same size and sha256).
Anything else under an existing directory is *partial*: it resumes from its checkpoint.
`spec.json`, `progress.json`, `run.log`, `DONE`, `ckpt/` and dot files are not outputs.
"""

from __future__ import annotations

import json
import os
import shutil
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from pipeline.io import sha256_file

from .spec import RunSpec

SPEC, PROGRESS, LOG, DONE, CKPT = "spec.json", "progress.json", "run.log", "DONE", "ckpt"
RESERVED = frozenset({SPEC, PROGRESS, LOG, DONE, CKPT})
CACHE_DIR = "cache"
DONE_FORMAT = 1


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
    return {rel: {"size": (rdir / rel).stat().st_size, "sha256": sha256_file(rdir / rel)}
            for rel in output_files(rdir)}


@dataclass(frozen=True)
class RunState:
    """`state` is "done", "partial" or "missing"; `reason` says why a directory is partial."""

    state: str
    reason: str = ""
    env_steps: int | None = None
    total: int | None = None
    seconds: float | None = None      # a done run: how long its last attempt took (DONE)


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

    def partial(reason: str) -> RunState:
        return RunState("partial", reason, steps, total)

    done_path = rdir / DONE
    if not done_path.exists():
        return partial("no DONE marker (interrupted or still running)")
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
        return partial(f"corrupt: output {missing[0]!r} listed in DONE is missing" +
                       (f" (and {len(missing) - 1} more)" if len(missing) > 1 else ""))
    if extra:
        return partial(f"corrupt: output {extra[0]!r} is not in DONE's manifest" +
                       (f" (and {len(extra) - 1} more)" if len(extra) > 1 else ""))
    for rel, entry in files.items():
        path = rdir / rel
        if path.stat().st_size != entry.get("size"):
            return partial(f"corrupt: output {rel!r} has changed size since DONE was written")
        if verify and sha256_file(path) != entry.get("sha256"):
            return partial(f"corrupt: output {rel!r} does not match its checksum in DONE")
    return RunState("done", "", done.get("env_steps", steps), total, done.get("seconds"))


def status(spec: RunSpec, results: str | os.PathLike, verify: bool = True) -> str:
    """"done", "partial" or "missing" for a spec under `results`."""
    return inspect(run_dir(results, spec), spec.key(), verify).state


# ---- the writing side (used inside the worker) ------------------------------------------

def prepare(rdir: Path, spec: RunSpec, command: str) -> None:
    """Start (or restart) a run: spec.json first, a stale DONE removed. Outputs and ckpt/ stay:
    the run owns them and resumes from its checkpoint."""
    rdir.mkdir(parents=True, exist_ok=True)
    (rdir / CKPT).mkdir(exist_ok=True)
    write_atomic(rdir / SPEC, json.dumps({**spec.to_json(), "command": command}, indent=2) + "\n")
    try:
        (rdir / DONE).unlink()
    except FileNotFoundError:
        pass
    _fsync_dir(rdir)


def finish(rdir: Path, key: str, seconds: float, keep_checkpoints: bool = False) -> dict:
    """Mark a run done: hash its outputs, write DONE atomically (last), then drop ckpt/."""
    files = manifest(rdir)
    progress = read_progress(rdir)
    done = {"format": DONE_FORMAT, "key": key, "files": files, "seconds": round(seconds, 3),
            "env_steps": progress.get("env_steps"), "finished": time.strftime("%Y-%m-%dT%H:%M:%S%z")}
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
    """

    run_dir: Path
    inputs: dict[str, Path]
    checkpoint_dir: Path
    key: str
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
        write_atomic(self.run_dir / PROGRESS,
                     json.dumps({"env_steps": steps, "total": total, "time": time.time()}) + "\n")
