"""Bottom-up pretraining of the low-level skills (paper section 4.2; DESIGN.md section 6).

Data: a `MacroBatch` whose macros are drawn uniformly among the available ones for every UAV
(`pipeline.hierarchy.random_policy`) and held for `interval` steps, as the high level would hold
them; its `on_step` callback hands over every primitive step, and each live UAV's
(x, macro, action, r, x', low_mask', terminal) goes to that macro's replay ring. The skill
bootstraps from x' under the same macro (a skill is trained to keep flying its macro); its
return ends only where the UAV dies or, for Chase, where the target enters the attack sector:
the episode's other endings (time limit, the enemy gone) are truncations, since the intrinsic
observation carries no clock.

Learner [ours]: double DQN with a masked argmax over the low-level mask, one Q-network per
macro (`skills.SkillNet`), each update a minibatch of `batch_per_macro` transitions of every
macro (stratified, so rare macros such as Support and Fire train as often as Cruise). DQN
rather than a discrete DDPG: the low level is a single-agent problem per UAV with six actions
and a dense reward, where Q-learning needs no actor, no Gumbel noise and no critic-actor
interplay; the default budget (300k arena-steps, 18k updates) takes about 100 s on one core.
The behaviour policy is epsilon-greedy inside the mask, epsilon decaying linearly to `eps_end`.

Reward (`shaped_reward`) [ours]: the intrinsic reward in `reward_form="delta"` (the per-step
change of the paper's distance term; see `pipeline.hierarchy.intrinsic_reward`), scaled by
D / (v_max dt) for the distance macros so that one step of flight at top speed straight at the
target is +1. Measured against the expert's win rate over each low level, the paper's terms
alone left two skills far below the scripted ones, and three additions fixed most of it:
Chase also gets `chase_bearing` x the decrease of |bearing to the target| / pi and
`chase_bonus` when the target enters the attack sector (which ends its return); Fire counts
p_kill per shot at a target (the expected hit) and discounts by `gamma_fire`.

The quality report is `skill_quality.py`.
"""

from __future__ import annotations

import json
import os
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

import numpy as np
import pandas as pd
import torch
from tqdm import tqdm

from pipeline.agents.base import polyak
from pipeline.core import runfolder
from pipeline.core.finite import check_finite_metrics, check_finite_weights
from pipeline.env import NUM_ACTIONS, SwarmConfig
from pipeline.env.config import FIRE as FIRE_ACTION
from pipeline.env.observe import action_mask
from pipeline.env.rng import pretrain_sim_seed
from pipeline.hierarchy import (
    CHASE,
    FIRE,
    INTRINSIC_DIM,
    MACRO_NAMES,
    NUM_MACROS,
    SUBSETS,
    MacroBatch,
    PrimitiveStep,
    random_policy,
    scripted_low_level,
)
from pipeline.hierarchy.skill_quality import skill_quality, target_in_sector
from pipeline.hierarchy.skills import SkillNet, Skills, load_skills, random_low_level, save_skills
from pipeline.training.config import PretrainConfig  # re-exported: torch-free there, for the command line
from pipeline.training.credit import updates_due


def reward_scale(cfg: SwarmConfig) -> np.ndarray:
    """[5] factor on each macro's intrinsic reward: D / (v_max dt) for distances, 1 for Fire."""
    scale = np.full(NUM_MACROS, cfg.detect_range / (cfg.speed_max * cfg.dt), np.float32)
    scale[FIRE] = 1.0
    return scale


class SkillReplay:
    """One ring of UAV transitions per macro."""

    def __init__(self, capacity: int):
        self.capacity = capacity
        self.size = np.zeros(NUM_MACROS, np.int64)
        self.written = np.zeros(NUM_MACROS, np.int64)
        shape = (NUM_MACROS, capacity)
        self.x = np.zeros(shape + (INTRINSIC_DIM,), np.float32)
        self.x2 = np.zeros(shape + (INTRINSIC_DIM,), np.float32)
        self.mask2 = np.zeros(shape + (NUM_ACTIONS,), np.bool_)
        self.action = np.zeros(shape, np.int64)
        self.reward = np.zeros(shape, np.float32)
        self.terminal = np.zeros(shape, np.float32)

    def add(self, macro, x, action, reward, x2, mask2, terminal) -> None:
        for m in np.unique(macro):
            rows = np.flatnonzero(macro == m)
            j = (self.written[m] + np.arange(len(rows))) % self.capacity
            self.x[m, j], self.x2[m, j], self.mask2[m, j] = x[rows], x2[rows], mask2[rows]
            self.action[m, j], self.reward[m, j], self.terminal[m, j] = action[rows], reward[rows], terminal[rows]
            self.written[m] += len(rows)
            self.size[m] = min(self.written[m], self.capacity)

    def sample(self, batch: int, g: np.random.Generator) -> dict[str, torch.Tensor]:
        """[M, B] of each field; a macro without data yields weight-0 rows."""
        idx = (g.random((NUM_MACROS, batch)) * np.maximum(self.size, 1)[:, None]).astype(np.int64)
        m = np.arange(NUM_MACROS)[:, None]
        t = lambda a: torch.from_numpy(np.ascontiguousarray(a[m, idx]))  # noqa: E731
        return {
            "x": t(self.x),
            "x2": t(self.x2),
            "mask2": t(self.mask2),
            "action": t(self.action),
            "reward": t(self.reward),
            "terminal": t(self.terminal),
            "weight": torch.from_numpy((self.size > 0).astype(np.float32))[:, None].expand(-1, batch),
        }


class SkillLearner:
    """Double DQN over the five skill networks at once."""

    def __init__(self, cfg: PretrainConfig):
        self.cfg = cfg
        self.net = SkillNet(cfg.hidden, seed=cfg.seed)
        self.target = SkillNet(cfg.hidden, seed=cfg.seed).requires_grad_(False)
        self.target.load_state_dict(self.net.state_dict())
        self.opt = torch.optim.Adam(self.net.parameters(), lr=cfg.lr)
        gamma = torch.full((NUM_MACROS, 1), cfg.gamma)
        gamma[FIRE] = cfg.gamma_fire
        self.gamma = gamma  # [M, 1] per-macro discount

    def update(self, b: dict[str, torch.Tensor]) -> dict[str, float]:
        with torch.no_grad():
            mask2 = b["mask2"]
            best = torch.where(mask2, self.net(b["x2"]), torch.full_like(mask2, -torch.inf, dtype=torch.float32))
            a2 = best.argmax(-1, keepdim=True)
            q2 = self.target(b["x2"]).gather(-1, a2)[..., 0]
            y = b["reward"] + self.gamma * (1.0 - b["terminal"]) * q2
        q = self.net(b["x"]).gather(-1, b["action"][..., None])[..., 0]
        w = b["weight"]
        loss = (w * torch.nn.functional.smooth_l1_loss(q, y, reduction="none")).sum() / w.sum().clamp(min=1.0)
        self.opt.zero_grad(set_to_none=True)
        loss.backward()
        torch.nn.utils.clip_grad_norm_(self.net.parameters(), self.cfg.grad_clip)
        self.opt.step()
        polyak(self.net, self.target, self.cfg.tau)
        return {"loss": loss.item(), "q": q.mean().item()}


def pretrain(
    cfg: PretrainConfig,
    out: str | os.PathLike,
    progress: bool = True,
    quality: bool = True,
    on_progress: Callable[[int], None] | None = None,
) -> tuple[Path, pd.DataFrame | None]:
    """Collect, learn, freeze: writes out/skills.pt, out/pretrain.parquet (the learning log) and,
    with `quality`, out/skill_quality.parquet. A finished folder of the same config is reused.
    `on_progress(env_steps)` is called after every macro interval. There is no checkpoint: a
    killed pretraining (minutes) starts over."""
    out = Path(out)
    same = lambda saved: saved == cfg.to_dict()  # noqa: E731 - the engine's spec config has the seed too
    with runfolder.claim(out, same, "pretrain_skills"):
        return _pretrain_claimed(cfg, out, progress, quality, on_progress)


LOG_EVERY = 25_000
"""Arena-steps between rows of pretrain.parquet (and its last row at the end)."""


def _pretrain_claimed(
    cfg: PretrainConfig, out: Path, progress: bool, quality: bool, on_progress: Callable[[int], None] | None
) -> tuple[Path, pd.DataFrame | None]:
    path, qpath = out / "skills.pt", out / "skill_quality.parquet"
    if path.exists() and (not quality or qpath.exists()):
        if load_skills(path).header.get("config") == cfg.to_dict():
            return path, (pd.read_parquet(qpath) if quality else None)
    (out / "config.json").write_text(json.dumps(cfg.to_dict(), indent=2) + "\n")
    torch.set_num_threads(cfg.threads)
    run = _Pretraining(cfg)
    run.train(progress, on_progress)
    pd.DataFrame(run.log).to_parquet(out / "pretrain.parquet", index=False)
    run.freeze(path)
    if not quality:
        return path, None
    table = quality_table(cfg, path)
    table.to_parquet(qpath, index=False)
    return path, table


@dataclass
class _LogWindow:
    """What the next pretrain.parquet row averages: the updates since the last row and the
    intrinsic rewards of the transitions stored since then, per macro."""

    loss: float = 0.0
    q: float = 0.0
    updates: int = 0
    r: np.ndarray = field(default_factory=lambda: np.zeros(NUM_MACROS))  # [5] summed intrinsic reward
    count: np.ndarray = field(default_factory=lambda: np.zeros(NUM_MACROS))  # [5] transitions

    def add_update(self, metrics: dict[str, float]) -> None:
        self.loss += metrics["loss"]
        self.q += metrics["q"]
        self.updates += 1

    def add_transitions(self, macro: np.ndarray, r: np.ndarray) -> None:
        np.add.at(self.r, macro, r)
        np.add.at(self.count, macro, 1)


class _Pretraining:
    """One pretraining in progress (module docstring): random macros over the skills being
    learned, every live UAV's primitive transitions into its macro's replay ring, and double
    DQN updates at `update_every` arena-steps once `learning_starts` have been collected."""

    def __init__(self, cfg: PretrainConfig):
        self.cfg, self.env = cfg, cfg.env
        self.t0 = time.perf_counter()
        self.learner = SkillLearner(cfg)
        self.skills = Skills(self.learner.net)
        self.replay = SkillReplay(cfg.buffer_per_macro)
        self.g = np.random.default_rng([cfg.seed, 3])  # exploration, then replay sampling
        self.sim = MacroBatch(
            cfg.env,
            num_envs=cfg.num_envs,
            seed=pretrain_sim_seed(cfg.seed),
            interval=cfg.interval,
            reward_form=cfg.reward_form,
            death_penalty=cfg.death_penalty,
            fire_interrupt=cfg.fire_interrupt,
        )
        self.view = self.sim.reset()
        self.draw = random_policy(salt=7)
        self.env_steps = self.credit = self.updates = 0
        self.log: list[dict] = []
        self.window = _LogWindow()

    def train(self, progress: bool, on_progress: Callable[[int], None] | None) -> None:
        """Collect and learn for `cfg.steps` arena-steps, one macro interval at a time."""
        cfg, n = self.cfg, self.env.n_per_team
        bar = tqdm(
            total=cfg.steps,
            unit="step",
            unit_scale=True,
            disable=not progress,
            dynamic_ncols=True,
            desc=f"pretrain skills {n}v{n}",
        )
        next_log = LOG_EVERY
        while self.env_steps < cfg.steps:
            self.learn(self.collect())
            bar.update(min(self.env_steps, cfg.steps) - bar.n)
            if on_progress is not None:
                on_progress(self.env_steps)
            if self.env_steps >= next_log or self.env_steps >= cfg.steps:
                next_log += LOG_EVERY
                row = self.log_row()
                bar.set_postfix(loss=f"{row['loss']:.3f}", eps=f"{row['epsilon']:.2f}")
        bar.close()

    def epsilon(self) -> float:
        """The behaviour policy's epsilon now: linear from eps_start to eps_end over eps_decay of the steps."""
        cfg = self.cfg
        frac = min(self.env_steps / max(cfg.eps_decay * cfg.steps, 1), 1.0)
        return cfg.eps_start + frac * (cfg.eps_end - cfg.eps_start)

    def collect(self) -> int:
        """One interval of uniformly random macros flown by the epsilon-greedy skills, every
        primitive step stored (`store`); returns the arena-steps it took."""
        before, view = self.env_steps, self.view
        macros = self.draw(self.env, view.swarm, view.macro_mask)
        self.view = self.sim.step(macros, self.explore, on_step=self.store).view
        return self.env_steps - before

    def explore(self, cfg: SwarmConfig, state, macro, targets, intrinsic_obs, low_mask) -> np.ndarray:
        """The low level while collecting (a `LowLevel`): the skills, epsilon-greedy inside the
        low-level mask."""
        return self.skills(
            cfg, state, macro, targets, intrinsic_obs, low_mask, epsilon=self.epsilon(), explore_rng=self.g
        )

    def store(self, p: PrimitiveStep) -> None:
        """Each live UAV's (x, macro, a, shaped r, x', low_mask', terminal) of one primitive step
        into its macro's ring: terminal where the UAV died or its Chase reached the sector."""
        env, n = self.env, self.env.n_per_team
        live = p.before.alive[:, :n] & p.active[:, None]
        after = p.out.transition.state
        reached = (p.macro == CHASE) & target_in_sector(env, after, p.targets.chase)
        terminal = (live & ~after.alive[:, :n]) | reached
        mask2 = SUBSETS[p.macro] & action_mask(env, after)
        m = p.macro[live]
        self.replay.add(
            m,
            p.intrinsic_obs[live],
            p.actions[live],
            shaped_reward(self.cfg, p, reached)[live],
            p.next_intrinsic_obs[live],
            mask2[live] > 0,
            terminal[live].astype(np.float32),
        )
        self.window.add_transitions(m, p.intrinsic_reward[live])
        self.env_steps += int(p.active.sum())

    def learn(self, taken: int) -> None:
        """The gradient updates `taken` new arena-steps pay for, then the acting copy refreshed."""
        cfg = self.cfg
        due, self.credit = updates_due(
            self.credit, taken, cfg.update_every, started=self.env_steps > cfg.learning_starts
        )
        for _ in range(due):
            metrics = self.learner.update(self.replay.sample(cfg.batch_per_macro, self.g))
            self.updates += 1
            check_finite_metrics(metrics, self.env_steps, self.updates)
            self.window.add_update(metrics)
        self.skills.refresh()

    def log_row(self) -> dict:
        """Close the log window into a pretrain.parquet row."""
        w = self.window
        u = max(w.updates, 1)
        row = {
            "env_steps": self.env_steps,
            "updates": self.updates,
            "epsilon": self.epsilon(),
            "loss": w.loss / u,
            "q": w.q / u,
            "wall_time_s": time.perf_counter() - self.t0,
        }
        row.update({f"r_int/{name}": w.r[k] / max(w.count[k], 1) for k, name in enumerate(MACRO_NAMES)})
        self.log.append(row)
        self.window = _LogWindow()
        return row

    def freeze(self, path: Path) -> None:
        """Write the learned networks, frozen, as the skills file `path`."""
        check_finite_weights(self.learner.net.state_dict(), self.env_steps)
        self.learner.net.requires_grad_(False)
        # no timing in the skills file: a rebuild of the same config gives the same bytes, so the
        # runs that fly it (matched by its SHA-256) resume; the wall time is in pretrain.parquet
        header = {
            "config": self.cfg.to_dict(),
            "env_steps": self.env_steps,
            "updates": self.updates,
            "transitions": self.replay.written.tolist(),
        }
        save_skills(self.learner.net, header, path)


def quality_table(cfg: PretrainConfig, path: Path) -> pd.DataFrame:
    """The skill-quality report of skills file `path` against the scripted and the random low
    level, without and with obstacles (`skill_quality`)."""
    levels = {"pretrained": load_skills(path), "scripted": scripted_low_level, "random": random_low_level()}
    return pd.concat(
        [
            skill_quality(
                cfg.env.replace(obstacles=obstacles), levels, episodes=cfg.quality_episodes, interval=cfg.interval
            )
            for obstacles in (False, True)
        ],
        ignore_index=True,
    )


def shaped_reward(cfg: PretrainConfig, p, reached: np.ndarray) -> np.ndarray:
    """[E, n] the skill's training reward of one PrimitiveStep (PretrainConfig fields)."""
    env = cfg.env
    n = env.n_per_team
    r = p.intrinsic_reward * reward_scale(env)[p.macro]
    chase = p.macro == CHASE
    if cfg.chase_bearing:
        k = np.maximum(p.targets.chase, 0)[..., None]
        b0 = np.abs(np.take_along_axis(p.before.geometry.bearing[:, :n], k, 2)[..., 0])
        b1 = np.abs(np.take_along_axis(p.out.transition.state.geometry.bearing[:, :n], k, 2)[..., 0])
        r = r + np.where(chase & (p.targets.chase >= 0), cfg.chase_bearing * (b0 - b1) / np.pi, 0.0)
    if cfg.fire_expected:
        shot = (p.actions == FIRE_ACTION) & (p.low_mask[..., FIRE_ACTION] > 0)
        r = np.where(p.macro == FIRE, env.p_kill * shot, r)
    return (r + cfg.chase_bonus * reached).astype(np.float32)
