"""The run functions the stages declare: each is `fn(config, seed, ctx)` over a real learner.

    pretrain_skills    the five low-level skills of one seed (pipeline.training.pretrain)
    train_learner      one learner run (pipeline.training.train); a hierarchical learner
                       flies the skills of its `skills` input
    train_exploiter    a learner run against the policies its input runs export (an
                       exploiter, stages.champion)
    evaluate_reference the expert or random macro policy over the pretrained skills of its
                       `skills` input, on the learners' evaluation episodes
    collect_results    the tidy tables (runs.parquet, references.parquet) of its inputs
    export_policy      a learner run's final greedy policy as a published policy file
                       (pipeline.zoo), its skills beside it
    crossplay          one red team (a published policy, a macro reference or a scripted team)
                       against every opponent of its config, on the cross-play episodes

Each writes only into `ctx.run_dir`; the engine marks the run done after it returns. Each
but collect_results also has a `digest(run_dir) -> str` (pipeline.engine.cache): what its
consumers read of it, without what differs on every rebuild (timing columns, the recordings,
skills.pt's wall time), so a consumer reruns only when an input it read was rebuilt with
different content. A config is the learner's own config as a dict (TrainConfig, PretrainConfig) without the seed,
which is the spec's; paths to upstream artifacts are filled in here from `ctx.inputs`, so
they are not part of any key (the input's key is). Every evaluated policy leaves an episode
recording `*.rrd` in its run directory; the stages publish them under results/recordings/.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from pipeline.core import checkpoint as ckpt
from pipeline import zoo
from pipeline.core.io import copy_atomic, timing_columns
from pipeline.engine.cache import SPEC, RunContext
from pipeline.engine.memo import Memo
from pipeline.env import SwarmConfig, get_enemy, rollout
from pipeline.env.rng import crossplay_seed
from pipeline.agents.hmaddpg import HierarchyConfig
from pipeline.hierarchy import REFERENCES, MacroTeam
from pipeline.hierarchy.skills import load_skills
from pipeline.record import play_episode, write_recording
from pipeline.report.io import write_parquet
from pipeline.report.table import collect
from pipeline.training.config import TrainConfig
from pipeline.training.collectors import low_level_of
from pipeline.training.evaluate import eval_seed, evaluate_macro, evaluate_references, reference_policy
from pipeline.training.pretrain import PretrainConfig, pretrain
from pipeline.training.train import train

SKILLS_FILE = "skills.pt"
EPISODE_FILE = "eval_episode.rrd"
WORKER_PRELOAD = ("torch._dynamo",)
"""Imported by the engine's fork server besides this module (pipeline.engine.executors):
torch.optim imports it at the first optimiser every training run builds, ~1.5 s a worker."""


# ---- digests -----------------------------------------------------------------------------


def _feed(h: "hashlib._Hash", obj: Any) -> None:
    """Hash `obj` (nested dicts, lists, tensors, arrays, plain scalars) canonically: dict keys
    sorted, every array with its dtype and shape."""

    if isinstance(obj, dict):
        h.update(b"{")
        for k in sorted(obj, key=str):
            _feed(h, str(k))
            _feed(h, obj[k])
        h.update(b"}")
    elif isinstance(obj, (list, tuple)):
        h.update(b"[")
        for v in obj:
            _feed(h, v)
        h.update(b"]")
    elif hasattr(obj, "detach") and hasattr(obj, "numpy"):  # a torch tensor
        _feed(h, obj.detach().cpu().contiguous().numpy())
    elif isinstance(obj, np.ndarray):
        a = np.ascontiguousarray(obj)
        if a.dtype == object:
            _feed(h, [str(v) for v in a.ravel()])
            return
        h.update(f"nd:{a.dtype.str}:{a.shape}:".encode())
        h.update(a.tobytes())
    elif obj is None or isinstance(obj, (bool, int, float, str, np.generic)):
        value = obj.item() if isinstance(obj, np.generic) else obj
        h.update(f"{type(value).__name__}:{value!r};".encode())
    else:
        raise TypeError(f"cannot digest a {type(obj).__name__}")


def _feed_table(h: "hashlib._Hash", path: Path) -> None:
    """A parquet table's columns (name, dtype, values in row order) without its timing
    columns (`pipeline.core.io.timing_columns`), which differ on every run of the same config."""

    table = pd.read_parquet(path)
    drop = set(timing_columns(table.columns))
    _feed(h, path.name)
    for column in table.columns:
        if column in drop:
            continue
        values = table[column].to_numpy()
        _feed(h, [str(column), str(table[column].dtype)])
        _feed(h, values if values.dtype != object else [str(v) for v in values])


def _digest_of(kind: str, parts) -> str:
    h = hashlib.sha256(f"{kind}\0".encode())
    for part in parts:
        part(h)
    return f"{kind}:{h.hexdigest()}"


def _skills_path(ctx: RunContext) -> str:
    if "skills" not in ctx.inputs:
        raise ValueError("this run needs an input named 'skills' (a pretrain_skills run)")
    path = ctx.inputs["skills"] / SKILLS_FILE
    if not path.exists():
        raise FileNotFoundError(f"{path}: the skills run is marked done but has no {SKILLS_FILE}")
    return str(path)


# ---- skills ------------------------------------------------------------------------------


def pretrain_skills(config: dict, seed: int, ctx: RunContext) -> None:
    """Pretrain the skills, then record the expert macro policy flying them (the low level's
    recording: its labels are the macros, its motion is the skills')."""

    cfg = PretrainConfig.from_dict({**config, "seed": seed})
    ctx.report_progress(0, total=cfg.steps)
    path, _ = pretrain(
        cfg, ctx.run_dir, progress=False, on_progress=lambda steps: ctx.report_progress(steps, total=cfg.steps)
    )
    _record_macro_policy("expert", cfg.env, str(path), cfg.interval, cfg.fire_interrupt, ctx.run_dir / EPISODE_FILE)


def _check_pretrain(config: dict) -> None:

    PretrainConfig.from_dict({**config, "seed": 0})


def _digest_skills(run_dir: Path) -> str:
    """The skills (weights and header, less its wall time: skills.pt's bytes differ on every
    pretraining) and skill_quality.parquet, which collect_results reads."""

    def skills(h) -> None:
        d = ckpt.load(run_dir / SKILLS_FILE)
        _feed(h, {"header": {k: v for k, v in d["header"].items() if k != "wall_time_s"}, "state": d["state"]})

    def quality(h) -> None:
        path = run_dir / "skill_quality.parquet"
        if path.exists():
            _feed_table(h, path)

    return _digest_of("pretrain_skills/1", [skills, quality])


pretrain_skills.check_config = _check_pretrain  # type: ignore[attr-defined]
pretrain_skills.digest = _digest_skills  # type: ignore[attr-defined]


# ---- learners ----------------------------------------------------------------------------


def _train_config(config: dict, seed: int, skills: str | None):

    d = json.loads(json.dumps(config))
    if d.get("hierarchy") is not None:
        d["hierarchy"]["skills"] = skills
    return TrainConfig.from_dict({**d, "seed": seed})


def train_learner(config: dict, seed: int, ctx: RunContext) -> None:
    """One learner run in the run directory; a killed run resumes from ctx.checkpoint_dir
    (the training loop's own ckpt/, which is the engine's)."""

    hierarchical = config.get("hierarchy") is not None
    cfg = _train_config(config, seed, _skills_path(ctx) if hierarchical else None)
    _train(cfg, ctx)


def _train(cfg: TrainConfig, ctx: RunContext) -> None:
    """Train in the run directory, then keep a copy of the skills flown beside the run
    (skills/<sha256>.pt, the export layout): the path final.pt records is the input's on the
    machine that trained, which another machine pulling the run does not have."""
    ctx.report_progress(0, total=cfg.steps)
    train(cfg, ctx.run_dir, progress=False, on_progress=lambda steps: ctx.report_progress(steps, total=cfg.steps))
    if cfg.hierarchy is not None and cfg.hierarchy.skills:
        skills = Path(cfg.hierarchy.skills)
        copy_atomic(skills, ctx.run_dir / zoo.SKILLS_DIR / f"{zoo.file_sha256(skills)}.pt")


def _check_train(config: dict) -> None:
    if "seed" in config:
        raise ValueError("a learner run's config must not name a seed (the run's seed is the spec's)")
    _train_config(config, 0, None)


def _digest_learner(run_dir: Path) -> str:
    """The evaluation table without its timing columns, and the final learner state (weights,
    optimisers, random streams) and env steps of final.pt (not its table, which has the same
    timings, nor the skills file's sha256, which differs with the skills' wall time)."""

    def table(h) -> None:
        _feed_table(h, run_dir / "eval.parquet")

    def final(h) -> None:
        d = ckpt.load(run_dir / "final.pt")
        _feed(h, {"env_steps": d["env_steps"], "learner": d["learner"]})

    return _digest_of("train_learner/1", [table, final])


train_learner.check_config = _check_train  # type: ignore[attr-defined]
train_learner.digest = _digest_learner  # type: ignore[attr-defined]


# ---- exploiters --------------------------------------------------------------------------

EXPLOIT_KEYS = {"train", "blue"}
INPUT_REF = "input:"


def _blue_team(blue: list[str], ctx: RunContext) -> str:
    """The exploiter's blue team as an enemy name: `mix:` of its members, each `policy:<sha256>`
    or `input:<name>`, the policy file of the export run `ctx.inputs[name]` (found by its
    hash in this process, as a policy given by path is)."""
    refs = []
    for ref in blue:
        if not ref.startswith(INPUT_REF):
            refs.append(ref)
            continue
        name = ref.removeprefix(INPUT_REF)
        if name not in ctx.inputs:
            raise ValueError(f"exploiter's blue member {ref}: no input named {name!r}")
        path = zoo.resolve(ctx.inputs[name] / zoo.POLICY_FILE)
        refs.append(f"policy:{zoo.file_sha256(path)}")
    return "mix:" + "+".join(refs)


def train_exploiter(config: dict, seed: int, ctx: RunContext) -> None:
    """A learner run against a blue team known when the run starts (an exploiter of a policy
    an input run exports): `config["train"]` with its enemy the mix of `config["blue"]`."""
    _check_exploit(config)
    learner = {**config["train"], "env": {**config["train"]["env"], "enemy": _blue_team(config["blue"], ctx)}}
    hierarchical = learner.get("hierarchy") is not None
    cfg = _train_config(learner, seed, _skills_path(ctx) if hierarchical else None)
    # the run's config as train writes it: the folder then holds this run (its spec.json names
    # the exploiter's config, whose enemy the inputs decide, which train cannot recognise)
    (ctx.run_dir / "config.json").write_text(json.dumps(cfg.to_dict(), indent=2) + "\n")
    _train(cfg, ctx)


def _check_exploit(config: dict) -> None:
    if set(config) != EXPLOIT_KEYS:
        raise ValueError(f"exploiter config: keys must be {sorted(EXPLOIT_KEYS)}, got {sorted(config)}")
    if not config["blue"] or not all(isinstance(r, str) for r in config["blue"]):
        raise ValueError("exploiter config: blue must name at least one member")
    _check_train(config["train"])


train_exploiter.check_config = _check_exploit  # type: ignore[attr-defined]
train_exploiter.digest = _digest_learner  # type: ignore[attr-defined]


# ---- references --------------------------------------------------------------------------

REFERENCE_KEYS = {"policy", "env", "interval", "fire_interrupt", "eval_episodes"}


def evaluate_reference(config: dict, seed: int, ctx: RunContext) -> None:
    """One row of metrics.parquet: the reference on the evaluation episodes of `env`."""

    _check_reference(config)
    env = SwarmConfig.from_dict(config["env"])
    skills = _skills_path(ctx)
    ctx.report_progress(0, total=1)
    table = evaluate_references(
        env,
        skills=skills,
        episodes=int(config["eval_episodes"]),
        interval=int(config["interval"]),
        fire_interrupt=bool(config["fire_interrupt"]),
        policies=(config["policy"],),
    )
    write_parquet(
        ctx.run_dir / "metrics.parquet", pd.DataFrame(table[table["low_level"] == "pretrained"]).reset_index(drop=True)
    )
    # the same policy over the scripted low level, for reading the skills' cost
    write_parquet(
        ctx.run_dir / "scripted.parquet", pd.DataFrame(table[table["low_level"] == "scripted"]).reset_index(drop=True)
    )
    _record_macro_policy(
        config["policy"],
        env,
        skills,
        int(config["interval"]),
        bool(config["fire_interrupt"]),
        ctx.run_dir / EPISODE_FILE,
    )
    ctx.report_progress(1, total=1)


def _check_reference(config: dict) -> None:

    unknown = sorted(set(config) - REFERENCE_KEYS)
    missing = sorted(REFERENCE_KEYS - set(config))
    if unknown or missing:
        raise ValueError(f"reference config: unknown key(s) {unknown}, missing key(s) {missing}")
    if config["policy"] not in REFERENCES:
        raise ValueError(f"reference config: unknown policy {config['policy']!r} (known: {', '.join(REFERENCES)})")
    SwarmConfig.from_dict(config["env"])


def _digest_reference(run_dir: Path) -> str:
    """metrics.parquet and scripted.parquet (what collect_results reads), not the recording."""
    return _digest_of(
        "evaluate_reference/1",
        [lambda h: _feed_table(h, run_dir / "metrics.parquet"), lambda h: _feed_table(h, run_dir / "scripted.parquet")],
    )


evaluate_reference.check_config = _check_reference  # type: ignore[attr-defined]
evaluate_reference.digest = _digest_reference  # type: ignore[attr-defined]


def _record_macro_policy(name: str, env, skills: str, interval: int, fire_interrupt: bool, out: Path) -> None:
    """Evaluation episode 0 of `env` under the reference `name` over the skills, labelled."""

    team = MacroTeam(env, REFERENCES[name], load_skills(skills), interval=interval, fire_interrupt=fire_interrupt)
    trace = play_episode(env, team.red_policy(), seed=eval_seed(env), arena=0, labels_fn=team.labels)
    write_recording(trace, env, out)


# ---- the tables --------------------------------------------------------------------------


def collect_results(config: dict, seed: int, ctx: RunContext) -> None:
    """runs.parquet and references.parquet of every learner and reference input (labels from
    their spec.json), and skill_quality.parquet of the skills inputs (one block per skills seed)."""

    skills = {name: d for name, d in sorted(ctx.inputs.items()) if (d / SKILLS_FILE).exists()}
    collect([d for name, d in sorted(ctx.inputs.items()) if name not in skills], results=ctx.run_dir)
    quality = []
    for name, d in skills.items():
        spec = json.loads((d / "spec.json").read_text())
        table = pd.read_parquet(d / "skill_quality.parquet")
        table.insert(0, "skills_seed", int(spec["seed"]))  # "seed" is the episodes' stream
        quality.append(table)
    if quality:
        write_parquet(ctx.run_dir / "skill_quality.parquet", pd.concat(quality, ignore_index=True))
    ctx.report_progress(1, total=1)


# ---- published policies ------------------------------------------------------------------

EXPORT_KEYS = {"profile", "stage", "run"}


def export_policy(config: dict, seed: int, ctx: RunContext) -> None:
    """policy.pt (and skills/<sha256>.pt) of the learner run `ctx.inputs["run"]`; the config
    names the profile, stage and run it came from, which the file's `source` records."""
    _check_export(config)
    run = ctx.inputs["run"]
    zoo.export_policy(run, ctx.run_dir, {**config, "run_key": run.name})
    ctx.report_progress(1, total=1)


def _check_export(config: dict) -> None:
    if set(config) != EXPORT_KEYS:
        raise ValueError(f"export config: keys must be {sorted(EXPORT_KEYS)}, got {sorted(config)}")


def _digest_export(run_dir: Path) -> str:
    """The policy file's and the skills' bytes (all a consumer reads)."""

    def files(h) -> None:
        for path in [run_dir / zoo.POLICY_FILE, *sorted((run_dir / "skills").glob("*.pt"))]:
            _feed(h, [path.name, path.read_bytes().hex()])

    return _digest_of("export_policy/1", [files])


export_policy.check_config = _check_export  # type: ignore[attr-defined]
export_policy.digest = _digest_export  # type: ignore[attr-defined]


# ---- cross-play --------------------------------------------------------------------------

CROSSPLAY_KEYS = {"red", "policy", "env", "opponents", "crossplay_episodes"}
CROSSPLAY_FILE = "crossplay.parquet"


def _red_team(red: dict, env: SwarmConfig):
    """evaluate(cfg, episodes, seed) -> statistics, for the red entry of a cross-play config:
    {"policy": sha256} | {"macro": name, "skills": sha256 or None} | {"scripted": name}."""
    if "policy" in red:
        policy = zoo.load_policy(zoo.find_policy(red["policy"]))
        return policy.evaluate
    if "macro" in red:  # as evaluate_reference plays it: the hierarchy's default clock
        low = low_level_of(str(zoo.find_skills(red["skills"])) if red["skills"] else None)
        h = HierarchyConfig()

        def macro(cfg: SwarmConfig, episodes: int, seed: int) -> dict:
            policy = reference_policy(cfg, red["macro"])
            return evaluate_macro(cfg, policy, low, episodes, seed, h.interval, h.fire_interrupt)

        return macro
    team = get_enemy(red["scripted"])
    return lambda cfg, episodes, seed: rollout.play_team(cfg, team, episodes, seed)


CROSSPLAY_STATS = ("win_rate", "draw_rate", "loss_rate", "kills", "losses")


def crossplay(config: dict, seed: int, ctx: RunContext) -> None:
    """crossplay.parquet: one row per opponent, the red team's rates on the scale's cross-play
    episodes (`crossplay_seed`) against it; `seed` is the red team's training seed (a label).
    A pair's rates depend on the red team, the opponent, the scenario and the episodes alone, so
    each is kept in the cache's memo (pipeline.engine.memo): a run re-keyed by a newly published
    opponent plays only the pairs no run of this cache has played."""
    _check_crossplay(config)
    env = SwarmConfig.from_dict(config["env"])
    episodes, stream = int(config["crossplay_episodes"]), crossplay_seed(env)
    memo = Memo(ctx.memo_dir, "crossplay")
    evaluate_red = None  # loaded at the first pair the memo lacks
    rows = []
    for k, opponent in enumerate(config["opponents"]):
        ctx.report_progress(k, total=len(config["opponents"]))
        cfg = dataclasses.replace(env, enemy=opponent["enemy"])
        parts = crossplay_pair(config["red"], cfg, episodes, stream, ctx.code_version)
        stats = memo.get(parts)
        if stats is None:
            evaluate_red = evaluate_red or _red_team(config["red"], env)
            stats = {key: float(v) for key, v in evaluate_red(cfg, episodes, stream).items() if key in CROSSPLAY_STATS}
            memo.put(parts, stats)
        rows.append(
            {
                "policy": config["policy"],
                "seed": seed,
                "opponent": opponent["label"],
                "scale": env.n_per_team,
                "obstacles": env.obstacles,
                **{key: float(stats[key]) for key in CROSSPLAY_STATS},
                "episodes": episodes,
                "episode_seed": stream,
            }
        )
    write_parquet(ctx.run_dir / CROSSPLAY_FILE, pd.DataFrame(rows))
    ctx.report_progress(len(rows), total=len(rows))
    print(f"cross-play: {memo.misses} pair(s) played, {memo.hits} from the memo")


def crossplay_pair(red: dict, cfg: SwarmConfig, episodes: int, stream: int, code_version: str) -> dict:
    """What one cross-play pair's rates are a function of: its memo entry's parts (the red
    entry and the opponent name teams by content, SHA-256 for a policy or skills)."""
    return {
        "red": red,
        "env": cfg.to_dict(),
        "episodes": int(episodes),
        "episode_seed": int(stream),
        "code_version": code_version,
    }


def remember_crossplay(rdir: Path, memo_dir: Path) -> int:
    """Put the pairs of a done cross-play run (its spec.json and rows) into the memo, unless its
    first and last pairs are there (a run played with this memo, or remembered before); the
    pairs it adds: those of a run played before the memo, or on a worker without one."""
    spec = json.loads((rdir / SPEC).read_text())
    config, rows = spec["config"], pd.read_parquet(rdir / CROSSPLAY_FILE).to_dict("records")
    env, memo = SwarmConfig.from_dict(config["env"]), Memo(memo_dir, "crossplay")
    by_label = {o["label"]: o["enemy"] for o in config["opponents"]}
    pairs = [
        crossplay_pair(
            config["red"],
            dataclasses.replace(env, enemy=by_label[row["opponent"]]),
            row["episodes"],
            row["episode_seed"],
            spec["code_version"],
        )
        for row in rows
    ]
    if not pairs or all(memo.get(pairs[k]) is not None for k in (0, -1)):
        return 0
    for parts, row in zip(pairs, rows):
        memo.put(parts, {key: float(row[key]) for key in CROSSPLAY_STATS})
    return len(pairs)


def _check_crossplay(config: dict) -> None:
    if set(config) != CROSSPLAY_KEYS:
        raise ValueError(f"cross-play config: keys must be {sorted(CROSSPLAY_KEYS)}, got {sorted(config)}")
    env = SwarmConfig.from_dict(config["env"])
    for opponent in config["opponents"]:
        dataclasses.replace(env, enemy=opponent["enemy"])  # a registered or loadable name


def _digest_crossplay(run_dir: Path) -> str:
    return _digest_of("crossplay/1", [lambda h: _feed_table(h, run_dir / CROSSPLAY_FILE)])


crossplay.check_config = _check_crossplay  # type: ignore[attr-defined]
crossplay.digest = _digest_crossplay  # type: ignore[attr-defined]
