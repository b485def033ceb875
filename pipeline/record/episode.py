"""One episode as arrays, its Rerun recording, and training curves (DESIGN.md section 8).

`play_episode` runs a red policy against the configured blue team and keeps, per frame, the
snapshot arrays of both teams and, per step, the events of the transition. `write_recording`
turns that trace into an `.rrd` file with one columnar send per entity; `write_curves` does
the same for a table of training metrics.

Every episode recording carries its own blueprint (`episode_blueprint`), so the viewer, native
or web, opens it in one layout: the arena large on the left, the outcome, the alive counts and
the event log beside it. Its ids derive from the recording id, and it holds no wall-clock time.

Frame t of a trace is the arena after t steps (t = 0 .. length), so every per-frame entity
has length + 1 rows on the `step` timeline; the events of step k (frame k-1 -> k) and the
labels chosen in frame k are shown at step k.
"""

from __future__ import annotations

import hashlib
import json
import os
import re
import uuid
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Callable, Iterator, Sequence

import numpy as np
import numpy.typing as npt
import pandas as pd
import rerun as rr
import rerun.blueprint as rrb
import rerun_bindings as bindings
from rerun.error_utils import catch_and_log_exceptions

from pipeline.core.errors import UserError
from pipeline.core.io import timing_columns
from pipeline.env import ACTION_NAMES, ENEMY_POLICIES, RedView, StepOut, SwarmBatch, SwarmConfig, get_enemy, rollout
from pipeline.env.dynamics import Transition
from pipeline.env.state import SwarmState

Policy = Callable[[RedView, SwarmState], np.ndarray]
LabelsFn = Callable[[RedView, SwarmState], Sequence[str]]

TEAMS = ("red", "blue")
STEP = "step"
ENV_STEPS = "env_steps"

# Entity paths. Everything drawn in the arena lives under `arena/` so that the viewer puts it
# in one 2D view; per-team kinds are f"arena/{team}/{kind}".
TEAM_KINDS = ("uavs", "headings", "sectors", "detection")
BOUNDS = "arena/bounds"
OBSTACLES = "arena/obstacles"
KILLS = "arena/events/kills"
CRASHES = "arena/events/crashes"
EVENT_LOG = "events"
OUTCOME = "outcome"
CONFIG = "config"
LABELS = "labels"  # one TextLog per red agent: f"labels/red_{i}"
ALIVE = "stats/alive"  # f"stats/alive/{team}" scalars

COLORS = {"red": (220, 50, 47), "blue": (38, 110, 220)}
SECTOR_COLORS = {"red": (220, 50, 47, 140), "blue": (38, 110, 220, 140)}
DETECT_COLORS = {"red": (220, 50, 47, 50), "blue": (38, 110, 220, 50)}
DEAD = (130, 130, 130)
OBSTACLE_COLOR = (90, 90, 90)

UAV_RADIUS_DRAWN = 45.0  # m: the true 10 m would be invisible in an 8 km arena
HEADING_SECONDS = 10.0  # an arrow shows 10 s of flight, so its length shows the speed
ARC_POINTS = 13  # points on a sector's arc


def team_path(team: str, kind: str) -> str:
    return f"arena/{team}/{kind}"


def label_path(agent: int) -> str:
    return f"{LABELS}/red_{agent}"


# Labels drawn in the arena: only the red agents' (name and current label: the macro, for the
# hierarchy). Blue names, obstacle names and the kill/crash texts stay in the data (hovering a
# point shows them) and in the event log; drawn, they would pile up in an 8 km arena.
SHOWN_LABELS = {
    team_path("red", "uavs"): True,
    team_path("blue", "uavs"): False,
    OBSTACLES: False,
    KILLS: False,
    CRASHES: False,
}


# ---- the episode ------------------------------------------------------------------------


@dataclass(frozen=True)
class EpisodeTrace:
    """One episode of arena `arena`, both teams, red first (M = 2n UAVs, F = length + 1)."""

    policy: str
    seed: int
    arena: int
    n: int
    pos: np.ndarray  # [F, M, 2] f64 m
    heading: np.ndarray  # [F, M] rad
    speed: np.ndarray  # [F, M] m/s
    alive: np.ndarray  # [F, M] bool
    ammo: np.ndarray  # [F, M] i32
    obstacles: np.ndarray  # [K, 3] x, y, radius
    actions: np.ndarray  # [L, n] red primitive actions
    fired: np.ndarray  # [L, M] bool, events of step k+1 in row k
    hit: np.ndarray  # [L, M] bool
    shot_down: np.ndarray  # [L, M] bool
    crashed: np.ndarray  # [L, M] bool
    target: np.ndarray  # [L, M] i64, whom a hitting shooter destroyed, -1 otherwise
    labels: tuple[tuple[str, ...], ...]  # [L][n] per red agent, chosen in frame k
    outcome: int  # +1 red win, 0 draw, -1 red loss
    red_lost: int
    blue_lost: int

    @property
    def length(self) -> int:
        return len(self.actions)

    def name(self, team: str, i: int) -> str:
        """UAV i's display name; blue indices count from 0 within the team."""
        return f"{team}_{i}"

    def uav_name(self, m: int) -> str:
        return self.name("red", m) if m < self.n else self.name("blue", m - self.n)


def play_episode(
    cfg: SwarmConfig, policy: Policy, seed: int, arena: int = 0, labels_fn: LabelsFn | None = None
) -> EpisodeTrace:
    """Run episode 0 of arena `arena` under `seed` with `policy(view, state) -> [1, n]` flying
    red. `labels_fn(view, state)` names each red agent's current macro; without it the label is
    the primitive action the agent took."""
    sim = SwarmBatch(cfg, num_envs=1, seed=seed, autoreset=False, first_arena=arena)
    tracer = _Tracer(sim, policy, labels_fn)
    rollout.play(sim, tracer.act, tracer.record)
    end = sim.state
    assert end is not None and tracer.last is not None  # played to the end, a step at least
    frames, steps, tr = tracer.frames + [_frame(end)], tracer.steps, tracer.last

    def stack(key: str, rows: list[dict]) -> np.ndarray:
        return np.stack([r[key] for r in rows])

    return EpisodeTrace(
        policy=getattr(policy, "__name__", "policy"),
        seed=int(seed),
        arena=int(arena),
        n=cfg.n_per_team,
        pos=stack("pos", frames),
        heading=stack("heading", frames),
        speed=stack("speed", frames),
        alive=stack("alive", frames),
        ammo=stack("ammo", frames),
        obstacles=end.obstacles[0].copy(),
        actions=stack("actions", steps),
        fired=stack("fired", steps),
        hit=stack("hit", steps),
        shot_down=stack("shot_down", steps),
        crashed=stack("crashed", steps),
        target=stack("target", steps),
        labels=tuple(tracer.labels),
        outcome=int(tr.outcome[0]),
        red_lost=int(tr.red_lost[0]),
        blue_lost=int(tr.blue_lost[0]),
    )


class _Tracer:
    """What `play_episode` keeps of arena 0 while `rollout.play` steps it: the frame each step
    starts from, the step's events, and the labels chosen for it."""

    def __init__(self, sim: SwarmBatch, policy: Policy, labels_fn: LabelsFn | None):
        self.sim, self.policy, self.labels_fn = sim, policy, labels_fn
        self.frames: list[dict] = []
        self.steps: list[dict] = []
        self.labels: list[tuple[str, ...]] = []
        self.last: Transition | None = None

    def act(self, view: RedView) -> np.ndarray:
        before = self.sim.state
        assert before is not None  # play resets the batch before its first decision
        n = self.sim.cfg.n_per_team
        self.chosen = _check_labels(self.labels_fn(view, before), n) if self.labels_fn is not None else None
        self.view, self.before, self.actions = view, before, np.asarray(self.policy(view, before))
        self.frames.append(_frame(before))
        return self.actions

    def record(self, out: StepOut) -> None:
        """The step just taken (the simulator accepted the actions)."""
        self.steps.append(_events(out.transition, self.before, self.actions[0]))
        self.labels.append(self.chosen or _action_labels(self.actions[0], self.view.alive[0]))
        self.last = out.transition


def _frame(state: SwarmState) -> dict[str, np.ndarray]:
    return {key: getattr(state, key)[0].copy() for key in ("pos", "heading", "speed", "alive", "ammo")}


def _events(tr, before: SwarmState, actions: np.ndarray) -> dict[str, np.ndarray]:
    """Step events of arena 0."""
    return {
        "actions": actions.astype(np.int64),
        "fired": tr.fired[0].copy(),
        "hit": tr.hit[0].copy(),
        "shot_down": tr.shot_down[0].copy(),
        "crashed": tr.crashed[0].copy(),
        "target": tr.target[0].astype(np.int64),
    }


def _check_labels(labels: Sequence[str], n: int) -> tuple[str, ...]:
    labels = tuple(labels)
    if len(labels) != n or not all(isinstance(s, str) for s in labels):
        raise ValueError(f"labels_fn must return {n} strings, one per red agent, got {labels!r}")
    return labels


def _action_labels(actions: np.ndarray, alive: np.ndarray) -> tuple[str, ...]:
    return tuple(ACTION_NAMES[a] if ok else "" for a, ok in zip(actions, alive))


# ---- ready policies ---------------------------------------------------------------------


def scripted_policy(cfg: SwarmConfig, name: str) -> Policy:
    """A registered team policy (`pipeline.env.policies`) flying red."""
    team = get_enemy(name)

    def act(view: RedView, state: SwarmState) -> np.ndarray:
        return team(cfg, state, 0)

    act.__name__ = name
    return act


def random_policy(seed: int = 0) -> Policy:
    """Uniform over each agent's available actions, from its own seeded generator."""
    rng = np.random.default_rng(seed)

    def act(view: RedView, state: SwarmState) -> np.ndarray:
        # argmax of uniform noise over the available entries is a uniform pick among them.
        noise = rng.random(view.action_mask.shape) + 1e-9
        return np.argmax(noise * view.action_mask, axis=-1)

    act.__name__ = "random"
    return act


def policy_names() -> list[str]:
    """What `make_policy` accepts: every registered team policy, and the masked random one."""
    return sorted(set(ENEMY_POLICIES) | {"random"})


def make_policy(cfg: SwarmConfig, name: str, seed: int = 0) -> Policy:
    # "random" is the masked uniform policy here, not the registry's unmasked one: a red team
    # that wastes shots on nothing records nothing worth watching.
    return random_policy(seed) if name == "random" else scripted_policy(cfg, name)


# ---- writing .rrd files -----------------------------------------------------------------


def default_recording_id(cfg: SwarmConfig, trace: EpisodeTrace) -> str:
    """Same scenario, seed, arena and policy -> the same id, so rewrites compare equal."""
    key = json.dumps(
        {"cfg": cfg.to_dict(), "seed": trace.seed, "arena": trace.arena, "policy": trace.policy}, sort_keys=True
    )
    return str(uuid.uuid5(uuid.NAMESPACE_URL, "h_maddpg/episode/" + key))


def write_recording(
    trace: EpisodeTrace,
    cfg: SwarmConfig,
    path: str | os.PathLike,
    recording_id: str | None = None,
    application_id: str = "h_maddpg",
    detection: bool = True,
) -> Path:
    """Write the episode to `path` atomically; returns the path."""
    if trace.n != cfg.n_per_team:
        raise ValueError(f"trace has {trace.n} UAVs per team, cfg {cfg.n_per_team}")
    rid = recording_id or default_recording_id(cfg, trace)
    with _atomic_rrd(path, application_id, rid) as rec:
        _send_blueprint(rec, application_id, episode_blueprint(cfg, rid))
        obstacles = " obstacles" if cfg.obstacles else ""
        rec.send_recording_name(f"{trace.policy} {trace.n}v{trace.n}{obstacles} seed {trace.seed} arena {trace.arena}")
        _send_static(rec, cfg, trace)
        for team in TEAMS:
            _send_team(rec, cfg, trace, team, detection)
        _send_events(rec, trace)
        _send_labels(rec, trace)
        _send_outcome(rec, cfg, trace)
    return Path(path)


@contextmanager
def _atomic_rrd(path: str | os.PathLike, application_id: str, recording_id: str) -> Iterator:
    """A recording stream saving to a temporary file beside `path`, renamed onto `path` only
    once everything is written and the footer is out; on error nothing is left behind."""

    path = _writable_target(Path(path))
    tmp = path.with_name(f".{path.name}.{uuid.uuid4().hex}.tmp")
    # send_properties would stamp the wall-clock start time; log_time likewise. Without them
    # the same data gives files that `rerun rrd compare` accepts as equal.
    rec = rr.RecordingStream(application_id, recording_id=recording_id, send_properties=False)
    rec.set_log_time_enabled(False)
    rec.set_log_tick_enabled(False)
    try:
        try:
            rec.save(tmp)
        except RuntimeError as err:  # rerun's own "Failed to create file: ..."
            raise UserError(f"cannot write {path}: {err}") from None
        # Strict: rerun otherwise turns misuse into a warning and writes a partial file.
        with catch_and_log_exceptions(context="write .rrd", strict=True):
            yield rec
        rec.flush()
        rec.disconnect()  # closes the file and writes its footer
        os.replace(tmp, path)
    except BaseException:
        rec.disconnect()
        tmp.unlink(missing_ok=True)
        raise


# ---- the blueprint ----------------------------------------------------------------------


def episode_blueprint(cfg: SwarmConfig, recording_id: str):
    """The layout an episode recording opens in (the viewer shows its last frame):

        +----------------------------+------------------------------+
        |                            | outcome (TextDocument)       |
        |  arena (Spatial2D): all of +------------------------------+
        |  arena/, both teams,       | alive (TimeSeries: red, blue)|
        |  obstacles, kills, crashes;+------------------------------+
        |  bounds: the arena square  | [events] [labels] [config]   |
        |                            |  tabs: TextLog, TextLog, Doc |
        +----------------------------+------------------------------+
        | time panel, simplified (step)                             |

    Two thirds of the width go to the arena; the blueprint and selection panels start
    collapsed; no view is added automatically. Every view and container id is derived from
    `recording_id` (rerun would draw random ones), so a rewrite carries the same blueprint."""

    h = cfg.arena_half * 1.03  # a margin, so the UAVs on the border stay whole
    n = cfg.n_per_team
    arena = rrb.Spatial2DView(
        name="arena",
        origin="/arena",
        contents="$origin/**",
        visual_bounds=rrb.VisualBounds2D(x_range=[-h, h], y_range=[-h, h]),
    )
    outcome = rrb.TextDocumentView(name="outcome", origin=f"/{OUTCOME}")
    alive = rrb.TimeSeriesView(
        name="alive",
        origin=f"/{ALIVE}",
        axis_y=rrb.ScalarAxis(range=[0.0, n + 0.5]),
        plot_legend=rrb.PlotLegend(rrb.Corner2D.LeftBottom),
    )
    # The event log is one entity: its path column would only take room from the text.
    events = rrb.TextLogView(
        name="events",
        origin=f"/{EVENT_LOG}",
        columns=rrb.TextLogColumns(
            text_log_columns=[
                rrb.components.TextLogColumn("entitypath", visible=False),
                rrb.components.TextLogColumn("loglevel"),
                rrb.components.TextLogColumn("body"),
            ]
        ),
    )
    labels = rrb.TextLogView(name="labels", origin=f"/{LABELS}")
    config = rrb.TextDocumentView(name="config", origin=f"/{CONFIG}")
    logs = rrb.Tabs(events, labels, config, active_tab=0, name="log")
    side = rrb.Vertical(outcome, alive, logs, row_shares=[1.2, 1.3, 2.0], name="summary")
    root = rrb.Horizontal(arena, side, column_shares=[2.0, 1.0], name="episode")
    parts: dict[str, rrb.View | rrb.Container] = {
        "arena": arena,
        "outcome": outcome,
        "alive": alive,
        "events": events,
        "labels": labels,
        "config": config,
        "logs": logs,
        "side": side,
        "root": root,
    }
    for role, part in parts.items():
        part.id = _blueprint_uuid(recording_id, role)
    return rrb.Blueprint(
        root,
        rrb.BlueprintPanel(state="collapsed"),
        rrb.SelectionPanel(state="collapsed"),
        rrb.TimePanel(state="collapsed", timeline=STEP),
        auto_layout=False,
        auto_views=False,
    )


def _blueprint_uuid(recording_id: str, role: str) -> uuid.UUID:
    return uuid.uuid5(uuid.NAMESPACE_URL, f"h_maddpg/blueprint/{recording_id}/{role}")


def _send_blueprint(rec, application_id: str, blueprint, make_active: bool = True) -> None:
    """`blueprint` into the recording's file, made active and default for `application_id`.

    Like `rec.send_blueprint`, less its wall clock: rerun's own blueprint stream stamps every
    row with `log_time`, so this one is built by hand with log time and log tick off. (Rerun
    still names the blueprint store with a random id of its own, which `rerun rrd compare`
    does not look at; see `read.blueprint_rows`.)"""

    stream = rr.RecordingStream._from_native(
        bindings.new_blueprint(
            application_id=application_id, make_default=False, make_thread_default=False, default_enabled=True
        )
    )
    stream.set_log_time_enabled(False)
    stream.set_log_tick_enabled(False)
    stream.set_time("blueprint", sequence=0)
    blueprint._log_to_stream(stream)
    storage = stream.memory_recording().storage
    bindings.send_blueprint(storage, make_active, True, recording=rec.to_native())


def _writable_target(path: Path) -> Path:
    """`path`, its folder made; a path that cannot be an .rrd file is a UserError naming it."""
    if path.is_dir():
        raise UserError(f"cannot write {path}: it is a directory, not an .rrd file")
    blocking = next((p for p in path.parents if p.exists() and not p.is_dir()), None)
    if blocking is not None:
        raise UserError(f"cannot write {path}: {blocking} is a file, not a directory")
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
    except OSError as err:
        raise UserError(f"cannot write {path}: cannot make {path.parent}: {err.strerror or err}") from None
    return path


def _steps(count: int, start: int = 0):
    return [rr.TimeColumn(STEP, sequence=np.arange(start, start + count))]


def _screen(xy: npt.ArrayLike) -> np.ndarray:
    """Arena (y up) to Rerun's 2D view, which draws y down and cannot be told otherwise
    (rerun issue #1387): flip y, so left turns look like left turns."""
    return np.asarray(xy, np.float64) * np.array([1.0, -1.0])


def _rgba(color, count: int) -> np.ndarray:
    c = np.array(color + (255,) * (4 - len(color)), np.uint8)
    return np.broadcast_to(c, (count, 4))


def _send_static(rec, cfg: SwarmConfig, trace: EpisodeTrace) -> None:
    h = cfg.arena_half
    square = _screen([[-h, -h], [h, -h], [h, h], [-h, h], [-h, -h]])
    rec.send_columns(
        BOUNDS, [], rr.LineStrips2D.columns(strips=[square], colors=_rgba(OBSTACLE_COLOR, 1)).partition([1])
    )
    k = len(trace.obstacles)
    if k:
        r = trace.obstacles[:, 2]
        rec.send_columns(
            OBSTACLES,
            [],
            rr.Ellipses2D.columns(
                centers=_screen(trace.obstacles[:, :2]),
                half_sizes=np.stack([r, r], 1),
                colors=_rgba(OBSTACLE_COLOR, k),
                line_radii=np.full(k, 8.0),
                labels=[f"obstacle_{i}" for i in range(k)],
            ).partition([k]),
        )
        _show_labels(rec, OBSTACLES, rr.Ellipses2D)
    text = "```json\n" + json.dumps(cfg.to_dict(), indent=1, sort_keys=True) + "\n```"
    rec.send_columns(CONFIG, [], rr.TextDocument.columns(text=[text], media_type=["text/markdown"]).partition([1]))


def _send_team(rec, cfg: SwarmConfig, trace: EpisodeTrace, team: str, detection: bool) -> None:
    n = trace.n
    own = slice(0, n) if team == "red" else slice(n, 2 * n)
    pos, alive = trace.pos[:, own], trace.alive[:, own]
    frames = len(pos)
    colors = np.where(alive[..., None], _rgba(COLORS[team], 1), _rgba(DEAD, 1))
    rec.send_columns(
        team_path(team, "uavs"),
        _steps(frames),
        rr.Points2D.columns(
            positions=_screen(pos.reshape(-1, 2)),
            colors=colors.reshape(-1, 4),
            radii=np.where(alive, UAV_RADIUS_DRAWN, UAV_RADIUS_DRAWN * 0.6).reshape(-1),
            labels=_point_labels(trace, team),
        ).partition(np.full(frames, n)),
    )
    _show_labels(rec, team_path(team, "uavs"), rr.Points2D)
    # Headings, sectors and detection ranges only for the UAVs still flying: a ragged batch
    # per frame, with an empty batch once the whole team is down.
    per_frame = alive.sum(1)
    p, h = pos[alive], trace.heading[:, own][alive]
    v = trace.speed[:, own][alive] * HEADING_SECONDS
    a = len(p)
    rec.send_columns(
        team_path(team, "headings"),
        _steps(frames),
        rr.Arrows2D.columns(
            origins=_screen(p),
            vectors=_screen(np.stack([v * np.cos(h), v * np.sin(h)], 1)),
            colors=_rgba(COLORS[team], a),
            radii=np.full(a, 12.0),
        ).partition(per_frame),
    )
    rec.send_columns(
        team_path(team, "sectors"),
        _steps(frames),
        rr.LineStrips2D.columns(
            strips=_screen(_wedges(p, h, cfg.attack_range, cfg.half_beta)),
            colors=_rgba(SECTOR_COLORS[team], a),
            radii=np.full(a, 5.0),
        ).partition(per_frame),
    )
    if detection:
        d = np.full((a, 2), cfg.detect_range)
        rec.send_columns(
            team_path(team, "detection"),
            _steps(frames),
            rr.Ellipses2D.columns(
                centers=_screen(p), half_sizes=d, colors=_rgba(DETECT_COLORS[team], a), line_radii=np.full(a, 4.0)
            ).partition(per_frame),
        )
    rec.send_columns(f"{ALIVE}/{team}", _steps(frames), rr.Scalars.columns(scalars=per_frame.astype(np.float64)))
    rec.log(
        f"{ALIVE}/{team}", rr.SeriesLines(colors=[COLORS[team]], names=[f"{team} alive"], widths=[2.0]), static=True
    )


def _show_labels(rec, path: str, archetype) -> None:
    """Whether the viewer draws `path`'s labels (SHOWN_LABELS), as a static component."""
    rec.log(path, archetype.from_fields(show_labels=SHOWN_LABELS[path]), static=True)


def _wedges(pos: np.ndarray, heading: np.ndarray, radius: float, half_angle: float) -> np.ndarray:
    """[A, ARC_POINTS + 2, 2] closed outlines of attack sectors: apex, arc, apex."""
    ang = heading[:, None] + np.linspace(-half_angle, half_angle, ARC_POINTS)[None, :]
    arc = pos[:, None, :] + radius * np.stack([np.cos(ang), np.sin(ang)], -1)
    apex = pos[:, None, :]
    return np.concatenate([apex, arc, apex], axis=1)


def _point_labels(trace: EpisodeTrace, team: str) -> list[str]:
    """F * n labels: red shows each agent's label of that frame (the last one repeated in the
    final frame, where nothing is chosen), blue only its name; a UAV that is down has none
    (its kill or crash marker names it), so the wreckage does not bury the live labels."""
    frames = len(trace.pos)
    out = []
    for t in range(frames):
        for i in range(trace.n):
            name = trace.name(team, i)
            chosen = trace.labels[min(t, trace.length - 1)][i] if team == "red" else ""
            alive = trace.alive[t, i if team == "red" else trace.n + i]
            out.append("" if not alive else f"{name} {chosen}" if chosen else name)
    return out


def _send_events(rec, trace: EpisodeTrace) -> None:
    """Kills and crashes as markers at the victims' positions and as one text line each,
    followed by the outcome line."""
    lines: list[tuple[int, str, str]] = []  # (step, level, text)
    for kind, path, mask in (("kill", KILLS, trace.shot_down), ("crash", CRASHES, trace.crashed)):
        rows, victims = np.nonzero(mask)  # sorted by step
        if len(rows):
            events = list(zip(rows.tolist(), victims.tolist()))
            _send_markers(
                rec,
                trace,
                path,
                rows + 1,
                victims,
                [_event_text(trace, kind, k, m, short=True) for k, m in events],
            )
            lines += [(k + 1, "WARN" if m < trace.n else "INFO", _event_text(trace, kind, k, m)) for k, m in events]
    lines.append((trace.length, "INFO", _outcome_text(trace)))
    lines.sort(key=lambda line: line[0])
    rec.send_columns(
        EVENT_LOG,
        [rr.TimeColumn(STEP, sequence=[s for s, _, _ in lines])],
        rr.TextLog.columns(text=[t for _, _, t in lines], level=[lv for _, lv, _ in lines]),
    )


def _send_markers(
    rec, trace: EpisodeTrace, path: str, steps: np.ndarray, victims: np.ndarray, labels: list[str]
) -> None:
    """Cumulative markers: each event step shows every site so far, because the viewer shows
    the latest row of an entity, not the union of its rows."""
    event_steps = np.unique(steps)
    counts = np.searchsorted(steps, event_steps, side="right")
    sites = np.concatenate([np.arange(c) for c in counts])
    colors = np.array([COLORS["red" if m < trace.n else "blue"] for m in victims[sites]], np.uint8)
    rec.send_columns(
        path,
        [rr.TimeColumn(STEP, sequence=event_steps)],
        rr.Points2D.columns(
            positions=_screen(trace.pos[steps[sites], victims[sites]]),
            colors=colors,
            radii=np.full(len(sites), 70.0),
            labels=[labels[i] for i in sites],
        ).partition(counts),
    )
    _show_labels(rec, path, rr.Points2D)


def _event_text(trace: EpisodeTrace, kind: str, row: int, victim: int, short: bool = False) -> str:
    step, name = row + 1, trace.uav_name(victim)
    if kind == "crash":
        return f"{name} crashed t={step}" if short else f"step {step}: {name} crashed into an obstacle"
    by = ", ".join(trace.uav_name(s) for s in np.flatnonzero(trace.target[row] == victim).tolist()) or "?"
    return f"{name} shot by {by} t={step}" if short else f"step {step}: {by} shot down {name}"


def _outcome_text(trace: EpisodeTrace) -> str:
    verdict = {1: "red wins", 0: "draw", -1: "blue wins"}[trace.outcome]
    return f"step {trace.length}: {verdict} (red lost {trace.red_lost}, blue lost {trace.blue_lost})"


def _send_labels(rec, trace: EpisodeTrace) -> None:
    """Each red agent's label as a text log, one line whenever it changes."""
    for i in range(trace.n):
        steps, text, prev = [], [], None
        for t, chosen in enumerate(row[i] for row in trace.labels):
            if chosen != prev and chosen:
                steps.append(t)
                text.append(chosen)
            prev = chosen
        if steps:
            rec.send_columns(label_path(i), [rr.TimeColumn(STEP, sequence=steps)], rr.TextLog.columns(text=text))


def _send_outcome(rec, cfg: SwarmConfig, trace: EpisodeTrace) -> None:
    n = trace.n
    doc = "\n".join(
        [
            f"## {_outcome_text(trace).split(': ', 1)[1]}",
            "",
            f"- policy `{trace.policy}` vs enemy `{cfg.enemy}`, {n}v{n}, obstacles {'on' if cfg.obstacles else 'off'}",
            f"- seed {trace.seed}, arena {trace.arena}, {trace.length} steps",
            f"- shots: red {int(trace.fired[:, :n].sum())} ({int(trace.hit[:, :n].sum())} hits), "
            f"blue {int(trace.fired[:, n:].sum())} ({int(trace.hit[:, n:].sum())} hits)",
            f"- crashes: red {int(trace.crashed[:, :n].sum())}, blue {int(trace.crashed[:, n:].sum())}",
        ]
    )
    rec.send_columns(
        OUTCOME, _steps(1, start=trace.length), rr.TextDocument.columns(text=[doc], media_type=["text/markdown"])
    )


# ---- training curves --------------------------------------------------------------------


def write_curves(
    table,
    path: str | os.PathLike,
    recording_id: str | None = None,
    application_id: str = "h_maddpg",
    x: str = ENV_STEPS,
    group_by: str | Sequence[str] | None = None,
    prefix: str = "curves",
) -> Path:
    """Every numeric column of `table` (a DataFrame) as scalars on the `x` timeline, one entity
    per metric (and per group of `group_by`): f"{prefix}/[{col}_{value}/...]{metric}". A
    metric's missing values (NaN) are left out, so metrics logged at different rates mix.

    Timing columns (`timing_columns`: wall_time_s, update_time_s, ...) are left out, of the
    recording and of its id: they differ between two runs of the same thing, and a recording
    must compare equal to its rerun's (they stay in the parquet tables)."""
    table = table.drop(columns=timing_columns(c for c in table.columns if c != x))
    if x not in table.columns:
        raise ValueError(f"curve table needs an {x!r} column, has {list(table.columns)}")
    groups = [group_by] if isinstance(group_by, str) else list(group_by or [])
    missing = [g for g in groups if g not in table.columns]
    if missing:
        raise ValueError(f"group_by column(s) {missing} not in the table")
    metrics = [c for c in table.select_dtypes("number").columns if c != x and c not in groups]
    rid = recording_id or _table_recording_id(table)
    with _atomic_rrd(path, application_id, rid) as rec:
        parts = table.groupby(groups, sort=True) if groups else [((), table)]
        for key, part in parts:
            base = _group_path(prefix, groups, key)
            for metric in metrics:
                _send_curve(rec, f"{base}/{_entity_part(metric)}", part[x], part[metric], x)
    return Path(path)


def _send_curve(rec, entity: str, xs, ys, timeline: str) -> None:
    keep = ys.notna().to_numpy() & xs.notna().to_numpy()
    if not keep.any():
        return
    order = np.argsort(xs.to_numpy()[keep], kind="stable")
    steps = xs.to_numpy()[keep][order]
    if not np.all(np.equal(np.mod(steps, 1), 0)):
        raise ValueError(f"{timeline} must hold whole numbers, got {steps[:5]}")
    rec.send_columns(
        entity,
        [rr.TimeColumn(timeline, sequence=steps.astype(np.int64))],
        rr.Scalars.columns(scalars=ys.to_numpy(np.float64)[keep][order]),
    )


def _group_path(prefix: str, groups: list[str], key) -> str:
    key = key if isinstance(key, tuple) else (key,)
    return "/".join([prefix] + [_entity_part(f"{g}_{v}") for g, v in zip(groups, key)])


def _entity_part(name: str) -> str:
    """Metric names like "loss/critic" nest; anything else outside [\\w.-] becomes "_"."""
    return "/".join(re.sub(r"[^\w.\-]", "_", p) or "_" for p in str(name).split("/"))


def _table_recording_id(table) -> str:
    digest = hashlib.sha256(json.dumps([str(c) for c in table.columns]).encode())
    digest.update(pd.util.hash_pandas_object(table, index=False).to_numpy().tobytes())
    return str(uuid.uuid5(uuid.NAMESPACE_URL, "h_maddpg/curves/" + digest.hexdigest()))


__all__ = [
    "ALIVE",
    "BOUNDS",
    "CONFIG",
    "CRASHES",
    "ENV_STEPS",
    "EVENT_LOG",
    "EpisodeTrace",
    "KILLS",
    "LABELS",
    "OBSTACLES",
    "OUTCOME",
    "SHOWN_LABELS",
    "STEP",
    "TEAMS",
    "TEAM_KINDS",
    "default_recording_id",
    "episode_blueprint",
    "label_path",
    "make_policy",
    "play_episode",
    "policy_names",
    "random_policy",
    "scripted_policy",
    "team_path",
    "timing_columns",
    "write_curves",
    "write_recording",
]
