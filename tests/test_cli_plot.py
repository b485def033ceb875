"""`python -m pipeline plot RUN...` (issue 35): the curves of runs of yours as one PNG, win,
draw and loss rates against env steps, a curve per run labelled from its config."""

from __future__ import annotations

import json

import matplotlib.image
import pandas as pd
import pytest
from cli_helpers import cli
from test_cli_errors import one_error_line

import pipeline.report.io


def fake_run(folder, algo: str, seed: int, wins: list[float]):
    """A run folder as `train` leaves it, as far as plot reads it: config.json and eval.parquet."""
    folder.mkdir(parents=True)
    config = {"algo": algo, "seed": seed, "env": {"n_per_team": 3, "obstacles": False}}
    (folder / "config.json").write_text(json.dumps(config))
    steps = [0, 25_000, 50_000][: len(wins)]
    losses = [round(1 - w - 0.1, 2) for w in wins]
    table = pd.DataFrame({"env_steps": steps, "win_rate": wins, "draw_rate": [0.1] * len(wins), "loss_rate": losses})
    table.to_parquet(folder / "eval.parquet", index=False)
    return folder


@pytest.fixture
def saved(monkeypatch):
    """The figures `plot` saves, as it saves them."""
    figures = []
    real = pipeline.report.io.save_png

    def spy(path, fig):
        figures.append(fig)
        return real(path, fig)

    monkeypatch.setattr(pipeline.report.io, "save_png", spy)
    return figures


def test_plot_two_runs_on_one_figure(tmp_path, saved):
    a = fake_run(tmp_path / "m3", "maddpg", 0, [0.0, 0.3, 0.6])
    b = fake_run(tmp_path / "h3", "hmaddpg", 2, [0.1, 0.5, 0.9])
    out = tmp_path / "both.png"
    result = cli("plot", str(a), str(b), "--out", str(out))
    assert result.returncode == 0, result.stderr
    assert result.stdout == f"wrote {out}: maddpg_3v3_s0, hmaddpg_3v3_s2\n"
    height, width, _ = matplotlib.image.imread(out).shape
    assert width > 2 * height  # three panels side by side
    [fig] = saved
    axes = fig.axes
    assert [ax.get_title() for ax in axes] == ["win rate", "draw rate", "loss rate"]
    assert {ax.get_xlabel() for ax in axes} == {"environment steps"}
    assert all(ax.get_ylim() == (0.0, 1.0) for ax in axes)
    assert [t.get_text() for t in fig.legends[0].get_texts()] == ["maddpg_3v3_s0", "hmaddpg_3v3_s2"]
    win_b = axes[0].get_lines()[1]
    assert list(win_b.get_xdata()) == [0, 25_000, 50_000] and list(win_b.get_ydata()) == [0.1, 0.5, 0.9]
    assert list(axes[2].get_lines()[0].get_ydata()) == [0.9, 0.6, 0.3]


def test_two_runs_that_read_the_same_carry_their_folders(tmp_path, saved):
    a = fake_run(tmp_path / "first", "maddpg", 0, [0.0, 0.2])
    b = fake_run(tmp_path / "second", "maddpg", 0, [0.0, 0.4])
    assert cli("plot", str(a), str(b), "--out", str(tmp_path / "x.png")).returncode == 0
    assert [t.get_text() for t in saved[0].legends[0].get_texts()] == [
        "maddpg_3v3_s0 (first)",
        "maddpg_3v3_s0 (second)",
    ]


def test_plot_refuses_what_it_cannot_draw_and_keeps_what_exists(tmp_path):
    line = one_error_line(cli("plot", str(tmp_path), "--out", str(tmp_path / "x.png")))
    assert line == f"error: {tmp_path}: no eval.parquet (a run folder of `python -m pipeline train`)"
    run = fake_run(tmp_path / "m3", "maddpg", 0, [0.0])
    (tmp_path / "mine.png").write_text("keep me\n")
    line = one_error_line(cli("plot", str(run), "--out", str(tmp_path / "mine.png")))
    assert line == f"error: --out {tmp_path / 'mine.png'}: exists; --force overwrites it, or give another --out"
    assert (tmp_path / "mine.png").read_text() == "keep me\n"
    assert not (tmp_path / "x.png").exists()
