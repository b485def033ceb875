"""The wall time of a profile, from the logs `reproduce` leaves in `<results>/logs/<profile>/`.

A profile may take several invocations of `reproduce` (a session ends, the machine restarts;
the cache resumes the work). Each invocation that has runs to do writes
`reproduce-<UTC start>.log`: the command and the host (`host()`), then one line per run started or finished and a
heartbeat every five minutes, each with the invocation's elapsed time (`progress.py`). The
wall time of an invocation is the largest elapsed time in its log; killed, it is known to
within one heartbeat. `python -m pipeline status` prints the sum.

The logs are small text and meant to be committed beside the results they produced.
"""

from __future__ import annotations

import contextlib
import functools
import platform
import re
import time
from dataclasses import dataclass
from importlib import metadata
from pathlib import Path
from typing import Iterator, TextIO

LOGS_DIR = "logs"
_ELAPSED = re.compile(r"elapsed (\d+):(\d\d):(\d\d)")
_DONE = re.compile(r"runs: (\d+) done")
_NAME = re.compile(r"reproduce-(\d{8}-\d{6})(?:-(\d+))?\.log")


@dataclass(frozen=True)
class Invocation:
    log: Path
    seconds: int  # the largest elapsed time the log records
    done_at_end: int  # runs of the profile done at its last line


def log_dir(results: str | Path, profile: str) -> Path:
    return Path(results) / LOGS_DIR / profile


def log_files(results: str | Path, profile: str) -> list[Path]:
    """The invocations' logs, oldest first. Not by name: the second invocation of a second is
    `...-2.log`, which sorts before the first's `....log`."""

    def start(path: Path) -> tuple[str, int]:
        m = _NAME.fullmatch(path.name)
        return (m.group(1), int(m.group(2) or 1)) if m else (path.name, 0)

    return sorted(log_dir(results, profile).glob("reproduce-*.log"), key=start)


@contextlib.contextmanager
def open_log(results: Path, profile: str, command: str, enabled: bool = True) -> Iterator[TextIO | None]:
    """This invocation's log file (None when not `enabled`: nothing to run, nothing logged)."""
    if not enabled:
        yield None
        return
    folder = log_dir(results, profile)
    folder.mkdir(parents=True, exist_ok=True)
    stamp = time.strftime("%Y%m%d-%H%M%S", time.gmtime())
    path = folder / f"reproduce-{stamp}.log"
    n = 1
    while path.exists():  # two invocations in one second (tests)
        n += 1
        path = folder / f"reproduce-{stamp}-{n}.log"
    with open(path, "a", encoding="utf-8") as f:
        f.write(f"# {command}\n# host: {host()}\n")
        f.flush()
        yield f


VECTOR_FLAGS = ("avx2", "avx512f", "avx512_bf16", "amx_tile", "asimd", "sve")


@functools.lru_cache(maxsize=1)
def host() -> str:
    """The CPU model, its vector extensions and the numeric libraries' versions: what decides
    the last bits of a run's numbers (the same config and seed give the same results on the
    same host kind; another kind takes other kernel paths, so its trajectories drift apart).
    Once a process: a run's spec.json records it too (`spec.RunSpec.to_json`)."""
    model, flags = platform.machine(), set()
    with contextlib.suppress(OSError):
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            key, _, value = line.partition(":")
            if key.strip() == "model name" and model == platform.machine():
                model = value.strip()
            elif key.strip() in ("flags", "Features"):
                flags |= set(value.split())
    vector = ",".join(f for f in VECTOR_FLAGS if f in flags) or "none listed"
    versions = []
    for package in ("numpy", "torch"):
        with contextlib.suppress(metadata.PackageNotFoundError):
            versions.append(f"{package} {metadata.version(package)}")
    return f"{model}; {vector}; python {platform.python_version()}; {', '.join(versions)}"


def invocations(results: str | Path, profile: str) -> list[Invocation]:
    """Every logged invocation of `profile`, oldest first."""
    found = []
    for path in log_files(results, profile):
        seconds, done = 0, 0
        for line in path.read_text(encoding="utf-8", errors="replace").splitlines():
            m = _ELAPSED.search(line)
            if m:
                h, mi, s = (int(x) for x in m.groups())
                seconds = max(seconds, 3600 * h + 60 * mi + s)
            d = _DONE.search(line)
            if d:
                done = int(d.group(1))
        found.append(Invocation(path, seconds, done))
    return found
