"""Claiming a run folder: `train` and `pretrain` write only into a folder that is theirs.

A run may start in a folder that does not exist yet or is empty (dot files aside), in a run
folder of the same configuration (its `config.json` says so: resume or extend), or in one the
pipeline's engine prepared for this very run (its `spec.json` names the run function, config
and seed). Anything else (a user's folder, a run of another config, a file) is refused with a
`UserError` before a byte is written. The claim holds the folder's OS lock (`folder_lock`)
for the whole run, so two processes never run one folder at once, and the kernel releases it
if the run is killed.
"""

from __future__ import annotations

import contextlib
import json
import os
from pathlib import Path
from typing import Callable, Iterator

from pipeline.core.errors import UserError
from pipeline.core.io import folder_lock

CONFIG_FILE = "config.json"
SPEC_FILE = "spec.json"  # written by pipeline.engine.cache.prepare


def _read_json(path: Path) -> dict:
    try:
        d = json.loads(path.read_text())
    except (OSError, ValueError) as err:
        raise UserError(f"{path}: unreadable ({err}); {path.parent} is not a run folder this command can use") from None
    if not isinstance(d, dict):
        raise UserError(f"{path}: not a config; {path.parent} is not a run folder this command can use")
    return d


def check_folder(out: Path, same_config: Callable[[dict], bool], run_fn: str) -> None:
    """Raise UserError unless `out` may hold the run whose config `same_config` recognises
    (a dict with the seed); `run_fn` is the engine's run function name for it."""
    if out.exists() and not out.is_dir():
        raise UserError(f"{out}: is a file, not a folder; give --out a new or empty folder")
    if not out.exists():
        parent = next((p for p in out.absolute().parents if p.exists()), None)
        if parent is None or not parent.is_dir() or not os.access(parent, os.W_OK | os.X_OK):
            raise UserError(f"{out}: cannot be created ({parent} is not a writable folder)")
        return
    if not os.access(out, os.W_OK | os.X_OK):
        raise UserError(f"{out}: is not writable")
    names = sorted(p.name for p in out.iterdir() if not p.name.startswith("."))
    if not names:
        return
    if (out / CONFIG_FILE).exists():
        if not same_config(_read_json(out / CONFIG_FILE)):
            raise UserError(
                f"{out}: holds a run of a different configuration ({CONFIG_FILE}); "
                f"use another --out, or the same options to resume it"
            )
        return
    if (out / SPEC_FILE).exists():
        spec = _read_json(out / SPEC_FILE)
        config, seed = spec.get("config"), spec.get("seed")
        if (
            str(spec.get("fn", "")).rsplit(":", 1)[-1] == run_fn
            and isinstance(config, dict)
            and same_config({**config, "seed": seed})
        ):
            return
        raise UserError(f"{out}: the pipeline prepared this folder for another run ({SPEC_FILE}); use another --out")
    shown = ", ".join(names[:3]) + (f" and {len(names) - 3} more" if len(names) > 3 else "")
    raise UserError(f"{out}: is not empty and is not a run folder (it holds {shown}); give --out a new or empty folder")


def prepare(out: Path, same_config: Callable[[dict], bool], run_fn: str) -> None:
    """Check `out` (`check_folder`) and create it (a UserError naming it where it cannot be)."""
    check_folder(out, same_config, run_fn)
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as err:
        raise UserError(f"{out}: cannot be created ({err.strerror or err})") from None


@contextlib.contextmanager
def claim(out: Path, same_config: Callable[[dict], bool], run_fn: str) -> Iterator[Path]:
    """`prepare` `out`, hold its lock, check again under the lock."""
    prepare(out, same_config, run_fn)
    with folder_lock(out):
        check_folder(out, same_config, run_fn)
        yield out


def remove_own(folder: Path, names: Callable[[Path], bool]) -> None:
    """Delete the files of `folder` that `names` says the run wrote, then the folder if that
    left it empty: never what a user put there."""
    if not folder.is_dir():
        return
    for path in folder.iterdir():
        if path.is_file() and names(path):
            path.unlink()
    with contextlib.suppress(OSError):
        folder.rmdir()
