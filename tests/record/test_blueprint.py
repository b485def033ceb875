"""The blueprint every episode recording carries: one large arena view beside the outcome, the
alive counts and the event log; readable labels; the same blueprint again on a rewrite."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

from pipeline.env import SwarmConfig
from pipeline.record import episode as ep
from pipeline.record import read
from pipeline.record.episode import (
    play_episode,
    scripted_policy,
    team_path,
    write_recording,
)

CFG = SwarmConfig(n_per_team=3, obstacles=True)
RERUN = Path(sys.executable).parent / "rerun"


@pytest.fixture(scope="module")
def trace():
    """Red flies straight into blue's fire: kills, dead UAVs, and a few steps only."""
    policy = scripted_policy(CFG, "idle")
    for seed in range(30):
        trace = play_episode(CFG, policy, seed)
        if trace.shot_down.any():
            return trace
    pytest.fail("no seed in 0..29 gives an episode with a kill")


@pytest.fixture(scope="module")
def recording(trace, tmp_path_factory):
    return write_recording(trace, CFG, tmp_path_factory.mktemp("bp") / "episode.rrd")


def views(path) -> dict[str, dict]:
    """Blueprint path -> {class, name, origin, query, bounds, ...} of every view."""
    out: dict[str, dict] = {}
    for entity, row in read.blueprint_rows(path):
        parts = entity.split("/")
        if parts[0] != "view":
            continue
        view = out.setdefault("/".join(parts[:2]), {})
        for column, value in row.items():
            if ":" in column:
                view[column.split(":", 1)[1]] = value[0] if isinstance(value, list) and len(value) == 1 else value
    return out


def by_name(path) -> dict[str, dict]:
    return {v["display_name"]: v for v in views(path).values()}


def test_one_arena_view_beside_outcome_alive_counts_and_events(recording):
    assert [app for app, _ in read.blueprint_ids(recording)] == ["h_maddpg"]  # the recording's app
    named = by_name(recording)
    assert {name: (v["class_identifier"], v["space_origin"]) for name, v in named.items()} == {
        "arena": ("2D", "/arena"),
        "outcome": ("TextDocument", "/outcome"),
        "alive": ("TimeSeries", "/stats/alive"),
        "events": ("TextLog", "/events"),
        "labels": ("TextLog", "/labels"),
        "config": ("TextDocument", "/config"),
    }
    arena = named["arena"]
    assert arena["query"] == "$origin/**"  # the whole arena/ subtree, both teams
    h = CFG.arena_half * 1.03
    assert arena["range"] == {"x_range": [-h, h], "y_range": [-h, h]}
    assert named["alive"]["range"] == [0.0, CFG.n_per_team + 0.5]
    rows = dict(read.blueprint_rows(recording))
    assert rows["viewport"]["ViewportBlueprint:auto_views"] == [False]  # nothing else added
    root = next(r for e, r in read.blueprint_rows(recording) if r.get("ContainerBlueprint:col_shares") is not None)
    assert root["ContainerBlueprint:col_shares"] == [2.0, 1.0]  # the arena: 2/3 wide
    arena_path = next(p for p, v in views(recording).items() if v["display_name"] == "arena")
    assert root["ContainerBlueprint:contents"][0] == arena_path
    assert rows["time_panel"]["TimePanelBlueprint:timeline"] == [ep.STEP]


def test_the_blueprint_holds_no_clock(recording):
    import rerun as rr

    reader = rr.chunk.RrdReader(recording)
    timelines = {t for c in reader.stream(store=reader.blueprints()[0]) for t in c.timeline_names}
    assert timelines == {"blueprint"}  # no log_time, no log_tick


def test_a_rewrite_carries_the_same_blueprint(trace, recording, tmp_path):
    again = write_recording(trace, CFG, tmp_path / "again.rrd")
    assert read.blueprint_rows(again) == read.blueprint_rows(recording)
    other = write_recording(trace, CFG, tmp_path / "other.rrd", recording_id="another-id")
    assert set(views(other)).isdisjoint(views(recording))  # the ids follow the recording id
    assert sorted(by_name(other)) == sorted(by_name(recording))


def test_the_blueprint_is_made_active(recording):
    if not RERUN.exists():
        pytest.skip(f"no rerun CLI at {RERUN}")
    printed = subprocess.run(
        [str(RERUN), "rrd", "print", str(recording)], capture_output=True, text=True, timeout=60
    ).stdout
    assert "BlueprintActivationCommand" in printed and "make_active: true, make_default: true" in printed


def test_only_the_live_red_uavs_are_labelled(trace, recording):
    shown = {
        path: read.column(recording, path, f"{kind}:show_labels", timeline=None)
        for path, kind in (
            (team_path("red", "uavs"), "Points2D"),
            (team_path("blue", "uavs"), "Points2D"),
            (ep.OBSTACLES, "Ellipses2D"),
            (ep.KILLS, "Points2D"),
        )
    }
    assert {path: rows[0][1] for path, rows in shown.items()} == {
        team_path("red", "uavs"): [True],
        team_path("blue", "uavs"): [False],
        ep.OBSTACLES: [False],
        ep.KILLS: [False],
    }
    labels = dict(read.column(recording, team_path("red", "uavs"), "Points2D:labels"))
    last = trace.length
    for i in range(CFG.n_per_team):
        assert (labels[last][i] == "") == (not trace.alive[last, i])  # the dead have none
    assert labels[0] == [f"red_{i} {trace.labels[0][i]}" for i in range(CFG.n_per_team)]


def test_the_alive_counts_are_named_series(trace, recording):
    for team in ep.TEAMS:
        names = read.column(recording, f"{ep.ALIVE}/{team}", "SeriesLines:names", timeline=None)
        assert names == [(None, [f"{team} alive"])]
        counts = read.column(recording, f"{ep.ALIVE}/{team}", "Scalars:scalars")
        own = slice(0, CFG.n_per_team) if team == "red" else slice(CFG.n_per_team, None)
        assert [v[0] for _, v in counts] == trace.alive[:, own].sum(1).tolist()
