"""A league (issue 23; DESIGN.md section 10): the blue team of each training arena's episode is
either the scripted mix of `env.enemy` or a frozen snapshot of the learner itself.

    train --algo hmaddpg --opponents mix:heuristic+pursuit+flank --league    # TrainConfig.league

- Every `snapshot_every` environment steps the learner's actor is frozen and joins the pool
  (at most `max_snapshots`, the oldest leaves; an episode it is flying ends first).
- When an arena starts an episode it draws from its own stream (`rng.LEAGUE`, keyed by seed,
  arena and episode), one share per kind of member: the scripted mix with probability
  `scripted_share`, the learner's latest self (its current weights, greedy: self-play, issue
  34) with probability `latest_share`, a published policy (`published`, issue 34) with
  probability `published_share`, else a snapshot. Within the published members and within the
  snapshots a member has weight (1 - p)^pfsp_power, p the learner's recent win rate against it
  (prioritised fictitious self-play: the members it still loses to come back most); while
  the pool is empty the snapshots' share goes to the scripted mix. The draw depends on the
  run's own history only, so a run is deterministic.
- The snapshots and the latest self fly blue through the mirror (`env.mirror.either_side`)
  with the run's own greedy code path (`Collector.snapshot_team`), over the same low level, as
  one team: the mirror, the macro clock and the low level run once over all their arenas, and
  each arena's decision comes from the actor of the member it drew (`Router`; the latest self
  is the learner itself), so the hot path stays batched however large the pool; its memory
  (held macros, clocks; a recurrent learner's hidden states, one memory per member, `Memories`)
  is kept per arena. Snapshots live on the learner's device.
- A published member flies blue as cross-play flies it (`policy:<sha256>` through
  `pipeline.env.get_enemy`, which needs `pipeline.zoo` loaded: the train command and the
  stages load it), over its own low level, one batched call per member over the arenas that
  drew it (a loop over the few members, never over arenas).
- The pool (weights, win counts, memories), the published members' win counts and memories
  and each arena's draw are part of the run's checkpoint, so a league run resumes bit for bit
  like every run.

Before the first snapshot joins, a league run is the run against `env.enemy` alone (the same
scripted draws); the greedy evaluations stay against `env.enemy`, the fixed scripted mix.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Callable

import numpy as np
import torch

from pipeline.agents import Learner, make_learner
from pipeline.agents.memory import Memory
from pipeline.env import SwarmConfig, get_enemy, rng
from pipeline.env.mirror import either_side
from pipeline.env.observe import RedView, view_rows
from pipeline.env.state import SwarmState, select_arenas
from pipeline.training.collectors import Collector, collector_for
from pipeline.training.config import TrainConfig

SCRIPTED = -1
"""`League.member` of an arena whose episode the scripted mix flies."""
LATEST = -2
"""`League.member` of an arena whose episode the learner's latest self flies."""
PUBLISHED = -3
"""`League.member` of an arena whose episode published member k flies is PUBLISHED - k."""


class WinRecord:
    """The learner's decayed wins and games against one member (`wins`, `games`: a prior of
    half of one game), what PFSP weighs it by."""

    wins: float
    games: float

    @property
    def win_rate(self) -> float:
        return self.wins / self.games

    def count(self, mine: np.ndarray, outcome: np.ndarray, decay: float) -> None:
        """Count the finished episodes `mine` (red's outcome, +1 a win) it flew."""
        c = int(mine.sum())
        if c:
            self.wins = decay**c * self.wins + int((mine & (outcome > 0)).sum())
            self.games = decay**c * self.games + c


@dataclass
class Snapshot(WinRecord):
    """One frozen learner in the pool."""

    id: int
    env_steps: int  # when it joined
    actor: dict[str, torch.Tensor]
    learner: Learner = field(repr=False)  # holding `actor`, for its greedy `act`
    wins: float = 0.5
    games: float = 1.0


class Router:
    """Stands in for a learner in the team that flies every snapshot's arenas at once: each
    row of a view goes to the actor of the snapshot flying that arena (`who`, set per call),
    so the low level, the mirror and the macro clock run once for the whole pool. Recurrent
    members each keep their own hidden states per arena (`memory()`: a `Memories`)."""

    def __init__(self, recurrent: bool = False) -> None:
        self.learners: dict[int, Learner] = {}
        self.who = np.zeros(0, np.int64)  # [rows] the snapshot id of each row of the next call
        self.arena = np.zeros(0, np.int64)  # [rows] the arena id of each of those rows
        self.recurrent = recurrent

    def memory(self) -> Memories | None:
        """What the team that flies the router carries: each member's memory, or None."""
        return Memories() if self.recurrent else None

    def act(self, view: RedView, explore: bool = False, memory: Memories | None = None) -> np.ndarray:
        out = np.zeros(view.obs.shape[:2], np.int64)
        who = self.who
        if len(view.obs) != len(who):  # some of the rows (a recurrent high level's deciders): by arena
            assert view.arena is not None  # red_view names them
            order = np.argsort(self.arena, kind="stable")
            who = who[order[np.searchsorted(self.arena[order], view.arena)]]
        if memory is not None:
            memory.keep(self.learners)
        for sid in np.unique(who):
            rows = np.flatnonzero(who == sid)
            learner = self.learners[int(sid)]
            member = None if memory is None else memory.of(int(sid), learner)
            out[rows] = learner.act(view_rows(view, rows), explore=False, memory=member)
        return out


class Memories:
    """The hidden states of the recurrent members a `Router` flies, one `Memory` per member
    (a member's arenas change from episode to episode; its memory keys them), made as each
    member first flies and dropped once it has left the league."""

    def __init__(self) -> None:
        self.members: dict[int, Memory] = {}

    def of(self, sid: int, learner: Learner) -> Memory:
        if sid not in self.members:
            memory = learner.memory()
            assert memory is not None  # the router of a recurrent learner's league
            self.members[sid] = memory
        return self.members[sid]

    def keep(self, learners: dict[int, Learner]) -> None:
        """Drop the memories of members no longer flying."""
        self.members = {sid: m for sid, m in self.members.items() if sid in learners}

    def state_dict(self) -> dict:
        ids = sorted(self.members)
        return {"ids": torch.tensor(ids, dtype=torch.int64), "memories": [self.members[i].state_dict() for i in ids]}

    def load_state_dict(self, d: dict) -> None:
        self.members = {}
        for sid, state in zip(np.asarray(d["ids"]).tolist(), d["memories"]):
            memory = Memory(state["hidden"].shape[2], state["hidden"].shape[3])
            memory.load_state_dict(state)
            self.members[int(sid)] = memory


@dataclass
class Published(WinRecord):
    """One published policy in the league, flying blue with its own memory."""

    ref: str  # policy:<sha256>
    team: Callable = field(repr=False)  # fn(cfg, state, side), with state_dict where it holds macros
    wins: float = 0.5
    games: float = 1.0


def pfsp_weights(rates: list[float], power: float) -> np.ndarray:
    """(1 - p)^power per member (uniform where every weight is zero)."""
    w = (1.0 - np.array(rates)) ** power
    return w if w.sum() > 0 else np.ones(len(rates))


def pick(u: np.ndarray, weights: np.ndarray) -> np.ndarray:
    """The member index of each uniform `u` in [0, 1) under `weights`."""
    edges = np.cumsum(weights)[:-1] / weights.sum()
    return np.minimum(np.searchsorted(edges, u, side="right"), len(weights) - 1)


class League:
    """The training arenas' blue team `fn(cfg, state, side)` (module docstring). It is called
    with every arena of one simulator, whose `enemy` it replaces (`install`)."""

    def __init__(self, cfg: TrainConfig, scripted: Callable, low_level: Any = None, learner: Learner | None = None):
        """`learner`: the run's own, the latest self (needed where `latest_share` > 0)."""
        assert cfg.league is not None
        self.cfg, self.lcfg, self.scripted, self.low_level = cfg, cfg.league, scripted, low_level
        if self.lcfg.latest_share > 0 and learner is None:
            raise ValueError("a league with a latest_share flies the run's learner: pass it")
        self.learner = learner
        self.latest = [0.5, 1.0]  # the learner's decayed wins and games against its latest self
        self.published = [Published(ref, get_enemy(ref, cfg.env)) for ref in self.lcfg.members()]
        self.kind: type[Collector] = collector_for(cfg.algo)
        self.pool: list[Snapshot] = []  # oldest first
        self.retired: dict[int, Snapshot] = {}  # left the pool, still flying an episode
        self.next_id = 0
        self.member: np.ndarray | None = None  # [E] SCRIPTED or a snapshot id
        self.drawn_for: np.ndarray | None = None  # [E] the episode `member` was drawn for
        self.router = Router(recurrent=cfg.ppo is not None and cfg.ppo.recurrent)
        self._route()
        self.team = self.kind.snapshot_team(cfg, self.router, low_level)  # type: ignore[arg-type]  # acts like a learner
        self.fly = either_side(lambda env, st: self.team(env, st, 0), "snapshots")
        self.__name__ = "league"

    @classmethod
    def install(cls, cfg: TrainConfig, collector: Collector, learner: Learner) -> League:
        """A league over the collector's scripted enemy, flying blue in its simulator."""
        league = cls(cfg, collector.swarm.enemy, collector.low_level, learner)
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
        learner = make_learner(cfg.algo, cfg.learner_config, cfg.env, cfg.seed, **options)  # the learner's device
        learner.actor.load_state_dict(actor)
        learner.actor.requires_grad_(False)
        self.router.learners[sid] = learner
        return Snapshot(sid, env_steps, actor, learner)

    def _route(self) -> None:
        """The router knows the members that fly (the pool, the retired still flying, the latest self)."""
        self.router.learners = {s.id: s.learner for s in [*self.pool, *self.retired.values()]}
        if self.learner is not None:
            self.router.learners[LATEST] = self.learner

    def weights(self) -> np.ndarray:
        """[len(pool)] the snapshots' draw weights (uniform where every weight is zero)."""
        return pfsp_weights([s.win_rate for s in self.pool], self.lcfg.pfsp_power)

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
        """[0, share) the scripted mix, then `latest_share` the latest self, then
        `published_share` the published members by PFSP weight, the rest the snapshots by PFSP
        weight (with latest and published shares 0: the draws of the published league runs)."""
        latest, published = self.lcfg.latest_share, self.lcfg.published_share
        share = self.lcfg.scripted_share if self.pool else 1.0 - latest - published
        u = rng.uniform(seed, arena, episode, 0, 0, rng.LEAGUE)
        if share >= 1.0:
            return np.full(len(u), SCRIPTED, np.int64)
        out = np.where(u < share + latest, LATEST, SCRIPTED)
        low = share + latest
        if published > 0:
            w = pfsp_weights([p.win_rate for p in self.published], self.lcfg.pfsp_power)
            k = pick(np.clip((u - low) / published, 0.0, 1.0), w)
            out = np.where((u >= low) & (u < low + published), PUBLISHED - k, out)
            low = low + published
        if self.pool and low < 1.0:
            k = pick((u - low) / (1.0 - low), self.weights())
            ids = np.array([s.id for s in self.pool], np.int64)
            out = np.where(u < low, out, ids[k])
        return np.where(u < share, SCRIPTED, out)

    def __call__(self, cfg: SwarmConfig, state: SwarmState, side: int) -> np.ndarray:
        """Each team flies the arenas that drew it: the scripted mix, each published member,
        and the learner's own (snapshots and latest self) through the router at once."""
        member = self.draw(state)
        teams: list[tuple[np.ndarray, Callable]] = [(member == SCRIPTED, self.scripted)]
        teams += [(member == PUBLISHED - k, p.team) for k, p in enumerate(self.published)]
        own = (member >= 0) | (member == LATEST)
        self.router.who, self.router.arena = member[own], state.arena[own]
        teams.append((own, self.fly))
        out = np.zeros((len(member), cfg.n_per_team), np.int64)
        for mask, team in teams:
            if mask.all():
                return np.asarray(team(cfg, state, side), np.int64)
            if mask.any():
                idx = np.flatnonzero(mask)
                out[idx] = team(cfg, select_arenas(state, idx), side)
        return out

    # ---- outcomes --------------------------------------------------------------------------
    def observe(self, done: np.ndarray, outcome: np.ndarray) -> None:
        """Count the finished episodes (red's outcome, +1 a win) against the snapshots that flew them."""
        if self.member is None or not done.any():
            return
        decay = self.lcfg.win_memory
        mine = done & (self.member == LATEST)
        if mine.any():
            c = int(mine.sum())
            self.latest = [decay**c * self.latest[0] + int((mine & (outcome > 0)).sum()), decay**c * self.latest[1] + c]
        for s in [*self.pool, *self.retired.values()]:
            s.count(done & (self.member == s.id), outcome, decay)
        for k, p in enumerate(self.published):
            p.count(done & (self.member == PUBLISHED - k), outcome, decay)

    def metrics(self) -> dict[str, float]:
        """For the evaluation table: the pool's size and the learner's recent win rate against it."""
        rates = [s.win_rate for s in self.pool]
        latest = {"league_latest_win_rate": self.latest[0] / self.latest[1]} if self.lcfg.latest_share > 0 else {}
        published = (
            {"league_published_win_rate": float(np.mean([p.win_rate for p in self.published]))}
            if self.lcfg.published_share > 0
            else {}
        )
        return {
            "league_snapshots": float(len(self.pool)),
            "league_win_rate": float(np.mean(rates)) if rates else np.nan,
            **latest,
            **published,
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
            "memory": _convert(self.team.state_dict(), to_tensor=True),
            "member": tensor(self.member),
            "drawn_for": tensor(self.drawn_for),
            "latest": list(self.latest),
            **({"published": [self._dump_published(p) for p in self.published]} if self.published else {}),
        }

    @staticmethod
    def _dump_published(p: Published) -> dict:
        memory = p.team.state_dict() if hasattr(p.team, "state_dict") else {}
        return {"ref": p.ref, "wins": p.wins, "games": p.games, "memory": _convert(memory, to_tensor=True)}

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
        self.team.load_state_dict(_convert(d["memory"], to_tensor=False))
        self.member, self.drawn_for = array(d["member"]), array(d["drawn_for"])
        self.latest = list(d.get("latest", [0.5, 1.0]))  # checkpoints before self-play have none
        for p, e in zip(self.published, d.get("published", [])):
            if e["ref"] != p.ref:
                raise ValueError(f"checkpoint's published member {e['ref']} is not the config's {p.ref}")
            p.wins, p.games = float(e["wins"]), float(e["games"])
            if hasattr(p.team, "load_state_dict"):
                p.team.load_state_dict(_convert(e["memory"], to_tensor=False))


def _convert(memory: Any, to_tensor: bool) -> Any:
    """A team's memory (nested dicts and lists of arrays) with its arrays as tensors, for the
    checkpoint (loaded weights_only), or back."""
    if isinstance(memory, dict):
        return {k: _convert(v, to_tensor) for k, v in memory.items()}
    if isinstance(memory, list):
        return [_convert(v, to_tensor) for v in memory]
    if to_tensor and isinstance(memory, np.ndarray):
        return torch.from_numpy(memory.copy())
    if not to_tensor and isinstance(memory, torch.Tensor):
        return memory.numpy().copy()
    return memory
