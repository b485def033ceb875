"""File writes every part of the project shares: atomic replacement and content hashes.

A reader must never see half a file (a checkpoint, a figure, a completion marker), so every
output is written to a temporary file in the same folder, flushed to disk, and renamed over
the target in one step.
"""

from __future__ import annotations

import fcntl
import hashlib
import os
import re
import shutil
import uuid
from contextlib import contextmanager
from pathlib import Path
from typing import BinaryIO, Callable, Iterator

from pipeline.core.errors import UserError


def atomic_write(path: str | os.PathLike, write: Callable[[BinaryIO], object], durable: bool = True) -> Path:
    """Call `write(f)` on a temporary file beside `path`, then rename it to `path`; without
    `durable`, not fsynced (for a file a crash may lose, never tear: a reader still sees the
    old file or the whole new one)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.{uuid.uuid4().hex}.tmp")
    try:
        with open(tmp, "wb") as f:
            write(f)
            if durable:
                f.flush()
                os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    if not durable:
        return path
    fd = os.open(path.parent, os.O_RDONLY)  # make the rename itself durable
    try:
        os.fsync(fd)
    finally:
        os.close(fd)
    return path


def copy_atomic(src: str | os.PathLike, dst: str | os.PathLike) -> Path:
    """Copy `src` to `dst` so a reader sees the old `dst` or the whole new one."""
    with open(src, "rb") as f:
        return atomic_write(dst, lambda out: shutil.copyfileobj(f, out))


def sha256_file(path: str | os.PathLike) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 22), b""):
            h.update(block)
    return h.hexdigest()


# A column is a timing (wall-clock) value when one of its name's words is one of these, or
# when it ends in a seconds unit ("_s", "_sec", "_secs"; rates such as "env_steps_per_s" too).
TIMING_WORDS = frozenset(
    {
        "time",
        "times",
        "timing",
        "timestamp",
        "wall",
        "clock",
        "seconds",
        "secs",
        "sec",
        "duration",
        "elapsed",
        "runtime",
        "walltime",
    }
)
_TIMING_UNIT = re.compile(r"_(s|sec|secs)$")


def timing_columns(columns) -> list:
    """The columns of `columns` that hold timings or wall-clock values, by name (see
    TIMING_WORDS): left out of recordings and digests, since they differ between identical runs."""
    out = []
    for c in columns:
        name = str(c).lower()
        words = set(re.split(r"[^a-z0-9]+", name))
        if words & TIMING_WORDS or _TIMING_UNIT.search(name):
            out.append(c)
    return out


LOCK_FILE = ".lock"
_held: dict[str, list] = {}  # realpath of a folder -> [fd, depth] for the locks this process holds


class FolderBusy(UserError, RuntimeError):
    """Another live process holds the folder's lock."""


@contextmanager
def folder_lock(folder: str | os.PathLike):
    """Hold an exclusive OS lock on `folder/.lock` while a run writes into `folder`.

    The kernel releases it when the holder dies (kill -9 included), so a stale lock never
    blocks a resume; re-entrant within one process (the engine's worker holds it, and the
    training loop it calls takes it again). Raises `FolderBusy` at once if another process
    holds it. The folder must exist."""
    real = os.path.realpath(folder)
    entry = _held.get(real)
    if entry is not None:
        entry[1] += 1
        try:
            yield
        finally:
            entry[1] -= 1
        return
    fd = os.open(os.path.join(real, LOCK_FILE), os.O_RDWR | os.O_CREAT, 0o644)
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except BlockingIOError:
        os.close(fd)
        raise FolderBusy(
            f"{folder} is in use by another running process (its {LOCK_FILE} is held); wait for it to finish"
        ) from None
    _held[real] = [fd, 1]
    try:
        yield
    finally:
        del _held[real]
        fcntl.flock(fd, fcntl.LOCK_UN)
        os.close(fd)


@contextmanager
def environ(changes: dict[str, str]) -> Iterator[None]:
    """These environment variables set while the block runs, then as they were."""
    old = {name: os.environ.get(name) for name in changes}
    os.environ.update(changes)
    try:
        yield
    finally:
        for name, value in old.items():
            if value is None:
                os.environ.pop(name, None)
            else:
                os.environ[name] = value
