"""One learner run: collect from E arenas at once, update, evaluate, checkpoint, resume.

Order of one iteration: the actors act on the view of every arena (a softmax-policy
sample), the batched simulator steps, the transitions go to the replay buffer, and then the
learner takes its gradient steps: one per `update_every` environment steps, where an
environment step is one arena-step, so E / update_every updates per batched step with the
fractional remainder carried over. Every `eval_every` environment steps the greedy policy
plays the fixed evaluation episodes (`evaluate.py`) and a row is added to the run's table;
every `ckpt_every` environment steps (and at the end with `keep_checkpoint`) a checkpoint
is written.

Run folder:
  config.json      the resolved configuration
  eval.parquet     one row per evaluation (written atomically after each one)
  ckpt/            checkpoint.pt (weights, optimisers, every generator's state, the
                   simulator's arenas, a recurrent learner's hidden states, counters, the
                   table; an on-policy learner's rollout so far) and the replay rows in
                   chunks; removed when the run ends unless `keep_checkpoint`
  eval_episode.rrd, curves.rrd   Rerun recordings written after the final evaluation
  final.pt         the final learner state and table (verified format), written last: its
                   presence marks the run complete, and running it again returns the table

A killed run started again with the same folder resumes from `ckpt/checkpoint.pt`; on CPU
with the same seed it ends with the same weights as an uninterrupted run.

What a batched step is comes from the learner's collector (`collectors.py`): one primitive
step of every arena (i-DDPG, MADDPG), or one macro interval of a `MacroBatch` (h-MADDPG,
Algorithm 1; docs/algorithm1.md). Either way environment steps are primitive arena-steps, so
the budgets, the update rate and the x axes of every kind of run compare.
"""

from __future__ import annotations

import json
import os
import time
from pathlib import Path
from typing import Callable

import numpy as np
import pandas as pd
import torch
from tqdm import tqdm

from pipeline.agents import Learner, make_learner
from pipeline.agents.buffer import ReplayBuffer
from pipeline.agents.rollout import RolloutBuffer
from pipeline.core import checkpoint as ckpt
from pipeline.core import runfolder
from pipeline.core.device import replay_device
from pipeline.core.errors import UserError
from pipeline.core.finite import check_finite_metrics, check_finite_weights
from pipeline.core.io import sha256_file
from pipeline.env.rng import train_sim_seed  # the seed table (pipeline.env.rng)
from pipeline.hierarchy.skills import load_skills
from pipeline.record import play_episode, write_curves, write_recording
from pipeline.training.collectors import Collector, collector_for
from pipeline.training.config import TrainConfig
from pipeline.training.credit import updates_due
from pipeline.training.evaluate import eval_seed
from pipeline.training.league import League


def _identity(cfg_dict: dict, skills_sha256: str | None = None) -> dict:
    """The part of a config a checkpoint must match to be resumed (the budget may grow). With
    `skills_sha256`, the skills file is matched by its contents instead of its path, so a
    results folder that was moved (or a copy of it) still resumes."""
    d = {k: v for k, v in cfg_dict.items() if k not in ("steps", "record", "keep_checkpoint")}
    if skills_sha256 is not None and d.get("hierarchy"):
        d["hierarchy"] = {**d["hierarchy"], "skills": skills_sha256}
    return d


def skills_sha256(cfg: TrainConfig) -> str | None:
    """SHA-256 of the run's skills file (h-MADDPG flying pretrained skills), else None."""
    skills = cfg.hierarchy.skills if cfg.hierarchy is not None else None
    return sha256_file(skills) if skills else None


def _same_run(saved: dict, cfg: TrainConfig) -> bool:
    """Whether a checkpoint or final.pt (`saved`) belongs to `cfg`; files written before the
    skills hash was stored are matched by the skills path."""
    stored = saved.get("skills_sha256")
    current = skills_sha256(cfg) if stored is not None else None
    return _identity(saved["config"], stored) == _identity(cfg.to_dict(), current)


class Run:
    """The live objects of a run and their checkpointing: the learner, its memory (a replay
    ring, or the current rollout of an on-policy learner) and the collector that feeds it
    (chosen by the learner, `collectors.collector_for`)."""

    def __init__(self, cfg: TrainConfig, out: Path):
        self.cfg, self.out, self.ckpt_dir = cfg, out, out / "ckpt"
        kind = collector_for(cfg.algo)
        self.collector: Collector = kind(cfg, train_sim_seed(cfg.seed))
        self.learner: Learner = make_learner(
            cfg.algo, cfg.learner_config, cfg.env, cfg.seed, **kind.learner_options(cfg)
        )
        self.collector.memory = self.learner.memory()  # a recurrent learner's hidden states
        self.buffer = memory(cfg, self.learner, kind.keeps_steps)
        self.league = League.install(cfg, self.collector, self.learner) if cfg.league is not None else None
        self.sample_rng = np.random.default_rng([cfg.seed, 2])
        self.env_steps = self.credit = self.updates = 0
        self.update_time = 0.0
        self.window = _fresh_window()
        self.table: list[dict] = []
        self.chunks: list[dict] = []

    # ---- checkpoints -----------------------------------------------------------------
    def save(self) -> None:
        memory = (
            {"rollout": self.buffer.state_dict()} if isinstance(self.buffer, RolloutBuffer) else self._save_replay()
        )
        ckpt.save(
            {
                "config": self.cfg.to_dict(),
                "skills_sha256": skills_sha256(self.cfg),
                "env_steps": self.env_steps,
                "credit": self.credit,
                "updates": self.updates,
                "update_time": self.update_time,
                "window": self.window,
                "table": self.table,
                "learner": self.learner.state_dict(),
                "sample_rng": self.sample_rng.bit_generator.state,
                **self.collector.state_dict(),
                **({"league": self.league.state_dict()} if self.league is not None else {}),
                **memory,
            },
            self.ckpt_dir / "checkpoint.pt",
        )
        if not isinstance(self.buffer, RolloutBuffer):
            keep = {c["file"] for c in self.chunks}
            for stale in self.ckpt_dir.glob("buffer_*.npz"):
                if stale.name not in keep:
                    stale.unlink()

    def _save_replay(self) -> dict:
        """The replay rows added since the previous checkpoint, as a new chunk file beside it."""
        b = self.buffer
        assert isinstance(b, ReplayBuffer)
        oldest = max(0, b.written - b.rows)
        start = max(self.chunks[-1]["stop"] if self.chunks else 0, oldest)
        if b.written > start:
            entry = ckpt.save_arrays(
                b.export_rows(start, b.written), self.ckpt_dir / f"buffer_{start:010d}_{b.written:010d}.npz"
            )
            self.chunks.append({**entry, "start": start, "stop": b.written})
        self.chunks = [c for c in self.chunks if c["stop"] > oldest]
        return {"buffer": {"written": b.written, "chunks": self.chunks}}

    def load(self) -> bool:
        path = self.ckpt_dir / "checkpoint.pt"
        if not path.exists():
            return False
        d = ckpt.load(path)
        if not _same_run(d, self.cfg):
            raise ValueError(
                f"checkpoint {path} belongs to a different configuration; use another --out or delete {self.ckpt_dir}"
            )
        self.env_steps, self.credit, self.updates = d["env_steps"], d["credit"], d["updates"]
        self.update_time, self.window, self.table = d["update_time"], d["window"], d["table"]
        self.learner.load_state_dict(d["learner"])
        self.sample_rng.bit_generator.state = d["sample_rng"]
        try:
            self.collector.load_state_dict(d)
        except (KeyError, TypeError) as exc:
            raise ckpt.CheckpointError(
                f"checkpoint {path} holds a simulator state this version of "
                f"pipeline.env cannot restore ({exc!r}); delete {self.ckpt_dir}"
            ) from exc
        if self.league is not None:
            self.league.load_state_dict(d["league"])
        if isinstance(self.buffer, RolloutBuffer):
            self.buffer.load_state_dict(d["rollout"])
        else:
            self._load_replay(d, path)
        return True

    def _load_replay(self, d: dict, path: Path) -> None:
        assert isinstance(self.buffer, ReplayBuffer)
        oldest = max(0, d["buffer"]["written"] - self.buffer.rows)
        for entry in d["buffer"]["chunks"]:
            rows = ckpt.load_arrays(self.ckpt_dir, entry)
            skip = max(0, oldest - entry["start"])
            self.buffer.import_rows(entry["start"] + skip, {k: v[skip:] for k, v in rows.items()})
        if self.buffer.written != d["buffer"]["written"]:
            raise ckpt.CheckpointError(
                f"checkpoint {path}: replay chunks end at row {self.buffer.written}, expected {d['buffer']['written']}"
            )
        self.chunks = d["buffer"]["chunks"]

    # ---- the loop --------------------------------------------------------------------
    def collect_and_learn(self) -> int:
        """One batched step of every arena (one primitive step, or one macro interval) and the
        updates it pays for; returns the environment steps (arena-steps) it took."""
        got = self.collector.collect(self.learner, self.buffer)
        self.window["episodes"] += int(got.done.sum())
        self.window["wins"] += int((got.done & (got.outcome > 0)).sum())
        before = self.env_steps
        self.learn(got.steps)
        if self.league is not None:
            self.league.observe(got.done, got.outcome)
            every = self.league.lcfg.snapshot_every
            if self.env_steps // every > before // every:
                self.league.add(self.env_steps, self.learner.state_dict()["actor"])  # CPU tensors
        return got.steps

    def learn(self, steps: int) -> int:
        """Count `steps` new environment steps and take the gradient steps they pay for
        (`credit.updates_due`), or, on-policy, the update of a full rollout; returns `steps`."""
        self.env_steps += steps
        if isinstance(self.buffer, RolloutBuffer):
            if self.buffer.full:
                self.update(self.buffer.rollout(self.collector.learner_view()))
                self.buffer.clear()
            return steps
        lcfg = self.cfg.learner
        started = self.env_steps > lcfg.learning_starts and len(self.buffer) >= lcfg.batch_size
        due, self.credit = updates_due(self.credit, steps, lcfg.update_every, started)
        for _ in range(due):
            self.update(self.buffer.sample(lcfg.batch_size, self.sample_rng))
        return steps

    def update(self, batch) -> None:
        """One update (a gradient step on a replayed batch, or the epochs over a rollout), timed
        and added to the window's metrics."""
        t0 = time.perf_counter()
        metrics = self.learner.update(batch)
        seconds = time.perf_counter() - t0
        self.updates += 1
        self.update_time += seconds
        check_finite_metrics(metrics, self.env_steps, self.updates)
        w = self.window
        w["updates"], w["update_time"] = w["updates"] + 1, w["update_time"] + seconds
        for k, v in metrics.items():
            w["sums"][k] = w["sums"].get(k, 0.0) + v

    def evaluate(self, wall: float) -> dict:
        check_finite_weights(self.learner.state_dict(), self.env_steps)
        cfg, w = self.cfg, self.window
        row = {"env_steps": self.env_steps, **self.collector.greedy_evaluation(self.learner)}
        row.update(
            {
                "train_episodes": w["episodes"],
                "train_win_rate": w["wins"] / w["episodes"] if w["episodes"] else float("nan"),
                "updates": self.updates,
                **{k: s / w["updates"] for k, s in w["sums"].items()},
                "update_time_s": w["update_time"],
                **(self.league.metrics() if self.league is not None else {}),
                "wall_time_s": wall,
                "algo": cfg.algo,
                "n_per_team": cfg.env.n_per_team,
                "obstacles": cfg.env.obstacles,
                "seed": cfg.seed,
            }
        )
        self.table.append(row)
        self.window = _fresh_window()
        _write_table(self.table, self.out / "eval.parquet")
        return row


def memory(cfg: TrainConfig, learner: Learner, keeps_steps: bool) -> ReplayBuffer | RolloutBuffer:
    """The memory `learner` trains from: the rollout of an on-policy learner, else the replay
    ring (float16 observations; the state only where the critic reads it)."""
    if cfg.ppo is not None:
        return RolloutBuffer(
            cfg.ppo.rollout,
            cfg.num_envs,
            learner.n,
            learner.obs_dim,
            learner.state_dim,
            learner.n_actions,
            learner.uses_state,
            keeps_steps,
            hidden=cfg.ppo.hidden[-1] if cfg.ppo.recurrent else None,
            teacher=bool(cfg.ppo.teacher),
        )
    state = ("store" if cfg.env.state_mode == "agent_specific" else "concat") if learner.uses_state else "none"
    ring = (
        cfg.learner.buffer_size,
        cfg.num_envs,
        learner.n,
        learner.obs_dim,
        learner.state_dim,
        learner.n_actions,
        state,
        "float16",
        keeps_steps,
    )
    return ReplayBuffer(
        *ring,
        zero_dead_state=cfg.learner.death_mask,
        device=replay_device(learner.device, ReplayBuffer.footprint(*ring)),
    )


def _fresh_window() -> dict:
    return {"episodes": 0, "wins": 0, "updates": 0, "update_time": 0.0, "sums": {}}


def make_run(cfg: TrainConfig, out: Path) -> Run:
    """The live run of `cfg` (fresh: `Run.load` resumes it from its checkpoint)."""
    return Run(cfg, out)


def train(
    cfg: TrainConfig,
    out: str | os.PathLike,
    progress: bool = True,
    on_checkpoint: Callable[[int], None] | None = None,
    on_progress: Callable[[int], None] | None = None,
) -> pd.DataFrame:
    """Run (or resume) `cfg` in folder `out`; returns the evaluation table.

    `on_checkpoint(env_steps)` is called after each checkpoint is committed,
    `on_progress(env_steps)` after every batched step (the pipeline's progress display).
    """
    # Every CPU kernel used here is deterministic; torch.use_deterministic_algorithms would
    # add nothing but a 2 s import of torch._inductor. The resume tests check bit equality.
    # A learner on CUDA turns them on itself, as it is made (pipeline.core.device.configure).
    out = Path(out)
    check_skills(cfg)  # a bad --skills is refused before anything is written
    with runfolder.claim(out, lambda saved: _same_config_dict(saved, cfg), "train_learner"):
        torch.set_num_threads(cfg.threads)
        return _train_claimed(cfg, out, progress, on_checkpoint, on_progress)


def check_run_folder(cfg: TrainConfig, out: str | os.PathLike) -> None:
    """Refuse an --out that cannot hold `cfg`'s run (UserError naming it), as `train` would,
    before a command says anything else about the run; the folder is created for it."""
    runfolder.prepare(Path(out), lambda saved: _same_config_dict(saved, cfg), "train_learner")


def _train_claimed(cfg: TrainConfig, out: Path, progress: bool, on_checkpoint, on_progress) -> pd.DataFrame:
    finished = _finished_table(cfg, out)
    if finished is not None:
        return finished
    run = make_run(cfg, out)
    run.load()
    (out / "config.json").write_text(json.dumps(cfg.to_dict(), indent=2) + "\n")
    start_wall = time.perf_counter() - (run.table[-1]["wall_time_s"] if run.table else 0.0)
    if not run.table:
        run.evaluate(0.0)
    bar = tqdm(
        total=cfg.steps,
        initial=min(run.env_steps, cfg.steps),
        unit="step",
        unit_scale=True,
        disable=not progress,
        dynamic_ncols=True,
        desc=f"{cfg.algo} {cfg.env.n_per_team}v{cfg.env.n_per_team}",
    )
    bar.set_postfix(win=f"{run.table[-1]['win_rate']:.2f}")

    def checkpoint() -> None:
        run.save()
        if on_checkpoint is not None:
            on_checkpoint(run.env_steps)

    while run.env_steps < cfg.steps:
        before = run.env_steps
        run.collect_and_learn()
        bar.update(min(run.env_steps, cfg.steps) - bar.n)
        if on_progress is not None:
            on_progress(run.env_steps)
        if run.env_steps // cfg.eval_every > before // cfg.eval_every and run.env_steps < cfg.steps:
            row = run.evaluate(time.perf_counter() - start_wall)
            bar.set_postfix(win=f"{row['win_rate']:.2f}", updates=run.updates)
        if run.env_steps // cfg.ckpt_every > before // cfg.ckpt_every and run.env_steps < cfg.steps:
            checkpoint()
    if run.table[-1]["env_steps"] != run.env_steps:
        row = run.evaluate(time.perf_counter() - start_wall)
        bar.set_postfix(win=f"{row['win_rate']:.2f}", updates=run.updates)
    if cfg.keep_checkpoint:
        checkpoint()
    bar.close()
    table = pd.DataFrame(run.table)
    if cfg.record:
        write_recordings(run, table)
    check_finite_weights(run.learner.state_dict(), run.env_steps)
    ckpt.save(
        {
            "config": cfg.to_dict(),
            "skills_sha256": skills_sha256(cfg),
            "env_steps": run.env_steps,
            "learner": run.learner.state_dict(),
            "table": run.table,
        },
        out / "final.pt",
    )  # written last: the run is complete
    if not cfg.keep_checkpoint:
        runfolder.remove_own(run.ckpt_dir, _is_checkpoint_file)
    return table


def _is_checkpoint_file(path: Path) -> bool:
    """What `Run.save` writes into ckpt/ (and the temporary files of its atomic writes)."""
    name = path.name
    return (
        name == "checkpoint.pt"
        or (name.startswith("buffer_") and name.endswith(".npz"))
        or (name.startswith(".") and name.endswith(".tmp"))
    )


def _same_config_dict(saved: dict, cfg: TrainConfig) -> bool:
    """Whether a folder's config.json (or the engine's spec config with its seed) is `cfg`'s
    run, up to the budget and the skills file's path (checkpoints match the skills by hash)."""

    def strip(d: dict) -> dict:
        d = _identity(d)
        if isinstance(d.get("hierarchy"), dict):
            d["hierarchy"] = {k: v for k, v in d["hierarchy"].items() if k != "skills"}
        return d

    return strip(saved) == strip(cfg.to_dict())


def check_skills(cfg: TrainConfig) -> None:
    """Refuse a skills file that is missing or not a skills file, naming it (UserError)."""
    skills = cfg.hierarchy.skills if cfg.hierarchy is not None else None
    if skills is not None:
        load_skills(skills)


def _finished_table(cfg: TrainConfig, out: Path) -> pd.DataFrame | None:
    """The table of a completed run of `cfg` in `out`, or None when there is work to do."""
    path = out / "final.pt"
    if not path.exists():
        return None
    final = ckpt.load(path)
    if not _same_run(final, cfg):
        raise UserError(f"{path} belongs to a different configuration; use another --out")
    if final["env_steps"] >= cfg.steps:
        return pd.DataFrame(final["table"])
    if not (out / "ckpt" / "checkpoint.pt").exists():
        raise UserError(
            f"{out} holds a finished run of {final['env_steps']} env steps whose checkpoint "
            f"was not kept; it cannot be extended to {cfg.steps} (train again into a new --out "
            f"with --keep-checkpoint to extend it later)"
        )
    return None


def write_recordings(run: Run, table: pd.DataFrame) -> None:
    """Evaluation episode 0 (arena 0 of the evaluation seed) under the greedy policy, and
    the curves of the table, as Rerun recordings beside the table."""

    env = run.cfg.env
    policy, labels_fn = run.collector.episode_policy(run.learner)
    trace = play_episode(env, policy, seed=eval_seed(env), arena=0, labels_fn=labels_fn)
    write_recording(trace, env, run.out / "eval_episode.rrd")
    write_curves(table.drop(columns=["n_per_team", "seed"]), run.out / "curves.rrd")


def _write_table(rows: list[dict], path: Path) -> None:
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    pd.DataFrame(rows).to_parquet(tmp, index=False)
    os.replace(tmp, path)
