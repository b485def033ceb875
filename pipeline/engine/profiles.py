"""Profiles: smoke, quick, paper. They change budgets, never the graph's shape.

A profile is a budget dict. A stage builds each run's config from a base config that names
every key its run function reads, then calls `profile.apply(base)`:

    1. every key of `base` that is a budget key takes the profile's value
       (`profile.apply(base, steps="env_steps")` maps a config key onto a budget key of
       another name; a dotted config key, `**{"learner.learning_starts": "learning_starts"}`,
       reaches into a nested dict);
    2. every `--set KEY=VALUE` override whose KEY is in the config takes VALUE
       (KEY may be dotted, `learner.lr_actor`, to reach into a nested dict).

Keys are replaced, never added (`pipeline.core.fields.apply_overrides` on a plain dict); a
config instance as `base` stands for its `to_dict()` less its seed. `profile.seeds` is the list of seeds a grid spans.
An unknown profile, budget key or override key is a ValueError that names it; the graph
checks override keys against every run's config before anything is written.

One profile per results folder: `<results>/profile.json` ({"profile": NAME}) names the profile
that owns the folder's cache, tables and figures (`folder_profile`). `reproduce` refuses a
folder another profile owns and records itself in one that names none (`claim_folder`), so a
smoke run never lands among the paper's published files; `default_results(profile)` is each
profile's own folder: `results/` the paper's, `results-<name>/` (ignored by git) the others'.
"""

from __future__ import annotations

import copy
import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Mapping

from pipeline.core.errors import UserError
from pipeline.core.fields import Config, apply_overrides, has_path, parse_set
from pipeline.core.io import atomic_write

# budget key -> what it means (every profile sets every key)
BUDGET_KEYS: dict[str, str] = {
    "seeds": "training seeds per configuration: seeds 0 .. seeds-1",
    "env_steps": "environment steps (arena-steps) of one learner training run",
    "skill_env_steps": "environment steps of one skill-pretraining run",
    "eval_every": "environment steps between two evaluations of the greedy policy",
    "eval_episodes": "episodes per evaluation, on the fixed evaluation seeds",
    "sweep_env_steps": "environment steps of one ablation or interval-sweep run",
    "learning_starts": "environment steps collected before a learner's first update",
    "crossplay_episodes": "episodes of each policy-opponent pair of the cross-play stage",
    "max_steps": "steps of one episode at most (the scenario's max_steps) but in cross-play",
    "crossplay_max_steps": "steps of one cross-play episode at most (the scenario's max_steps)",
}

# [ours] The paper's x-axes end near 1M environment steps; quick keeps every figure's shape
# in minutes, smoke only proves the graph runs end to end. Episodes end at the scenario's 200
# steps (SwarmConfig.max_steps) but in smoke, whose barely trained swarms rarely end a fight:
# there its evaluations, recordings and skill probes would fly 200 steps each, most of its
# time. Its learner episodes end at 50 (the teams meet near step 40), its cross-play ones at
# 10, two macro decisions at the paper's interval of 5 (its 84 runs of 14x14 pairs would
# otherwise cost more than the rest of its graph), and its runs are evaluated at their start
# and end only (a curve of two points still goes through every figure).
PROFILES: dict[str, dict[str, int]] = {
    "smoke": {
        "seeds": 2,
        "env_steps": 1_000,
        "sweep_env_steps": 1_000,
        "skill_env_steps": 1_000,
        "eval_every": 1_000,
        "eval_episodes": 4,
        "learning_starts": 500,
        "crossplay_episodes": 2,
        "max_steps": 50,
        "crossplay_max_steps": 10,
    },
    "quick": {
        "seeds": 5,
        "env_steps": 50_000,
        "sweep_env_steps": 25_000,
        "skill_env_steps": 20_000,
        "eval_every": 5_000,
        "eval_episodes": 20,
        "learning_starts": 2_000,
        "crossplay_episodes": 50,
        "max_steps": 200,
        "crossplay_max_steps": 200,
    },
    "paper": {
        "seeds": 5,
        "env_steps": 1_000_000,
        "sweep_env_steps": 1_000_000,
        "skill_env_steps": 300_000,
        "eval_every": 25_000,
        "eval_episodes": 100,
        "learning_starts": 5_000,
        "crossplay_episodes": 200,
        "max_steps": 200,
        "crossplay_max_steps": 200,
    },
}


def _check_budget(name: str, budget: Mapping[str, Any]) -> None:
    unknown = sorted(set(budget) - set(BUDGET_KEYS))
    if unknown:
        raise ValueError(
            f"profile {name!r}: unknown budget key(s) {', '.join(unknown)} (known: {', '.join(BUDGET_KEYS)})"
        )
    missing = sorted(set(BUDGET_KEYS) - set(budget))
    if missing:
        raise ValueError(f"profile {name!r}: missing budget key(s) {', '.join(missing)}")
    for key, value in budget.items():
        if isinstance(value, bool) or not isinstance(value, int) or value < 1:
            raise ValueError(f"profile {name!r}: budget {key} must be a positive integer, got {value!r}")


def parse_overrides(items: list[str] | None) -> dict[str, Any]:
    """`["learner.lr_actor=1e-3", "tag=x"]` -> {"learner.lr_actor": 0.001, "tag": "x"}: the one
    `--set` parser (`pipeline.core.fields.parse_set`); values without a type to go by (none,
    true/false, JSON, else the string), since they apply to config dicts of every kind."""
    return parse_set(items)


@dataclass(frozen=True)
class Profile:
    """A named budget plus the command line's `--set` overrides."""

    name: str
    budget: Mapping[str, int]
    overrides: Mapping[str, Any] = field(default_factory=dict)

    @property
    def seeds(self) -> list[int]:
        return list(range(self.budget["seeds"]))

    def __getitem__(self, key: str) -> int:
        if key not in self.budget:
            raise ValueError(f"unknown budget key {key!r} (known: {', '.join(BUDGET_KEYS)})")
        return self.budget[key]

    @property
    def config_overrides(self) -> dict[str, Any]:
        """The overrides that are not budget keys (those went into `budget`)."""
        return {k: v for k, v in self.overrides.items() if k not in BUDGET_KEYS}

    def apply(self, base: Mapping[str, Any] | Config, **aliases: str) -> dict[str, Any]:
        """`base` with its budget keys and the overrides it names replaced (module docstring),
        by `apply_overrides` on a copy. A config instance stands for its `to_dict()` less
        its `seed`: a run's seed is its spec's, never its config's."""
        if isinstance(base, Config):
            base = {k: v for k, v in base.to_dict().items() if k != "seed"}
        for config_key, budget_key in aliases.items():
            if budget_key not in self.budget:
                raise ValueError(
                    f"apply({config_key}={budget_key!r}): unknown budget key {budget_key!r} "
                    f"(known: {', '.join(BUDGET_KEYS)})"
                )
            if not has_path(base, config_key):
                raise ValueError(f"apply({config_key}={budget_key!r}): the base config has no key {config_key!r}")
        changes = {}
        for key in base:
            name = aliases.get(key, key)
            if name in self.budget and name != "seeds":
                changes[key] = self.budget[name]
        changes.update({key: self.budget[name] for key, name in aliases.items() if "." in key})
        # the overrides come last, so they win over the budget; copied, as configs must not share them
        return apply_overrides(dict(base), {**changes, **copy.deepcopy(self.config_overrides)})


def get_profile(
    name: str, overrides: Mapping[str, Any] | None = None, profiles: Mapping[str, Mapping[str, int]] = PROFILES
) -> Profile:
    """The profile `name` with the overrides applied; budget keys among them replace the budget."""
    if name not in profiles:
        raise ValueError(f"unknown profile {name!r} (known: {', '.join(profiles)})")
    budget = dict(profiles[name])
    _check_budget(name, budget)
    overrides = dict(overrides or {})
    for key in overrides:
        if key in BUDGET_KEYS:
            budget[key] = overrides[key]
    _check_budget(name, budget)
    return Profile(name=name, budget=budget, overrides=overrides)


# ---- one profile per results folder ------------------------------------------------------

PROFILE_FILE = "profile.json"
PAPER = "paper"  # the profile whose folder is the repository's results/


def default_results(profile: str) -> Path:
    """The folder `reproduce --profile profile` works in without --results (module docstring)."""
    return Path("results") if profile == PAPER else Path(f"results-{profile}")


def folder_profile(results: str | Path) -> str | None:
    """The profile that owns `results` (its profile.json), None where the folder records none
    (a new folder, or one written before folders recorded their profile); a record that is
    unreadable or not `{"profile": NAME}` is a UserError naming the file."""
    path = Path(results) / PROFILE_FILE
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        return None
    except OSError as err:
        raise UserError(f"{path}: cannot read the folder's profile record: {err}") from None
    try:
        name = json.loads(text)["profile"]
    except (ValueError, KeyError, TypeError):
        name = None
    if not isinstance(name, str) or not name:
        raise UserError(f'{path}: not a profile record (expected {{"profile": NAME}}); fix or remove it')
    return name


def check_folder(results: str | Path, profile: str) -> None:
    """Refuse (UserError) a results folder that another profile owns; writes nothing."""
    owner = folder_profile(results)
    if owner is not None and owner != profile:
        raise UserError(
            f"--results {results} belongs to profile {owner!r} ({Path(results) / PROFILE_FILE}); "
            f"give profile {profile!r} a folder of its own (default {default_results(profile)}/)"
        )


def claim_folder(results: str | Path, profile: str) -> None:
    """Record `profile` as the owner of `results` where the folder records none yet (after
    `check_folder`, before the first run writes into it)."""
    check_folder(results, profile)
    path = Path(results) / PROFILE_FILE
    if not path.exists():
        text = json.dumps({"profile": profile}) + "\n"
        atomic_write(path, lambda f: f.write(text.encode()))
