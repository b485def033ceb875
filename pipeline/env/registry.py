"""The registry of team policies the blue side can fly, by name.

It holds only the mappings, so the config can check `SwarmConfig.enemy` against them without
importing the policies (which import the config); `pipeline.env.policies` fills
`ENEMY_POLICIES` when the package loads.

A name can also point at something to load: `<prefix>:<reference>`, e.g. `policy:<sha256>`, a
published learned policy named by the SHA-256 of its file, or `mix:heuristic+pursuit*2`, a
population whose member flies each arena's episode (`pipeline.env.population`). The scenario
knows the prefixes and the form of their references (`LOADABLE`); the layer that can load them
fills `ENEMY_LOADERS` (`pipeline.zoo` for policies, with torch), so the scenario never imports
torch and a run key sees the hash, not a path.
"""

from __future__ import annotations

import re
from typing import Any, Callable

ENEMY_POLICIES: dict[str, Callable[..., Any]] = {}

POLICY_REF = re.compile(r"[0-9a-f]{64}")
MEMBER = re.compile(r"(?P<name>[a-z][a-z0-9_]*|policy:[0-9a-f]{64})(?:\*(?P<weight>[1-9][0-9]{0,5}))?")


def mix_members(ref: str) -> list[tuple[str, int]] | None:
    """(name, weight) of each member of a `mix:` reference, or None when it is malformed or a
    member is neither registered nor a policy reference."""
    members = []
    for part in ref.split("+"):
        m = MEMBER.fullmatch(part)
        if m is None or not (m["name"] in ENEMY_POLICIES or m["name"].startswith("policy:")):
            return None
        members.append((m["name"], int(m["weight"] or 1)))
    return members


LOADABLE: dict[str, Callable[[str], bool]] = {
    "policy": lambda ref: POLICY_REF.fullmatch(ref) is not None,
    "mix": lambda ref: mix_members(ref) is not None,
}
"""prefix -> whether a reference is well formed."""

ENEMY_LOADERS: dict[str, Callable[[str, Any], Callable[..., Any]]] = {}
"""prefix -> loader(reference, cfg) returning a fresh team policy `fn(cfg, state, side)` (it may
keep per-arena state, so every simulator gets its own)."""


def loadable(name: str) -> tuple[str, str] | None:
    """(prefix, reference) of a well-formed loadable name, else None."""
    prefix, sep, ref = name.partition(":")
    check = LOADABLE.get(prefix)
    return (prefix, ref) if sep and check is not None and check(ref) else None


def is_enemy(name: str) -> bool:
    """A registered team policy's name, or a well-formed loadable one."""
    return name in ENEMY_POLICIES or loadable(name) is not None
