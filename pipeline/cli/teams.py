"""The teams a command flies, as the user names them: a scripted team, a mix, or a policy in any
form `pipeline.zoo.policy.resolve` takes (a run folder, a policy folder or file, a hash or a
unique prefix of one). A policy given by path flies as the enemy `policy:<sha256>` without a
store: the zoo remembers the files it has hashed. Refusals are one `UserError` naming the flag,
what it was given and what it takes."""

from __future__ import annotations

import re
from collections.abc import Iterable
from pathlib import Path

from pipeline.core.errors import UserError
from pipeline.env import ENEMY_POLICIES
from pipeline.zoo.policy import FORMS, PREFIX, Policy, PolicyError, file_sha256, load_policy, resolve

WORD = re.compile(r"[a-z][a-z0-9_]*")
WEIGHT = re.compile(r"[1-9][0-9]{0,5}")


def policy_file(text: str, flag: str, teams: Iterable[str] = ()) -> Path:
    """The policy file `text` names; a plain word that is no file is a scripted team's name
    mistyped, and its error lists `teams`."""
    if WORD.fullmatch(text) and not PREFIX.fullmatch(text) and not Path(text).exists():
        teams = sorted(teams)
        scripted = f"a scripted team ({', '.join(teams)}) or " if teams else ""
        raise UserError(f"{flag} {text}: not {scripted}a policy ({FORMS})")
    try:
        return resolve(text)
    except PolicyError as err:
        raise UserError(f"{flag} {err}") from None


def learned(text: str, flag: str, teams: Iterable[str] = ()) -> Policy:
    """The policy `text` names, loaded."""
    return load_policy(policy_file(text, flag, teams))


def enemy(text: str, flag: str = "--enemy") -> str:
    """The blue team `text` names, as `SwarmConfig.enemy`: a scripted team's name, a mix of
    members (`mix:NAME+NAME*W`, each a name or a policy) or a policy as `policy:<sha256>`."""
    if text in ENEMY_POLICIES:
        return text
    if text.startswith("mix:"):
        return "mix:" + "+".join(_member(part, flag) for part in text.removeprefix("mix:").split("+"))
    return "policy:" + file_sha256(policy_file(text, flag, ENEMY_POLICIES))


def _member(part: str, flag: str) -> str:
    name, star, weight = part.partition("*")
    if star and not WEIGHT.fullmatch(weight):
        raise UserError(f"{flag} mix member {part}: its weight is a whole number from 1 to 999999")
    if name.startswith("mix:"):
        raise UserError(f"{flag} mix member {name}: a mix cannot hold a mix")
    return enemy(name, f"{flag} mix member") + star + weight


def file_label(team: str) -> str:
    """A team's name as a file name's part: `policy:<sha256>` by its first 8 digits."""
    short = re.sub(r"policy:([0-9a-f]{8})[0-9a-f]*", r"policy-\1", team)
    return re.sub(r"[^A-Za-z0-9_.+-]", "-", short.replace("*", "x"))


def opponents(values: dict, labels: dict) -> None:
    """`--opponents` of `train` and `pretrain` in any form `--enemy` takes, as the
    `SwarmConfig.enemy` name it stands for (changed in `values`, the flags' dotted keys)."""
    if labels.get("env.enemy", "").startswith("--opponents"):
        values["env.enemy"] = enemy(str(values["env.enemy"]), "--opponents")


def conditions_warnings(team: str, cfg, side: str = "blue") -> list[str]:
    """A `warning:` line for each policy in `team` (a `SwarmConfig.enemy` name) trained in other
    conditions than the scenario `cfg`: with obstacles where it has none, or without where it
    has them (another scale cannot fly at all: `Policy.check_scenario`)."""
    names = [m.partition("*")[0] for m in team.removeprefix("mix:").split("+")] if team.startswith("mix:") else [team]
    lines = []
    for name in names:
        if not name.startswith("policy:"):
            continue
        policy = load_policy(resolve(name))
        if policy.config.env.obstacles != cfg.obstacles:
            trained, here = ("without", "among them") if cfg.obstacles else ("with", "without them")
            lines.append(f"warning: {side} policy {policy.name} was trained {trained} obstacles; here it flies {here}")
    return lines
