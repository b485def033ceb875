"""An episode read back from its `.rrd` recording, for Fig. 4 (and for finding that recording).

The recording (pipeline/record/episode.py) holds, on the `step` timeline, one row per frame of
`arena/{team}/uavs` (positions, radii: dead UAVs are drawn smaller), `arena/{team}/headings`
(arrows of the alive UAVs only, in index order), the static `config` (SwarmConfig as JSON)
and `arena/obstacles`, and a TextLog `labels/red_{i}` per red agent, one row whenever its
label (the macro it chose) changes. Positions are stored in Rerun's y-down screen frame and
as float32; `read_episode` flips y back. Only `pipeline.record.read.column` touches the file.

Where Fig. 4's recording comes from (`find_fig4_recording`), first match wins:
  1. an explicit path (`python -m pipeline figures --fig4-recording PATH`);
  2. for each h-MADDPG 3v3 run without obstacles, variant default, in the runs table (seed
     ascending): the episode recordings in its run directory results/cache/<run_key>/*.rrd,
     then any results/recordings/<stage>/*<run_key>*.rrd;
  3. any results/recordings/**/*.rrd (sorted by path) whose recording is a 3v3 episode without
     obstacles and whose recording name starts with "hmaddpg" or "macro:hmaddpg" (the
     policy's name; the second is what the training loop's macro controller writes).
An "episode recording" is one with an `arena/red/uavs` entity (curves.rrd is not).
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Iterable, cast

import numpy as np
import pandas as pd

from pipeline.env import SwarmConfig
from pipeline.record import episode as ep
from pipeline.record import read

HMADDPG_NAME = "hmaddpg"


@dataclass(frozen=True)
class EpisodeFrames:
    """Frames 0 .. F-1 of a recorded episode, both teams, red first (M = 2n)."""

    cfg: SwarmConfig
    pos: np.ndarray  # [F, M, 2] m, arena frame (y up)
    heading: np.ndarray  # [F, M] rad (0 where the UAV is down: no arrow is recorded)
    alive: np.ndarray  # [F, M] bool
    obstacles: np.ndarray  # [K, 3] x, y, radius
    labels: tuple[tuple[str, ...], ...]  # [F][n] each red agent's label in force at frame t
    name: str  # the recording's name ("hmaddpg 3v3 seed ...")

    @property
    def frames(self) -> int:
        return len(self.pos)

    def snapshot(self, t: int) -> dict:
        """The arena at frame t (clamped to the last frame), as `draw_arena` takes it."""
        t = min(max(int(t), 0), self.frames - 1)
        n = self.cfg.n_per_team
        return {
            "team": np.repeat(np.array([0, 1], np.int8), n),
            "pos": self.pos[t],
            "heading": self.heading[t],
            "alive": self.alive[t],
            "obstacles": self.obstacles,
            "t": t,
        }


def recording_name(path: str | os.PathLike) -> str:
    """The name the writer gave the recording (RecordingInfo:name), "" when none."""
    rows = read.column(path, "__properties", "RecordingInfo:name", timeline=None)
    for _, value in rows:
        return value[0] if isinstance(value, list) else str(value)
    return ""


def recording_config(path: str | os.PathLike) -> SwarmConfig | None:
    """The scenario of an episode recording, from its static `config` document."""
    rows = read.column(path, ep.CONFIG, "TextDocument:text", timeline=None)
    if not rows:
        return None
    text = rows[0][1][0] if isinstance(rows[0][1], list) else rows[0][1]
    body = text.strip().removeprefix("```json").removesuffix("```")
    return SwarmConfig.from_dict(json.loads(body))


def is_episode(path: str | os.PathLike) -> bool:
    try:
        return ep.team_path("red", "uavs") in read.entity_paths(path)
    except Exception:  # an unreadable file is not an episode
        return False


def _timed(rows: list[tuple[int | None, Any]]) -> list[tuple[int, Any]]:
    """Rows read on the step timeline from an entity logged per frame: only static rows lack
    a time, and these entities have none."""
    return cast(list[tuple[int, Any]], rows)


def _per_frame(path, entity: str, component: str) -> dict[int, list]:
    return {int(t): v for t, v in _timed(read.column(path, entity, component))}


def read_episode(path: str | os.PathLike) -> EpisodeFrames:
    """Everything Fig. 4 draws, read back from an episode recording."""
    cfg = recording_config(path)
    if cfg is None:
        raise ValueError(f"{path}: not an episode recording (no {ep.CONFIG!r} entity)")
    n = cfg.n_per_team
    team_pos, team_alive, team_heading = [], [], []
    frames = None
    for team in ep.TEAMS:
        pos = _per_frame(path, ep.team_path(team, "uavs"), "Points2D:positions")
        radii = _per_frame(path, ep.team_path(team, "uavs"), "Points2D:radii")
        arrows = _per_frame(path, ep.team_path(team, "headings"), "Arrows2D:vectors")
        steps = sorted(pos)
        if frames is None:
            frames = len(steps)
        if steps != list(range(frames)):
            raise ValueError(f"{path}: {team} UAV positions do not cover frames 0 .. {frames - 1}")
        p = np.array([pos[t] for t in steps], np.float64).reshape(frames, n, 2) * np.array([1.0, -1.0])
        alive = np.array([radii[t] for t in steps], np.float64).reshape(frames, n) >= ep.UAV_RADIUS_DRAWN - 1e-6
        heading = np.zeros((frames, n))
        for t in steps:
            v = np.asarray(arrows.get(t) or np.zeros((0, 2)), np.float64).reshape(-1, 2)
            if len(v) != alive[t].sum():
                raise ValueError(
                    f"{path}: frame {t} has {len(v)} {team} heading arrows for {int(alive[t].sum())} alive UAVs"
                )
            heading[t, alive[t]] = np.arctan2(-v[:, 1], v[:, 0])
        team_pos.append(p)
        team_alive.append(alive)
        team_heading.append(heading)
    assert frames is not None  # set by the first of the two teams
    centers = read.column(path, ep.OBSTACLES, "Ellipses2D:centers", timeline=None)
    sizes = read.column(path, ep.OBSTACLES, "Ellipses2D:half_sizes", timeline=None)
    if centers:
        c = np.asarray(centers[0][1], np.float64).reshape(-1, 2) * np.array([1.0, -1.0])
        r = np.asarray(sizes[0][1], np.float64).reshape(-1, 2)[:, 0]
        obstacles = np.column_stack([c, r])
    else:
        obstacles = np.zeros((0, 3))
    labels = np.full((frames, n), "", dtype=object)
    for i in range(n):
        changes = _timed(read.column(path, ep.label_path(i), "TextLog:text"))
        for t, text in changes:
            labels[int(t) :, i] = text[0] if isinstance(text, list) else str(text)
    return EpisodeFrames(
        cfg=cfg,
        pos=np.concatenate(team_pos, 1),
        heading=np.concatenate(team_heading, 1),
        alive=np.concatenate(team_alive, 1),
        obstacles=obstacles,
        labels=tuple(tuple(str(s) for s in row) for row in labels),
        name=recording_name(path),
    )


def _matches(path: Path, name_check: bool) -> bool:
    if not is_episode(path):
        return False
    try:
        cfg = recording_config(path)
        name = recording_name(path)
    except Exception:
        return False
    if cfg is None or cfg.n_per_team != 3 or cfg.obstacles:
        return False
    # the policy's name: "hmaddpg", or "macro:hmaddpg" from the macro controller it flies as
    return not name_check or name.split(" ", 1)[0].removeprefix("macro:") == HMADDPG_NAME


def fig4_candidates(results: str | os.PathLike, runs: pd.DataFrame) -> Iterable[tuple[Path, bool]]:
    """(path, whether its name must say hmaddpg) in the order of the module docstring."""
    results = Path(results)
    sel = runs[
        (runs["algorithm"] == "hmaddpg")
        & (runs["scale"] == 3)
        & ~runs["obstacles"].astype(bool)
        & (runs["variant"] == "default")
    ]
    keyed = sel[["seed", "run_key", "stage"]].drop_duplicates().sort_values(["seed", "run_key"], kind="stable")
    for _, row in keyed.iterrows():
        yield from ((p, False) for p in sorted((results / "cache" / row["run_key"]).glob("*.rrd")))
        yield from ((p, False) for p in sorted((results / "recordings" / row["stage"]).glob(f"*{row['run_key']}*.rrd")))
    yield from ((p, True) for p in sorted((results / "recordings").rglob("*.rrd")))


def find_fig4_recording(results: str | os.PathLike, runs: pd.DataFrame) -> Path | None:
    """The recording Fig. 4 shows (see the module docstring), or None."""
    for path, name_check in fig4_candidates(results, runs):
        if _matches(path, name_check):
            return path
    return None
