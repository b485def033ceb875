"""The Rerun recorder: what a written episode holds, read back with rerun's own reader."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from pipeline.cli import main
from pipeline.env import SwarmBatch, SwarmConfig
from pipeline.record import episode as ep
from pipeline.record import read
from pipeline.record.episode import (
    make_policy,
    play_episode,
    random_policy,
    scripted_policy,
    team_path,
    write_curves,
    write_recording,
)

CFG = SwarmConfig(n_per_team=3, obstacles=True)
RERUN = Path(sys.executable).parent / "rerun"


def macro_labels(view, state):
    """A stand-in for the hierarchy's macro names: changes every 10 steps."""
    return [f"macro{int(state.t[0]) // 10}_{i}" for i in range(CFG.n_per_team)]


@pytest.fixture(scope="module")
def episode():
    """An episode with at least one kill and one crash: red flies straight ("idle"), so it
    meets obstacles the blue heuristic steers around, and blue shoots it down."""
    policy = scripted_policy(CFG, "idle")
    for seed in range(30):
        trace = play_episode(CFG, policy, seed, labels_fn=macro_labels)
        if trace.shot_down.any() and trace.crashed.any():
            return trace
    pytest.fail("no seed in 0..29 gives an episode with both a kill and a crash")


@pytest.fixture(scope="module")
def recording(episode, tmp_path_factory):
    return write_recording(episode, CFG, tmp_path_factory.mktemp("rec") / "episode.rrd")


def rerun_cli(*args: str) -> subprocess.CompletedProcess:
    if not RERUN.exists():
        pytest.skip(f"no rerun CLI at {RERUN}")
    return subprocess.run([str(RERUN), *args], capture_output=True, text=True, timeout=60)


def test_every_entity_kind_is_present(episode, recording):
    paths = read.entity_paths(recording)
    expected = {team_path(team, kind) for team in ep.TEAMS for kind in ep.TEAM_KINDS}
    expected |= {ep.BOUNDS, ep.OBSTACLES, ep.KILLS, ep.CRASHES, ep.EVENT_LOG, ep.OUTCOME, ep.CONFIG}
    expected |= {ep.label_path(i) for i in range(CFG.n_per_team)}
    assert expected <= paths, expected - paths
    assert {ep.BOUNDS, ep.OBSTACLES, ep.CONFIG} <= read.static_entities(recording)


def test_one_row_per_frame_on_the_step_timeline(episode, recording):
    rows = read.rows_per_entity(recording, "step")
    for team in ep.TEAMS:
        for kind in ep.TEAM_KINDS:
            assert rows[team_path(team, kind)] == episode.length + 1  # frames 0 .. length
    steps = [t for t, _ in read.column(recording, team_path("red", "uavs"), "Points2D:positions")]
    assert steps == list(range(episode.length + 1))
    outcome = read.column(recording, ep.OUTCOME, "TextDocument:text")
    assert [t for t, _ in outcome] == [episode.length]


def test_dead_uavs_lose_their_sectors(episode, recording):
    sectors = read.column(recording, team_path("red", "sectors"), "LineStrips2D:strips")
    counts = [len(strips) for _, strips in sectors]
    assert counts == episode.alive[:, : CFG.n_per_team].sum(1).tolist()


def test_events_are_recorded_where_they_happened(episode, recording):
    kills = read.column(recording, ep.KILLS, "Points2D:positions")
    assert [t for t, _ in kills] == sorted(set(np.nonzero(episode.shot_down)[0] + 1))
    _, sites = kills[-1]
    assert len(sites) == episode.shot_down.sum()  # markers accumulate
    texts = [text[0] for _, text in read.column(recording, ep.EVENT_LOG, "TextLog:text")]
    assert len(texts) == episode.shot_down.sum() + episode.crashed.sum() + 1
    assert any("shot down" in t for t in texts) and any("crashed" in t for t in texts)
    assert texts[-1].startswith(f"step {episode.length}: ")


def test_kill_pairing_agrees_with_the_simulator(episode):
    # The recorder recomputes who shot whom; each step's victims must be exactly its targets.
    for k in range(episode.length):
        targets = set(episode.target[k][episode.hit[k]].tolist())
        assert targets == set(np.flatnonzero(episode.shot_down[k]).tolist())


def test_labels_reach_points_and_text_logs(episode, recording):
    points = dict(read.column(recording, team_path("red", "uavs"), "Points2D:labels"))
    assert points[0] == [f"red_{i} macro0_{i}" for i in range(3)]
    logged = read.column(recording, ep.label_path(1), "TextLog:text")
    assert logged[0] == (0, ["macro0_1"])
    assert [t for t, _ in logged] == list(range(0, episode.length, 10))  # one line per change


def test_sectors_are_wedges_of_the_attack_zone(episode, recording):
    strips = dict(read.column(recording, team_path("blue", "sectors"), "LineStrips2D:strips"))[0]
    wedge = np.array(strips[0]) * [1, -1]  # undo the screen's y flip
    apex, arc = wedge[0], wedge[1:-1]
    assert np.allclose(wedge[-1], apex)
    assert np.allclose(apex, episode.pos[0, CFG.n_per_team])
    assert np.allclose(np.hypot(*(arc - apex).T), CFG.attack_range)
    bearing = np.arctan2(*(arc - apex).T[::-1]) - episode.heading[0, CFG.n_per_team]
    off = np.abs(np.angle(np.exp(1j * bearing)))
    assert off.max() == pytest.approx(np.radians(CFG.attack_angle_deg) / 2)


def test_rerun_verifies_the_file(recording):
    result = rerun_cli("rrd", "verify", str(recording))
    assert result.returncode == 0, result.stderr


def test_rewriting_gives_an_equal_file(episode, recording, tmp_path):
    again = write_recording(episode, CFG, tmp_path / "again.rrd")
    assert read.recording_ids(again) == read.recording_ids(recording)
    result = rerun_cli("rrd", "compare", str(recording), str(again))
    assert result.returncode == 0, result.stdout + result.stderr
    other = play_episode(CFG, scripted_policy(CFG, "heuristic"), episode.seed + 1)
    same_id = read.recording_ids(recording)[0][1]
    different = write_recording(other, CFG, tmp_path / "other.rrd", recording_id=same_id)
    assert rerun_cli("rrd", "compare", str(recording), str(different)).returncode != 0


def test_a_failed_write_leaves_no_file(episode, tmp_path, monkeypatch):
    target = tmp_path / "fails.rrd"

    def broken(*args, **kwargs):
        raise RuntimeError("disk on fire")

    monkeypatch.setattr(ep, "_send_events", broken)
    with pytest.raises(RuntimeError, match="disk on fire"):
        write_recording(episode, CFG, target)
    assert list(tmp_path.iterdir()) == []


def test_a_failed_rewrite_keeps_the_old_file(episode, tmp_path, monkeypatch):
    target = write_recording(episode, CFG, tmp_path / "keep.rrd")
    before = target.read_bytes()

    def broken(*args, **kwargs):
        raise OSError("disk full")

    monkeypatch.setattr(ep, "_send_labels", broken)
    with pytest.raises(OSError):
        write_recording(episode, CFG, target)
    assert target.read_bytes() == before
    assert [p.name for p in tmp_path.iterdir()] == ["keep.rrd"]


def test_labels_fn_must_name_every_agent():
    with pytest.raises(ValueError, match="3 strings"):
        play_episode(CFG, scripted_policy(CFG, "heuristic"), 0, labels_fn=lambda v, s: ["one"])


def test_random_policy_is_seeded_and_respects_the_mask():
    a = play_episode(CFG, random_policy(5), 0)
    b = play_episode(CFG, random_policy(5), 0)
    assert np.array_equal(a.actions, b.actions) and np.array_equal(a.pos, b.pos)
    sim = SwarmBatch(CFG, num_envs=64, seed=1)
    view = sim.reset()
    act = random_policy(0)
    for _ in range(30):
        actions = act(view, sim.state)
        assert np.take_along_axis(view.action_mask, actions[..., None], -1).all()
        view = sim.step(actions).view


def test_an_arena_of_a_batch_replays_alone():
    policy = scripted_policy(CFG, "heuristic")
    alone = play_episode(CFG, policy, seed=3, arena=2)
    sim = SwarmBatch(CFG, num_envs=3, seed=3, autoreset=False)
    view = sim.reset()
    for t in range(alone.length):
        assert np.array_equal(sim.state.pos[2], alone.pos[t])
        view = sim.step(policy(view, sim.state)).view
    assert np.array_equal(sim.state.alive[2], alone.alive[-1])


def test_cli_records_an_episode(tmp_path, capsys):
    out = tmp_path / "x.rrd"
    assert (
        main(["record", "--scale", "3", "--obstacles", "--policy", "heuristic", "--seed", "0", "--out", str(out)]) == 0
    )
    printed = capsys.readouterr().out
    assert str(out) in printed and f"python -m pipeline view {out}" in printed
    assert team_path("red", "uavs") in read.entity_paths(out)
    assert (
        main(["record", "--scale", "2", "--policy", "random", "--no-detection", "--out", str(tmp_path / "r.rrd")]) == 0
    )
    assert team_path("red", "detection") not in read.entity_paths(tmp_path / "r.rrd")


def test_make_policy_names():
    assert make_policy(CFG, "random").__name__ == "random"
    assert make_policy(CFG, "pursuit").__name__ == "pursuit"
    with pytest.raises(ValueError, match="unknown"):
        make_policy(CFG, "nonsense")


def test_curves_are_scalars_on_env_steps(tmp_path):
    table = pd.DataFrame(
        {
            "seed": [0, 0, 0, 1, 1, 1],
            "env_steps": [0, 1000, 2000, 0, 1000, 2000],
            "win_rate": [0.1, 0.4, 0.6, 0.2, 0.3, 0.5],
            "mean_return": [-1.0, 0.5, 1.5, -0.5, 0.0, 1.0],
            "loss/critic": [np.nan, 0.8, 0.4, np.nan, 0.9, 0.5],
            "algorithm": ["hmaddpg"] * 6,
        }
    )
    path = write_curves(table, tmp_path / "curves.rrd", group_by="seed")
    rows = read.rows_per_entity(path, "env_steps")
    assert rows == {
        f"curves/seed_{s}/{m}": n for s in (0, 1) for m, n in (("win_rate", 3), ("mean_return", 3), ("loss/critic", 2))
    }
    values = read.column(path, "curves/seed_1/win_rate", "Scalars:scalars", timeline="env_steps")
    assert values == [(0, [0.2]), (1000, [0.3]), (2000, [0.5])]
    again = write_curves(table, tmp_path / "again.rrd", group_by="seed")
    assert rerun_cli("rrd", "compare", str(path), str(again)).returncode == 0
    with pytest.raises(ValueError, match="env_steps"):
        write_curves(table.drop(columns="env_steps"), tmp_path / "bad.rrd")
    assert not (tmp_path / "bad.rrd").exists()
