"""A league (issue 23; DESIGN.md section 10): the blue team of each training arena's episode is
either the scripted mix of `env.enemy` or a frozen snapshot of the learner itself.

    train --algo hmaddpg --opponents mix:heuristic+pursuit+flank --league    # TrainConfig.league

- Every `snapshot_every` environment steps the learner's actor is frozen and joins the pool
  (at most `max_snapshots`, the oldest leaves; an episode it is flying ends first).
- When an arena starts an episode it draws from its own stream (`rng.LEAGUE`, keyed by seed,
  arena and episode): the scripted mix with probability `scripted_share` (always while the
  pool is empty), else a snapshot with weight (1 - p)^pfsp_power, p the learner's recent win
  rate against it (prioritised fictitious self-play: the snapshots it still loses to come
  back most). The draw depends on the run's own history only, so a run is deterministic.
- The snapshots fly blue through the mirror (`env.mirror.either_side`) with the run's own
  greedy code path (`Collector.snapshot_team`), over the same low level, as one team: the
  mirror, the macro clock and the low level run once over all their arenas, and each arena's
  decision comes from the actor of the snapshot it drew (`Router`), so the hot path stays
  batched however large the pool; its memory (held macros, clocks) is kept per arena.
- The pool (weights, win counts, memories) and each arena's draw are part of the run's
  checkpoint, so a league run resumes bit for bit like every run.

Before the first snapshot joins, a league run is the run against `env.enemy` alone (the same
scripted draws); the greedy evaluations stay against `env.enemy`, the fixed scripted mix.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Callable

import numpy as np
import torch

from pipeline.agents import make_learner
from pipeline.agents.base import DDPGLearner
from pipeline.env import SwarmConfig, rng
from pipeline.env.mirror import either_side
from pipeline.env.observe import RedView
from pipeline.env.state import SwarmState, select_arenas
from pipeline.training.collectors import Collector, collector_for
from pipeline.training.config import TrainConfig

SCRIPTED = -1
"""`League.member` of an arena whose episode the scripted mix flies."""


@dataclass
class Snapshot:
    """One frozen learner in the pool."""

    id: int
    env_steps: int  # when it joined
    actor: dict[str, torch.Tensor]
    learner: DDPGLearner = field(repr=False)  # holding `actor`, for its greedy `act`
    wins: float = 0.5  # the learner's decayed wins against it, a prior of half of one game
    games: float = 1.0

    @property
    def win_rate(self) -> float:
        return self.wins / self.games


class Router:
    """Stands in for a learner in the team that flies every snapshot's arenas at once: each
    row of a view goes to the actor of the snapshot flying that arena (`who`, set per call),
    so the low level, the mirror and the macro clock run once for the whole pool."""

    def __init__(self) -> None:
        self.learners: dict[int, DDPGLearner] = {}
        self.who = np.zeros(0, np.int64)  # [rows] the snapshot id of each row of the next call

    def act(self, view: RedView, explore: bool = False) -> np.ndarray:
        out = np.zeros(view.obs.shape[:2], np.int64)
        for sid in np.unique(self.who):
            rows = np.flatnonzero(self.who == sid)
            part = RedView(view.obs[rows], view.state[rows], view.action_mask[rows], view.alive[rows])
            out[rows] = self.learners[int(sid)].act(part, explore=False)
        return out


class League:
    """The training arenas' blue team `fn(cfg, state, side)` (module docstring). It is called
    with every arena of one simulator, whose `enemy` it replaces (`install`)."""

    def __init__(self, cfg: TrainConfig, scripted: Callable, low_level: Any = None):
        assert cfg.league is not None
        self.cfg, self.lcfg, self.scripted, self.low_level = cfg, cfg.league, scripted, low_level
        self.kind: type[Collector] = collector_for(cfg.algo)
        self.pool: list[Snapshot] = []  # oldest first
        self.retired: dict[int, Snapshot] = {}  # left the pool, still flying an episode
        self.next_id = 0
        self.member: np.ndarray | None = None  # [E] SCRIPTED or a snapshot id
        self.drawn_for: np.ndarray | None = None  # [E] the episode `member` was drawn for
        self.router = Router()
        self.team = self.kind.snapshot_team(cfg, self.router, low_level)  # type: ignore[arg-type]  # acts like a learner
        self.fly = either_side(lambda env, st: self.team(env, st, 0), "snapshots")
        self.__name__ = "league"

    @classmethod
    def install(cls, cfg: TrainConfig, collector: Collector) -> League:
        """A league over the collector's scripted enemy, flying blue in its simulator."""
        league = cls(cfg, collector.swarm.enemy, collector.low_level)
        collector.swarm.enemy = league
        return league

    # ---- the pool ------------------------------------------------------------------------
    def add(self, env_steps: int, actor: dict[str, torch.Tensor]) -> None:
        """Freeze `actor` (the learner's state dict) into the pool."""
        self.pool.append(self._snapshot(self.next_id, env_steps, {k: v.detach().clone() for k, v in actor.items()}))
        self.next_id += 1
        if len(self.pool) > self.lcfg.max_snapshots:
            old = self.pool.pop(0)
            if self.member is not None and (self.member == old.id).any():
                self.retired[old.id] = old
            self._route()

    def _snapshot(self, sid: int, env_steps: int, actor: dict[str, torch.Tensor]) -> Snapshot:
        cfg = self.cfg
        options = self.kind.learner_options(cfg)
        learner = make_learner(
            cfg.algo, cfg.learner, cfg.env, cfg.seed, device="cpu", **options
        )  # flies beside the simulator
        learner.actor.load_state_dict(actor)
        learner.actor.requires_grad_(False)
        self.router.learners[sid] = learner
        return Snapshot(sid, env_steps, actor, learner)

    def _route(self) -> None:
        """The router knows the snapshots that fly (the pool and the retired still flying)."""
        self.router.learners = {s.id: s.learner for s in [*self.pool, *self.retired.values()]}

    def weights(self) -> np.ndarray:
        """[len(pool)] the snapshots' draw weights (uniform where every weight is zero)."""
        w = (1.0 - np.array([s.win_rate for s in self.pool])) ** self.lcfg.pfsp_power
        return w if w.sum() > 0 else np.ones(len(self.pool))

    # ---- the draws -----------------------------------------------------------------------
    def draw(self, state: SwarmState) -> np.ndarray:
        """[E] the member of each arena's current episode, drawn where an episode began."""
        if self.member is None or self.drawn_for is None:
            self.member = np.full(len(state.arena), SCRIPTED, np.int64)
            self.drawn_for = np.full(len(state.arena), -1, np.int64)
        new = np.flatnonzero(state.episode != self.drawn_for)
        if new.size:
            self.member[new] = self._choose(state.seed, state.arena[new], state.episode[new])
            self.drawn_for[new] = state.episode[new]
            if self.retired:
                self.retired = {i: s for i, s in self.retired.items() if (self.member == i).any()}
                self._route()
        return self.member

    def _choose(self, seed: int, arena: np.ndarray, episode: np.ndarray) -> np.ndarray:
        share = self.lcfg.scripted_share if self.pool else 1.0
        u = rng.uniform(seed, arena, episode, 0, 0, rng.LEAGUE)
        if share >= 1.0:
            return np.full(len(u), SCRIPTED, np.int64)
        w = self.weights()
        edges = np.cumsum(w)[:-1] / w.sum()
        k = np.searchsorted(edges, (u - share) / (1.0 - share), side="right")
        ids = np.array([s.id for s in self.pool], np.int64)
        return np.where(u < share, SCRIPTED, ids[np.minimum(k, len(ids) - 1)])

    def __call__(self, cfg: SwarmConfig, state: SwarmState, side: int) -> np.ndarray:
        member = self.draw(state)
        scripted = member == SCRIPTED
        if scripted.all():
            return np.asarray(self.scripted(cfg, state, side), np.int64)
        idx = np.flatnonzero(~scripted)
        self.router.who = member[idx]
        if idx.size == len(member):
            return np.asarray(self.fly(cfg, state, side), np.int64)
        out = np.zeros((len(member), cfg.n_per_team), np.int64)
        out[idx] = self.fly(cfg, select_arenas(state, idx), side)
        rest = np.flatnonzero(scripted)
        out[rest] = self.scripted(cfg, select_arenas(state, rest), side)
        return out

    # ---- outcomes --------------------------------------------------------------------------
    def observe(self, done: np.ndarray, outcome: np.ndarray) -> None:
        """Count the finished episodes (red's outcome, +1 a win) against the snapshots that flew them."""
        if self.member is None or not done.any():
            return
        decay = self.lcfg.win_memory
        for s in [*self.pool, *self.retired.values()]:
            mine = done & (self.member == s.id)
            c = int(mine.sum())
            if c:
                s.wins = decay**c * s.wins + int((mine & (outcome > 0)).sum())
                s.games = decay**c * s.games + c

    def metrics(self) -> dict[str, float]:
        """For the evaluation table: the pool's size and the learner's recent win rate against it."""
        rates = [s.win_rate for s in self.pool]
        return {
            "league_snapshots": float(len(self.pool)),
            "league_win_rate": float(np.mean(rates)) if rates else np.nan,
        }

    # ---- checkpoint ------------------------------------------------------------------------
    def state_dict(self) -> dict:
        def dump(s: Snapshot) -> dict:
            return {"id": s.id, "env_steps": s.env_steps, "actor": s.actor, "wins": s.wins, "games": s.games}

        def tensor(a: np.ndarray | None) -> torch.Tensor | None:
            return None if a is None else torch.from_numpy(a.copy())

        return {
            "pool": [dump(s) for s in self.pool],
            "retired": [dump(s) for s in self.retired.values()],
            "next_id": self.next_id,
            "memory": {k: tensor(v) for k, v in self.team.state_dict().items()},
            "member": tensor(self.member),
            "drawn_for": tensor(self.drawn_for),
        }

    def load_state_dict(self, d: dict) -> None:
        def load(e: dict) -> Snapshot:
            s = self._snapshot(int(e["id"]), int(e["env_steps"]), e["actor"])
            s.wins, s.games = float(e["wins"]), float(e["games"])
            return s

        def array(t: torch.Tensor | None) -> np.ndarray | None:
            return None if t is None else t.numpy().copy()

        self.pool = [load(e) for e in d["pool"]]
        self.retired = {int(e["id"]): load(e) for e in d["retired"]}
        self._route()
        self.next_id = int(d["next_id"])
        self.team.load_state_dict({k: array(v) for k, v in d["memory"].items()})
        self.member, self.drawn_for = array(d["member"]), array(d["drawn_for"])
