"""The arena renderer: a real picture, both teams visible, obstacles, labels, reusable axes."""

import warnings

import numpy as np
import pytest
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from pipeline.env import SwarmBatch, SwarmConfig, parallel_env
from pipeline.env.render import draw_arena, render_arena

CFG = SwarmConfig(n_per_team=3, obstacles=True)


def snapshot(cfg=CFG, seed=0):
    sim = SwarmBatch(cfg, num_envs=1, seed=seed)
    sim.reset()
    return sim.snapshot(0)


def count(img, kind):
    r, g, b = (img[..., c].astype(int) for c in range(3))
    if kind == "red":
        return int(((r > 150) & (g < 100) & (b < 100)).sum())
    if kind == "blue":
        return int(((b > 150) & (r < 100)).sum())
    # the obstacle fill: mid grey, equal channels
    return int(((abs(r - g) < 6) & (abs(g - b) < 6) & (r > 120) & (r < 160)).sum())


def test_frame_is_a_picture_of_both_teams():
    img = render_arena(snapshot(), CFG, size_px=400, labels=["Cruise", None, "Fire"], title="3v3")
    assert img.shape == (400, 400, 3) and img.dtype == np.uint8
    assert img.std() > 0
    assert count(img, "red") > 20 and count(img, "blue") > 20


def test_obstacles_are_drawn():
    snap = snapshot()
    bare = dict(snap, obstacles=np.zeros((0, 3)))
    with_obst, without = render_arena(snap, CFG), render_arena(bare, CFG)
    assert count(with_obst, "grey") > count(without, "grey") + 500


def test_dead_uavs_and_label_forms():
    snap = snapshot()
    snap["alive"][[0, 4]] = False
    for labels in (None, {"red_1": "Chase"}, {2: "Escape"}, ("a", "b", "c")):
        img = render_arena(snap, CFG, labels=labels, extent=2500)
        assert img.shape == (512, 512, 3)
    with pytest.raises(ValueError):
        render_arena(snap, CFG, labels={5: "x"})


def test_draw_arena_onto_given_axes():
    fig = Figure(figsize=(6, 3))
    FigureCanvasAgg(fig)
    axes = fig.subplots(1, 2)
    for ax, seed in zip(axes, (0, 1)):
        draw_arena(ax, snapshot(seed=seed), CFG, labels=["x", "y", "z"])
    assert axes[0].get_xlim() == (-CFG.arena_half, CFG.arena_half)
    assert len(axes[0].collections) > 0


def test_env_render():
    env = parallel_env(CFG, render_mode="rgb_array")
    env.reset(seed=3)
    env.render_labels = ["Chase", "Fire", "Escape"]
    img = env.render()
    assert img.shape[2] == 3 and img.dtype == np.uint8 and count(img, "red") > 0
    plain = parallel_env(CFG)
    plain.reset(seed=0)
    with pytest.warns(UserWarning):
        assert plain.render() is None
    with pytest.raises(ValueError, match="render_mode"):
        parallel_env(CFG, render_mode="ansi")
    assert env.render(0, mode="ignored").shape == img.shape  # RLlib passes arguments


def test_human_render_without_a_display_warns_once_and_does_not_crash(monkeypatch):
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    env = parallel_env(CFG, render_mode="human")
    env.reset(seed=0)
    with pytest.warns(UserWarning, match="no display"):
        assert env.render() is None
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # once only
        env.step({a: 0 for a in env.agents})
        assert env.render() is None
    env.close()
