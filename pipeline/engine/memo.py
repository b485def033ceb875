"""A content-addressed memo for the pieces of a run that are pure functions of what names them.

Cross-play is the case: a run plays one red team against every opponent of its scale, and its
config lists them all, so publishing one more policy changes the key of every run of the scale
(a new opponent) while each (red team, opponent) pair still plays the same fixed episodes to the
same rates. The memo keeps each pair's result under the hash of everything it is a function of
(its `parts`: the red team and the opponent by content, the scenario, the episodes, the stream
and the stage's `code_version`), so a re-keyed run plays only its new pairs, and a killed run
resumes pair by pair. It lives beside the runs in the cache (`<cache>/.memo/`, left out of
`push`); a run computes the same outputs with it empty, as on a Ray worker in a scratch folder.

An entry that does not read back whole (not JSON, its parts or checksum not its own) counts as
absent and is recomputed and rewritten; nothing else is ever deleted.
"""

from __future__ import annotations

import hashlib
import json
import math
from pathlib import Path

from pipeline.core.io import atomic_write
from pipeline.engine.spec import canonical_json as _canonical

MEMO_DIR = ".memo"
FORMAT = "uav-swarm-memo/1"


def _sha(text: str) -> str:
    return hashlib.sha256(text.encode()).hexdigest()


class Memo:
    """get(parts) -> value or None, put(parts, value); `root` None: a memo that keeps nothing.
    A value is a dict of finite floats (what JSON round-trips exactly)."""

    def __init__(self, root: Path | None, kind: str):
        self.root = None if root is None else Path(root) / kind
        self.kind = kind
        self.hits = self.misses = 0

    def _path(self, parts: dict) -> tuple[Path, str]:
        key = _sha(_canonical({"kind": self.kind, "parts": parts}))
        assert self.root is not None
        return self.root / key[:2] / f"{key}.json", key

    def get(self, parts: dict) -> dict[str, float] | None:
        value = self._read(parts) if self.root is not None else None
        if value is None:
            self.misses += 1
        else:
            self.hits += 1
        return value

    def _read(self, parts: dict) -> dict[str, float] | None:
        path, key = self._path(parts)
        try:
            entry = json.loads(path.read_text())
            value = entry["value"]
            whole = (
                entry["format"] == FORMAT
                and entry["key"] == key
                and entry["parts"] == json.loads(_canonical(parts))
                and entry["sha256"] == _sha(_canonical(value))
                and all(isinstance(v, float) and math.isfinite(v) for v in value.values())
            )
        except (OSError, ValueError, KeyError, TypeError, AttributeError):
            return None
        return dict(value) if whole else None

    def put(self, parts: dict, value: dict[str, float]) -> None:
        if self.root is None:
            return
        value = {str(k): float(v) for k, v in value.items()}
        path, key = self._path(parts)
        entry = {"format": FORMAT, "key": key, "parts": parts, "value": value, "sha256": _sha(_canonical(value))}
        text = json.dumps(entry, sort_keys=True, indent=1, allow_nan=False) + "\n"
        # not fsynced: an entry a crash loses is played again (a cross-play run writes a hundred)
        atomic_write(path, lambda f: f.write(text.encode()), durable=False)
