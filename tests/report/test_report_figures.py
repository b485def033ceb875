"""Every figure from a synthetic results/: produced, byte-stable, robust to missing data."""

from __future__ import annotations

import re
import shutil
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from report_synth import synthetic_references, synthetic_runs, write_results

from pipeline.cli import main
from pipeline.env import SwarmConfig
from pipeline.record import play_episode, scripted_policy, write_recording
from pipeline.report.figures import FIG4_TIMES
from pipeline.report.recording import find_fig4_recording, read_episode
from pipeline.report.table import RUNS_FILE

FIGURES = [f"fig{k}" for k in range(3, 10)]
TABLES = ["table1.csv", "table1.md", "aggregate.csv", "aggregate.md"]
FIG4_KEY = "hmaddpg-3-0-default-0"  # synthetic run key of h-MADDPG 3v3, seed 0
CFG = SwarmConfig(n_per_team=3)


def macro_labels(view, state):
    t, n = int(state.t[0]), view.alive.shape[1]
    return ["Cruise" if t < 14 else "Chase" if t < 28 else ("Escape" if i == 0 else "Fire") for i in range(n)]


def episode(cfg: SwarmConfig = CFG, name: str = "hmaddpg", seed: int = 3):
    policy = scripted_policy(cfg, "heuristic")
    policy.__name__ = name
    return play_episode(cfg, policy, seed, labels_fn=macro_labels)


def outputs(results: Path) -> dict[str, bytes]:
    files = [results / "figures" / f"{f}.{ext}" for f in FIGURES for ext in ("png", "csv")]
    files += [results / "tables" / t for t in TABLES]
    return {p.relative_to(results).as_posix(): p.read_bytes() for p in files}


@pytest.fixture(scope="module")
def trace():
    tr = episode()
    assert tr.length > max(FIG4_TIMES)
    return tr


@pytest.fixture(scope="module")
def full(tmp_path_factory, trace):
    """A results/ with every figure's data, the Fig. 4 recording in its run directory, and the
    figures made from it once."""
    results = write_results(tmp_path_factory.mktemp("full") / "results", synthetic_runs(), synthetic_references())
    write_recording(trace, CFG, results / "cache" / FIG4_KEY / "eval_episode.rrd")
    assert main(["figures", "--results", str(results)]) == 0
    return results


def test_every_figure_and_table_is_written(full, capsys):
    out = outputs(full)
    for name, data in out.items():
        if name.endswith(".png"):
            assert data.startswith(b"\x89PNG") and b"Software" not in data and b"matplotlib" not in data, name
    fig3 = pd.read_csv(full / "figures" / "fig3.csv")
    assert list(fig3.columns) == ["algorithm", "scale", "env_steps", "mean", "ci_low", "ci_high", "seeds"]
    assert set(fig3["algorithm"]) == {"hmaddpg", "maddpg", "iddpg", "expert", "random"}
    assert set(fig3["scale"]) == {3, 5, 10}
    curves = fig3[fig3["algorithm"] == "hmaddpg"]
    assert len(curves) == 30 and (curves["seeds"] == 5).all()
    assert fig3[fig3["algorithm"] == "expert"]["env_steps"].isna().all()
    fig9 = pd.read_csv(full / "figures" / "fig9.csv")
    assert set(fig9["variant"].dropna()) == {f"interval_{n}" for n in (1, 3, 5, 7, 10)}
    fig7 = pd.read_csv(full / "figures" / "fig7.csv")
    assert set(fig7["variant"].dropna()) == {"default", "no_action_mask", "no_death_mask"}
    fig8 = pd.read_csv(full / "figures" / "fig8.csv")
    assert set(fig8["variant"].dropna()) == {"default", "concat_obs"}
    fig6 = pd.read_csv(full / "figures" / "fig6.csv")
    assert len(fig6[fig6["algorithm"] != "expert"]) > 0
    fig5 = pd.read_csv(full / "figures" / "fig5.csv")
    assert (fig5["kind"] == "obstacle").sum() == 2 and (fig5["kind"] == "uav").sum() == 6


def test_regenerating_gives_byte_identical_files(full, tmp_path):
    before = outputs(full)
    again = tmp_path / "results"
    shutil.copytree(full, again, ignore=shutil.ignore_patterns("figures", "tables"))
    assert main(["figures", "--results", str(again)]) == 0
    after = outputs(again)
    assert after.keys() == before.keys()
    changed = [name for name in before if before[name] != after[name]]
    assert not changed


def test_fig4_shows_the_recorded_labels(full, trace):
    fig4 = pd.read_csv(full / "figures" / "fig4.csv", keep_default_na=False)
    assert sorted(set(fig4["t"])) == list(FIG4_TIMES)
    for t in FIG4_TIMES:
        red = fig4[(fig4["t"] == t) & (fig4["team"] == "red")].sort_values("index")
        assert tuple(red["label"]) == trace.labels[t]
        np.testing.assert_allclose(red[["x", "y"]].to_numpy(), trace.pos[t, :3], atol=0.01)


def test_reading_the_recording_back(tmp_path, trace):
    path = write_recording(trace, CFG, tmp_path / "e.rrd")
    e = read_episode(path)
    assert e.frames == trace.length + 1 and e.cfg == CFG
    np.testing.assert_allclose(e.pos, trace.pos, atol=0.01)  # stored as float32
    assert (e.alive == trace.alive).all()
    err = np.angle(np.exp(1j * (e.heading - trace.heading)))[trace.alive]
    assert np.abs(err).max() < 1e-5
    assert e.labels[: trace.length] == trace.labels and e.name.startswith("hmaddpg 3v3")


def test_fig4_recording_search_order(tmp_path, trace):
    runs = synthetic_runs(seeds=2, evals=2, scales=(3,), obstacles=(False,), variants=False)
    rec = tmp_path / "recordings"
    assert find_fig4_recording(tmp_path, runs) is None
    write_recording(episode(name="maddpg"), CFG, rec / "baselines" / "a.rrd")  # wrong algorithm
    write_recording(episode(SwarmConfig(n_per_team=5)), SwarmConfig(n_per_team=5), rec / "b" / "b.rrd")  # 5v5
    (rec / "c").mkdir()
    (rec / "c" / "c.rrd").write_bytes(b"not a recording")
    assert find_fig4_recording(tmp_path, runs) is None
    write_recording(trace, CFG, rec / "train_high" / "z.rrd")
    assert find_fig4_recording(tmp_path, runs) == rec / "train_high" / "z.rrd"
    keyed = rec / "train_high" / "hmaddpg-3-0-default-1.rrd"  # named after a matching run's key
    write_recording(trace, CFG, keyed)
    assert find_fig4_recording(tmp_path, runs) == keyed


def test_missing_data_still_makes_every_figure(tmp_path, capsys):
    """A smoke-like results/: two seeds of h-MADDPG 3v3 without obstacles, nothing else."""
    runs = synthetic_runs(seeds=2, evals=2, scales=(3,), obstacles=(False,), variants=False)
    results = write_results(tmp_path / "results", runs[runs["algorithm"] == "hmaddpg"])
    assert main(["figures", "--results", str(results)]) == 0
    assert len(outputs(results)) == 2 * len(FIGURES) + len(TABLES)
    err = capsys.readouterr().err
    lines = err.splitlines()
    for name in ("fig3", "fig4", "fig6", "fig7", "fig8", "fig9"):
        assert sum(line.startswith(f"warning: {name}:") for line in lines) == 1, (name, err)
    assert "references.parquet is missing" in err
    assert "MADDPG, i-DDPG" in next(line for line in lines if line.startswith("warning: fig3"))
    assert "n = 5" not in next(line for line in lines if line.startswith("warning: fig9"))  # the default runs
    t1 = pd.read_csv(results / "tables" / "table1.csv")
    assert t1["win_rate_mean"].notna().sum() == 1


def test_an_empty_table_and_an_unreadable_recording_still_make_every_figure(tmp_path, capsys):
    results = write_results(tmp_path / "results", synthetic_runs().iloc[:0])
    bad = tmp_path / "bad.rrd"
    bad.write_bytes(b"not a recording")
    assert main(["figures", "--results", str(results), "--fig4-recording", str(bad)]) == 0
    assert len(outputs(results)) == 2 * len(FIGURES) + len(TABLES)
    assert "warning: fig4: cannot read" in capsys.readouterr().err
    capsys.readouterr()
    assert main(["figures", "--results", str(results), "--fig4-recording", str(tmp_path / "none.rrd")]) == 2
    assert "does not exist" in capsys.readouterr().err


def test_missing_or_corrupt_runs_table_is_one_clear_error(tmp_path, capsys):
    assert main(["figures", "--results", str(tmp_path)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and re.match(r"^error: .*runs.parquet does not exist", err[0])
    (tmp_path / RUNS_FILE).write_bytes(b"garbage")
    assert main(["figures", "--results", str(tmp_path)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and re.match(r"^error: .*runs.parquet is corrupt", err[0])
    assert not (tmp_path / "figures").exists()
