"""Published policies: a finished learner run's final greedy policy in a small file that
`torch.load(weights_only=True)` reads, and the API that flies it.

    from pipeline.zoo import load_policy
    p = load_policy("results/policies/train_high/hmaddpg_3v3_s0")   # folder, file or "policy:<sha256>"
    p.config                      # the run's TrainConfig (scale, obstacles: p.config.env)
    p.evaluate(dataclasses.replace(p.config.env, enemy="pursuit"), episodes=500, seed=77000)
    team = p.team_policy()        # fn(cfg, state, side): flies red, or blue mirrored

A policy file (`policy.pt`) is a plain `torch.save` of

    format          POLICY_FORMAT
    algo            the learner ("iddpg", "maddpg", "hmaddpg", "ippo", "mappo", "hmappo")
    config          the run's TrainConfig as a dict, hierarchy.skills left empty
    actor           the actor's state dict (the only weights a greedy policy needs; a GRU
                    network's where the config says `ppo.recurrent`, and the loader builds one)
    skills_sha256   h-MADDPG: the SHA-256 of the skills file it flies (stored once per seed
                    under <store>/skills/<sha256>.pt, the pretraining's own file); else None
    source          where it came from: stage, run, run key, env steps, the run's final
                    evaluation, the CPU it was trained on

and is named by the SHA-256 of its bytes (`policy:<sha256>` as an enemy name). Stores are
searched in this order: the folders of $PIPELINE_POLICIES (os.pathsep-separated), then the
repository's results/policies.

Greedy play is the run's own: `collectors.collector_for(algo).greedy` on the same views, the
same low level and macro clock, so `p.evaluate(p.config.env, p.config.eval_episodes,
eval_seed(p.config.env))` is the run's final evaluation. A recurrent policy's hidden states
are held per arena by the function that flies it (`pipeline.agents.memory`): every
`greedy()`, `red_team()`, `team_policy()` and `recorder_policy()` call makes a fresh one for
the batch of episodes it flies, and a team's memory is part of its `state_dict` (a league
that flies a published member checkpoints it).
"""

from __future__ import annotations

import dataclasses
import io
import os
import platform
import re
import tempfile
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path
from typing import Any, Callable

import torch

from pipeline.agents import Learner, make_learner
from pipeline.core import checkpoint as ckpt
from pipeline.core.errors import UserError
from pipeline.core.io import atomic_write, sha256_file
from pipeline.core.stores import POLICY_FILE, SKILLS_DIR, STORE_ENV
from pipeline.env import SwarmConfig, obs_dim
from pipeline.env.mirror import either_side
from pipeline.env.registry import POLICY_REF
from pipeline.env.rng import eval_seed
from pipeline.training.collectors import MacroCollector, collector_for, low_level_of
from pipeline.training.config import TrainConfig
from pipeline.training.evaluate import evaluate, evaluate_macro

POLICY_FORMAT = "uav-swarm-policy/1"
REPO_STORE = Path(__file__).resolve().parents[2] / "results" / "policies"


class PolicyError(UserError):
    """A policy file or reference is missing, corrupt, or not a published policy."""


# ---- the stores ------------------------------------------------------------------------


def stores() -> list[Path]:
    """The folders searched for policies and skills, first match wins (module docstring)."""
    extra = [Path(p) for p in os.environ.get(STORE_ENV, "").split(os.pathsep) if p]
    return [*extra, REPO_STORE]


@lru_cache(maxsize=256)
def _sha256_of(path: str, size: int, mtime_ns: int) -> str:
    return sha256_file(path)


def file_sha256(path: Path) -> str:
    """SHA-256 of a file, cached by (path, size, mtime)."""
    st = path.stat()
    return _sha256_of(str(path), st.st_size, st.st_mtime_ns)


def published(store: Path | None = None) -> list[Path]:
    """Every policy file under the stores (or one store): store by store in their order (the
    first store holding a file wins, wherever the folders lie), sorted by path within each."""
    roots = [store] if store is not None else stores()
    return [p for root in roots if root.is_dir() for p in sorted(root.rglob(POLICY_FILE))]


_GIVEN: dict[str, Path] = {}
"""SHA-256 -> policy file of every policy this process was given by path, so that a policy named
by its path can fly as the enemy `policy:<sha256>` without being in a store."""


_FOUND: dict[str, Path] = {}
"""SHA-256 -> the store file a search found it in: walking every store per lookup took most of
a short cross-play pair. A hit still holds those bytes and lies in a current store, or the
stores are searched again."""


def _scan_stores() -> dict[str, Path]:
    """SHA-256 -> policy file of every store file, the first store holding a hash winning."""
    found: dict[str, Path] = {}
    for path in published():
        if path.is_file():
            found.setdefault(file_sha256(path), path)
    _FOUND.update(found)
    return found


def _given() -> dict[str, Path]:
    return {sha: path for sha, path in _GIVEN.items() if path.is_file() and file_sha256(path) == sha}


def find_policy(sha256: str) -> Path:
    """The policy file whose bytes hash to `sha256`: one given by path in this process, or
    one from the stores."""
    if sha256 in (given := _given()):
        return given[sha256]
    hit = _FOUND.get(sha256)
    if (
        hit is not None
        and hit.is_file()
        and any(hit.is_relative_to(r) for r in stores())
        and file_sha256(hit) == sha256
    ):
        return hit
    if sha256 in (found := _scan_stores()):
        return found[sha256]
    raise PolicyError(
        f"policy:{sha256}: no published policy has this SHA-256 (searched {', '.join(map(str, stores()))})"
    )


def find_prefix(prefix: str) -> Path:
    """The one policy file (given by path in this process, or from the stores) whose SHA-256
    starts with `prefix`."""
    files = {**_scan_stores(), **_given()}
    hits = sorted(sha for sha in files if sha.startswith(prefix))
    if len(hits) == 1:
        return files[hits[0]]
    if not hits:
        raise PolicyError(
            f"policy:{prefix}: no published policy's SHA-256 starts with {prefix} "
            f"(searched {', '.join(map(str, stores()))})"
        )
    raise PolicyError(
        f"policy:{prefix}: {len(hits)} policies' SHA-256 start with it ({', '.join(h[:16] for h in hits[:5])}"
        f"{', ...' if len(hits) > 5 else ''}); give more of its digits"
    )


def find_skills(sha256: str, near: Path | None = None) -> Path:
    """The skills file `skills/<sha256>.pt` beside the policy file's folder `near` (an export
    run's layout) or in a store, whose bytes hash to `sha256`."""
    for root in ([near] if near is not None else []) + stores():
        path = root / SKILLS_DIR / f"{sha256}.pt"
        if path.is_file():
            if file_sha256(path) != sha256:
                raise PolicyError(f"skills file {path} does not hash to its name (altered or truncated)")
            return path
    raise PolicyError(f"no skills file {sha256}.pt under {', '.join(str(r / SKILLS_DIR) for r in stores())}")


@dataclass(frozen=True)
class Entry:
    """What a store's index says of one policy file, without loading its networks."""

    path: Path
    sha256: str
    name: str  # the run's name: <algorithm>_<scale>[_obstacles][_<variant>]_s<seed>
    label: str  # the name without scale, obstacles and seed: what the seeds of a row share
    algo: str
    scale: int
    obstacles: bool
    seed: int
    skills_sha256: str | None
    source: dict[str, Any]


def policy_name(algo: str, scale: int, obstacles: bool, seed: int, run: str | None = None) -> str:
    """The run's name where the source names it, else <algorithm>_<scale>[_obstacles]_s<seed>."""
    return run or "_".join([algo, f"{scale}v{scale}", *(["obstacles"] if obstacles else []), f"s{seed}"])


def policy_label(name: str, scale: int) -> str:
    """hmaddpg_3v3_s0 -> hmaddpg; hmaddpg_3v3_obstacles_loo_flank_s2 -> hmaddpg_loo_flank."""
    return re.sub(r"_s\d+$", "", name.replace(f"_{scale}v{scale}", "").replace("_obstacles", ""))


@lru_cache(maxsize=1024)
def _entry(path: str, sha256: str) -> Entry:
    d = _read(Path(path))
    env, seed = d["config"]["env"], int(d["config"]["seed"])
    scale, obstacles = int(env["n_per_team"]), bool(env["obstacles"])
    name = policy_name(d["algo"], scale, obstacles, seed, d["source"].get("run"))
    return Entry(
        Path(path),
        sha256,
        name,
        policy_label(name, scale),
        d["algo"],
        scale,
        obstacles,
        seed,
        d["skills_sha256"],
        dict(d["source"]),
    )


def catalog_of(store: Path) -> list[Entry]:
    """Every policy file of one store, in path order."""
    return [_entry(str(path), file_sha256(path)) for path in published(store)]


def catalog(profile: str | None = None) -> list[Entry]:
    """The published policies of the stores (of one profile: `source.profile`), one per
    name, in path order; the first store holding a name wins."""
    seen: dict[str, Entry] = {}
    for path in (p for root in stores() for p in published(root)):
        entry = _entry(str(path), file_sha256(path))
        if profile is not None and entry.source.get("profile") != profile:
            continue
        seen.setdefault(entry.name, entry)
    return list(seen.values())


# ---- export ------------------------------------------------------------------------------


def cpu_model() -> str:
    """The CPU's model name (float results are bit-exact only on the same kind of CPU)."""
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


def run_source(run_dir: Path) -> dict[str, Any]:
    """The source of a run exported by hand: its folder's name as the run's name."""
    return {"run": Path(run_dir).resolve().name}


def export_policy(run_dir: Path, out_dir: Path, source: dict[str, Any] | None = None) -> dict[str, Any]:
    """Write a finished learner run's policy file (and, for h-MADDPG, a copy of its skills
    file under out_dir/skills/) into `out_dir`; returns {"policy": sha256, "skills": sha256|None}."""
    try:
        final = ckpt.load(run_dir / RUN_FILE)
        cfg = TrainConfig.from_dict(final["config"])
    except UserError:
        raise
    except (KeyError, TypeError, ValueError) as exc:  # another kind of checkpoint (a pretraining's)
        raise PolicyError(f"{run_dir}: {RUN_FILE} is not a finished learner run's ({exc})") from None
    skills_sha = None
    config = cfg.to_dict()
    if cfg.hierarchy is not None and cfg.hierarchy.skills:
        skills = Path(cfg.hierarchy.skills)
        if not skills.is_file():  # a run trained on another machine: its copy beside it, or a store's
            if not final.get("skills_sha256"):
                raise PolicyError(f"{run_dir}: its skills file {skills} is missing and {RUN_FILE} names no SHA-256")
            skills = find_skills(final["skills_sha256"], near=Path(run_dir))
        skills_sha = sha256_file(skills)
        dst = out_dir / SKILLS_DIR / f"{skills_sha}.pt"
        atomic_write(dst, lambda f: f.write(skills.read_bytes()))
        config["hierarchy"] = {**config["hierarchy"], "skills": None}
    last = final["table"][-1]
    obj = {
        "format": POLICY_FORMAT,
        "algo": cfg.algo,
        "config": config,
        "actor": {k: v.detach().clone() for k, v in final["learner"]["actor"].items()},
        "skills_sha256": skills_sha,
        "source": {
            **(source or {}),
            "env_steps": int(final["env_steps"]),
            "final": {k: float(last[k]) for k in ("win_rate", "draw_rate", "loss_rate")},
            "cpu": cpu_model(),
        },
    }
    buf = io.BytesIO()
    torch.save(obj, buf)
    atomic_write(out_dir / POLICY_FILE, lambda f: f.write(buf.getvalue()))
    return {"policy": sha256_file(out_dir / POLICY_FILE), "skills": skills_sha}


# ---- loading and flying -------------------------------------------------------------------


@dataclass
class Policy:
    """A published policy, loaded: its config, the learner holding its actor, and its low level."""

    path: Path
    sha256: str
    config: TrainConfig
    source: dict[str, Any]
    learner: Learner
    low_level: Any  # h-MADDPG: the skills (under the obstacle guard where the run had it); else None

    @property
    def algo(self) -> str:
        return self.config.algo

    @property
    def name(self) -> str:
        """The run's name (`<algorithm>_<scale>[_obstacles]_s<seed>` for the paper's runs)."""
        env = self.config.env
        return "_".join(
            [
                self.algo,
                f"{env.n_per_team}v{env.n_per_team}",
                *(["obstacles"] if env.obstacles else []),
                f"s{self.config.seed}",
            ]
        )

    @property
    def hierarchical(self) -> bool:
        return collector_for(self.algo) is MacroCollector

    def check_scenario(self, cfg: SwarmConfig) -> None:
        """A scenario this policy can fly: the scale (and observation size) it was trained at."""
        if not isinstance(cfg, SwarmConfig):
            raise TypeError(f"cfg must be a SwarmConfig, got {type(cfg).__name__}")
        mine = self.config.env
        if cfg.n_per_team != mine.n_per_team:
            raise ValueError(
                f"policy {self.name} was trained at scale {mine.n_per_team} ({mine.n_per_team}v{mine.n_per_team}) "
                f"and cannot fly scale {cfg.n_per_team} ({cfg.n_per_team}v{cfg.n_per_team})"
            )
        if obs_dim(cfg) != obs_dim(mine):
            raise ValueError(
                f"policy {self.name} sees {mine.n_obstacles} obstacles and cannot fly a scenario "
                f"with {cfg.n_obstacles} (SwarmConfig.n_obstacles)"
            )

    def greedy(self) -> Callable:
        """The greedy choice for a view (actions; macros for h-MADDPG), as the run evaluated
        it, for one batch of episodes."""
        return collector_for(self.algo).greedy(self.learner)

    def evaluate(self, cfg: SwarmConfig, episodes: int, seed: int, on_step: Callable | None = None) -> dict[str, float]:
        """Red flies this policy against `cfg.enemy` on episode 0 of arenas 0..episodes-1 of a
        SwarmBatch seeded with `seed` (the evaluation's episodes): win_rate, draw_rate,
        loss_rate and the other statistics of `pipeline.training.evaluate`; `on_step(out)`
        sees every simulator step."""
        self.check_scenario(cfg)
        if isinstance(episodes, bool) or not isinstance(episodes, int) or episodes < 1:
            raise UserError(f"episodes must be a positive integer, got {episodes!r}")
        if not self.hierarchical:
            return evaluate(cfg, self.greedy(), episodes, seed, on_step)
        h = self.config.hierarchy
        assert h is not None  # a hierarchical config always has one
        return evaluate_macro(cfg, self.greedy(), self.low_level, episodes, seed, h.interval, h.fire_interrupt, on_step)

    def evaluate_as_run(self) -> dict[str, float]:
        """The run's own final evaluation, played again (its config's episodes and seed)."""
        return self.evaluate(self.config.env, self.config.eval_episodes, eval_seed(self.config.env))

    def red_team(self) -> Callable:
        """A fresh red-side team `fn(env, state) -> actions [E, n]` (h-MADDPG: its own macro clock)."""
        team = collector_for(self.algo).red_team(self.config, self.learner, self.low_level)

        def fly(env: SwarmConfig, state) -> Any:
            self.check_scenario(env)
            return team(env, state)

        fly.__name__ = self.name
        for memory in ("state_dict", "load_state_dict"):  # macros and clocks, hidden states
            if hasattr(team, memory):
                setattr(fly, memory, getattr(team, memory))
        return fly

    def team_policy(self) -> Callable:
        """A fresh stateful team policy `fn(cfg, state, side)`: red as trained, blue by the
        mirror (`pipeline.env.mirror`); h-MADDPG holds each arena's macros between decisions."""
        return either_side(self.red_team(), self.name)

    def recorder_policy(self) -> tuple[Callable, Callable | None]:
        """(policy(view, state), labels_fn) for `pipeline.record.play_episode` flying red."""
        if not self.hierarchical:
            team = self.red_team()
            return (lambda view, state: team(self.config.env, state)), None
        macro = MacroCollector.macro_team(self.config, self.learner, self.low_level)
        return macro.red_policy(), macro.labels


def _read(path: Path) -> dict:
    try:
        d = torch.load(path, weights_only=True)
    except Exception as exc:  # torch raises many kinds for a file that is not one of its own
        raise PolicyError(
            f"{path} is not a readable policy file (corrupt or truncated: {exc.__class__.__name__})"
        ) from None
    if not isinstance(d, dict) or d.get("format") != POLICY_FORMAT:
        raise PolicyError(f"{path} is not a published policy (format {POLICY_FORMAT!r} expected)")
    missing = sorted({"algo", "config", "actor", "skills_sha256", "source"} - d.keys())
    if missing:
        raise PolicyError(f"{path}: policy file lacks {', '.join(missing)}")
    return d


RUN_FILE = "final.pt"
PREFIX = re.compile(r"[0-9a-f]{8,64}")
FORMS = (
    "a finished run folder (with final.pt), a policy folder or its policy.pt, policy:<sha256>, "
    "or a unique prefix of at least 8 of its hex digits"
)
"""What `resolve` takes, as its errors list it."""


def resolve(ref: str | os.PathLike) -> Path:
    """The policy file `ref` names, in any of the `FORMS`: a path (a run folder or its final.pt
    is exported once a process, to a temporary folder), `policy:<sha256>`, a bare SHA-256, or
    a unique prefix of one. A file given by path is remembered by its hash (`find_policy`)."""
    text = str(ref)
    path = Path(text)
    if path.exists():
        found = _policy_file(path)
        _GIVEN[file_sha256(found)] = found
        return found
    sha = text.removeprefix("policy:")
    if POLICY_REF.fullmatch(sha):
        return find_policy(sha)
    if PREFIX.fullmatch(sha):
        return find_prefix(sha)
    if text.startswith("policy:"):
        raise PolicyError(
            f"{text}: a policy is named by the SHA-256 of its file, policy:<64 hex digits 0-9a-f> "
            f"or a unique prefix of at least 8 of them (results/tables/policies.csv lists them)"
        )
    raise PolicyError(f"{text}: no such file or folder; expected {FORMS}")


def _policy_file(path: Path) -> Path:
    """The policy file of an existing path: a policy file, its folder, or a finished run."""
    if path.is_dir():
        if (path / POLICY_FILE).is_file():
            return path / POLICY_FILE
        if (path / RUN_FILE).is_file():
            path = path / RUN_FILE
        elif (path / "config.json").is_file():
            raise PolicyError(f"{path}: its run has not finished (no {RUN_FILE} yet)")
        else:
            raise PolicyError(f"{path}: a folder without {POLICY_FILE} or {RUN_FILE}; expected {FORMS}")
    if path.name != RUN_FILE:
        return path
    st = path.stat()
    return _run_policy(str(path.resolve()), st.st_size, st.st_mtime_ns)


@lru_cache(maxsize=1)
def _exports() -> tempfile.TemporaryDirectory:
    """Where this process exports the runs it is given (removed when it exits)."""
    return tempfile.TemporaryDirectory(prefix="uav-swarm-policies-")


@lru_cache(maxsize=64)
def _run_policy(final: str, size: int, mtime_ns: int) -> Path:
    """A finished run's policy file, exported as `python -m pipeline export` does."""
    run_dir = Path(final).parent
    out = Path(_exports().name) / sha256_file(final)[:16]
    export_policy(run_dir, out, run_source(run_dir))
    return out / POLICY_FILE


@lru_cache(maxsize=64)
def _load(path: str, sha256: str) -> Policy:
    d = _read(Path(path))
    config = d["config"]
    low_level = None
    if d["skills_sha256"] is not None:
        config = {
            **config,
            "hierarchy": {**config["hierarchy"], "skills": str(find_skills(d["skills_sha256"], Path(path).parent))},
        }
    try:
        cfg = TrainConfig.from_dict(config)
    except (TypeError, ValueError) as exc:
        raise PolicyError(f"{path}: its config is not one this version reads ({exc})") from None
    kind = collector_for(cfg.algo)
    # on the CPU whatever device trained it: the simulator and the low level fly there
    learner = make_learner(cfg.algo, cfg.learner_config, cfg.env, cfg.seed, device="cpu", **kind.learner_options(cfg))
    try:
        learner.actor.load_state_dict(d["actor"])
    except (RuntimeError, TypeError) as exc:
        raise PolicyError(f"{path}: actor weights of the wrong shape ({exc})") from None
    learner.actor.requires_grad_(False)
    if cfg.hierarchy is not None:
        low_level = low_level_of(cfg.hierarchy.skills, cfg.hierarchy.obstacle_guard)
    return Policy(Path(path), sha256, cfg, dict(d["source"]), learner, low_level)


def load_policy(ref: str | os.PathLike) -> Policy:
    """The published policy at `ref` (module docstring). Loaded once per file content."""
    path = resolve(ref)
    return _load(str(path.resolve()), file_sha256(path))


def load_enemy(sha256: str, cfg: SwarmConfig | None) -> Callable:
    """The loader of `policy:<sha256>` enemy names (`pipeline.env.registry.ENEMY_LOADERS`):
    a fresh team policy over the published policy of that content."""
    policy = load_policy(find_policy(sha256))
    if cfg is not None:
        policy.check_scenario(cfg)
    return policy.team_policy()


def with_enemy(cfg: SwarmConfig, enemy: str | Policy) -> SwarmConfig:
    """`cfg` against `enemy`: a registered name, or a published policy (as `policy:<sha256>`)."""
    name = f"policy:{enemy.sha256}" if isinstance(enemy, Policy) else enemy
    return dataclasses.replace(cfg, enemy=name)
