"""Checkpoint files that are written atomically and verified before they are loaded.

A checkpoint file is a `torch.save` of {"format", "length", "sha256", "payload"}, where
payload is the uint8 tensor of another `torch.save` (the actual contents). Both levels load
with `torch.load(weights_only=True)`; a truncated or altered file fails the length or the
SHA-256 check and raises `CheckpointError` naming the file, and is never loaded.

Replay rows go to separate chunk files (`.npz` of plain arrays, read with
`allow_pickle=False`), each written once, when its rows are new, and named with its SHA-256
and size in the checkpoint that refers to it; so a checkpoint writes only what changed.

`dump_dataclass`/`restore_dataclass` turn a simulator's state dataclasses into such contents
and back.

Writes go to a temporary file in the same folder, are fsync'ed, and are renamed onto the
target with `os.replace`, so a reader sees the old file or the new one, never a part.
"""

from __future__ import annotations

import dataclasses
import hashlib
import io
import os
from pathlib import Path
from typing import Any

import numpy as np
import torch

from pipeline.core.errors import UserError
from pipeline.core.io import atomic_write, sha256_file

FORMAT = "h-maddpg-checkpoint/1"


class CheckpointError(UserError, RuntimeError):
    """A checkpoint or one of its chunk files is missing, truncated or corrupt (an artifact on
    disk, so a user error: one `error:` line, not a traceback)."""


def save(obj: Any, path: str | os.PathLike) -> None:
    """Atomically write `obj` (tensors, numbers, strings, lists, dicts) with its checksum."""
    buf = io.BytesIO()
    torch.save(obj, buf)
    payload = buf.getbuffer()
    frame = {
        "format": FORMAT,
        "length": len(payload),
        "sha256": hashlib.sha256(payload).hexdigest(),
        "payload": torch.frombuffer(payload, dtype=torch.uint8),
    }
    atomic_write(Path(path), lambda f: torch.save(frame, f))


def load(path: str | os.PathLike) -> Any:
    """Read a file written by `save`, verifying its length and checksum first."""
    path = Path(path)
    try:
        frame = torch.load(path, weights_only=True)
    except Exception as exc:  # truncated zip, bad pickle, unreadable file
        raise CheckpointError(f"checkpoint {path} is corrupt or truncated: cannot be read ({exc})") from exc
    if (
        not isinstance(frame, dict)
        or frame.get("format") != FORMAT
        or not {"length", "sha256", "payload"} <= frame.keys()
        or not isinstance(frame["payload"], torch.Tensor)
    ):
        raise CheckpointError(f"checkpoint {path} is not a {FORMAT} file")
    payload = frame["payload"].numpy().tobytes()
    if len(payload) != frame["length"]:
        raise CheckpointError(
            f"checkpoint {path} is corrupt: payload has {len(payload)} bytes, header says {frame['length']}"
        )
    if hashlib.sha256(payload).hexdigest() != frame["sha256"]:
        raise CheckpointError(f"checkpoint {path} is corrupt: SHA-256 of the payload does not match")
    try:
        return torch.load(io.BytesIO(payload), weights_only=True)
    except Exception as exc:
        raise CheckpointError(f"checkpoint {path} has a valid checksum but cannot be loaded ({exc})") from exc


def save_arrays(arrays: dict[str, np.ndarray], path: str | os.PathLike) -> dict:
    """Atomically write arrays to an `.npz`; returns {"file", "bytes", "sha256"} to keep."""
    path = Path(path)
    # numpy's stub lets **kwds reach the `allow_pickle: bool` parameter, so mypy rejects any
    # dict of arrays spread into savez
    atomic_write(path, lambda f: np.savez(f, **arrays))  # type: ignore[arg-type]
    return {"file": path.name, "bytes": path.stat().st_size, "sha256": sha256_file(path)}


def load_arrays(folder: str | os.PathLike, entry: dict) -> dict[str, np.ndarray]:
    """Read a chunk recorded by `save_arrays`, verifying size and checksum first."""
    path = Path(folder) / entry["file"]
    if not path.is_file():
        raise CheckpointError(f"checkpoint chunk {path} is missing")
    if path.stat().st_size != entry["bytes"] or sha256_file(path) != entry["sha256"]:
        raise CheckpointError(f"checkpoint chunk {path} is corrupt: size or SHA-256 does not match")
    with np.load(path, allow_pickle=False) as z:
        return {k: z[k] for k in z.files}


def to_tensors(arrays: dict[str, np.ndarray]) -> dict[str, torch.Tensor]:
    """numpy arrays -> tensors (weights_only loading admits tensors, not numpy objects)."""
    return {k: torch.from_numpy(np.ascontiguousarray(v)) for k, v in arrays.items()}


def to_arrays(tensors: dict[str, torch.Tensor]) -> dict[str, np.ndarray]:
    return {k: v.numpy() for k, v in tensors.items()}


def dump_dataclass(obj: Any) -> Any:
    """A (nested) dataclass of numpy arrays, plain scalars and None -> nested dict of
    tensors/scalars."""
    if dataclasses.is_dataclass(obj):
        return {f.name: dump_dataclass(getattr(obj, f.name)) for f in dataclasses.fields(obj)}
    if obj is None or isinstance(obj, (bool, int, float, str, np.generic)):
        return obj.item() if isinstance(obj, np.generic) else obj
    if isinstance(obj, np.ndarray):
        return torch.from_numpy(np.array(obj))
    raise TypeError(f"cannot checkpoint a {type(obj).__name__} field")


def restore_dataclass(template: Any, d: Any) -> Any:
    """Inverse of `dump_dataclass`, using `template`'s (nested) dataclass types. A field with
    default None that `d` lacks (a checkpoint written before the field existed) is None."""
    if dataclasses.is_dataclass(template) and not isinstance(template, type):
        fields = [f for f in dataclasses.fields(template) if f.name in d or f.default is not None]
        return type(template)(**{f.name: restore_dataclass(getattr(template, f.name), d[f.name]) for f in fields})
    if d is None:
        return None
    if isinstance(template, np.ndarray):
        return d.numpy()
    return type(template)(d)
