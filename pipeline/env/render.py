"""Pictures of one arena from a snapshot (DESIGN.md section 9), with matplotlib's Agg backend.

`draw_arena` draws onto any Axes (the paper figures 4 and 5 compose it into their own layouts);
`render_arena` wraps it into a stand-alone RGB frame. No pyplot: figures are built directly so
rendering holds no global state and works in worker processes without a display.
"""

from __future__ import annotations

import os
import sys
import warnings
from typing import Any, Mapping, Sequence

import matplotlib
import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.collections import PatchCollection
from matplotlib.figure import Figure
from matplotlib.patches import Circle, Wedge

from pipeline.env.config import SwarmConfig

TEAM_COLORS = ("#d62728", "#1f77b4")  # red, blue
OBSTACLE_COLOR = "0.55"
HEADING_FRACTION = 0.04  # arrow length as a fraction of the arena width


def draw_arena(ax, snapshot: Mapping[str, Any], cfg: SwarmConfig, labels: Any = None) -> None:
    """Draw the arena of `snapshot` onto `ax`: obstacles, attack sectors, UAVs, labels.

    snapshot: team (M,), pos (M, 2) m, heading (M,) rad, alive (M,) bool, obstacles (K, 3).
    labels: text per red UAV, a sequence indexed by red index or a mapping from red index or
    agent name ("red_0") to text; None or "" draws nothing. Only alive UAVs are labelled.
    The axes limits are set to the whole arena; callers may zoom afterwards.
    """
    team = np.asarray(snapshot["team"])
    pos = np.asarray(snapshot["pos"], float)
    heading = np.asarray(snapshot["heading"], float)
    alive = np.asarray(snapshot["alive"], bool)
    obstacles = np.asarray(snapshot["obstacles"], float).reshape(-1, 3)

    if len(obstacles):
        ax.add_collection(
            PatchCollection(
                [Circle((x, y), r) for x, y, r in obstacles],
                facecolor=OBSTACLE_COLOR,
                edgecolor="0.35",
                linewidth=0.8,
                zorder=1,
            )
        )

    half_deg = cfg.attack_angle_deg / 2
    arrow = HEADING_FRACTION * 2 * cfg.arena_half
    for side, color in enumerate(TEAM_COLORS):
        live = (team == side) & alive
        dead = (team == side) & ~alive
        if live.any():
            h_deg = np.degrees(heading[live])
            ax.add_collection(
                PatchCollection(
                    [Wedge(tuple(p), cfg.attack_range, h - half_deg, h + half_deg) for p, h in zip(pos[live], h_deg)],
                    facecolor=color,
                    edgecolor=color,
                    alpha=0.15,
                    linewidth=0.5,
                    zorder=2,
                )
            )
            ax.scatter(pos[live, 0], pos[live, 1], s=18, color=color, zorder=4)
            ax.quiver(
                pos[live, 0],
                pos[live, 1],
                arrow * np.cos(heading[live]),
                arrow * np.sin(heading[live]),
                color=color,
                angles="xy",
                scale_units="xy",
                scale=1,
                width=0.006,
                zorder=4,
            )
        if dead.any():
            ax.scatter(pos[dead, 0], pos[dead, 1], marker="x", s=30, color=color, alpha=0.35, linewidths=1.2, zorder=3)

    red = np.flatnonzero(team == 0)
    for i, text in _label_items(labels, len(red)):
        k = red[i]
        if alive[k]:
            ax.annotate(
                text, pos[k], xytext=(5, 5), textcoords="offset points", fontsize=7, color=TEAM_COLORS[0], zorder=5
            )

    a = cfg.arena_half
    ax.set_xlim(-a, a)
    ax.set_ylim(-a, a)
    ax.set_aspect("equal")
    ax.tick_params(labelsize=6)


def render_arena(
    snapshot: Mapping[str, Any],
    cfg: SwarmConfig,
    size_px: int = 512,
    labels: Any = None,
    title: str | None = None,
    extent: float | None = None,
) -> np.ndarray:
    """-> (size_px, size_px, 3) uint8 picture of the arena, titled with the step t.

    extent: half-width of the square shown around the origin, m (default: the whole arena;
    the action mostly stays within the start lines, so e.g. 2500 shows it larger)."""
    dpi = 100
    fig = Figure(figsize=(size_px / dpi, size_px / dpi), dpi=dpi)
    canvas = FigureCanvasAgg(fig)
    ax = fig.add_axes((0.09, 0.06, 0.88, 0.86))
    draw_arena(ax, snapshot, cfg, labels=labels)
    if extent is not None:
        ax.set_xlim(-extent, extent)
        ax.set_ylim(-extent, extent)
    step = f"t = {int(snapshot['t'])}"
    ax.set_title(f"{title}   {step}" if title else step, fontsize=9)
    canvas.draw()
    return np.asarray(canvas.buffer_rgba())[..., :3].copy()


def _label_items(labels: Any, n: int) -> list[tuple[int, str]]:
    """(red index, text) pairs from a sequence or a mapping keyed by index or "red_i"."""
    if labels is None:
        return []
    if isinstance(labels, Mapping):
        pairs = [(int(k.rsplit("_", 1)[1]) if isinstance(k, str) else int(k), v) for k, v in labels.items()]
    elif isinstance(labels, (Sequence, np.ndarray)) and not isinstance(labels, str):
        pairs = list(enumerate(labels))
    else:
        raise TypeError(f"labels must be a sequence or a mapping, got {type(labels).__name__}")
    for i, _ in pairs:
        if not 0 <= i < n:
            raise ValueError(f"label for red UAV {i}, but there are {n}")
    return [(i, str(v)) for i, v in pairs if v is not None and str(v) != ""]


class LiveWindow:
    """`render_mode="human"`: each frame shown in a matplotlib window as the episode runs, at
    most `fps` frames a second. Without a display (a headless machine, or a non-interactive
    backend such as Agg) it warns once and shows nothing: record the episode instead
    (`python -m pipeline record`) and open it in Rerun's web viewer."""

    def __init__(self, fps: float):
        self.interval = 1.0 / fps
        self._plt = None
        self._image = None
        display = sys.platform in ("darwin", "win32") or bool(
            os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY")
        )
        backend = matplotlib.get_backend().lower()
        if not display or backend in NON_INTERACTIVE:
            warnings.warn(
                f"render_mode='human': no display to show a window on (DISPLAY unset or matplotlib "
                f"backend {backend!r}); nothing is shown. Use render_mode='rgb_array', or record the "
                f"episode (python -m pipeline record) and open it with `rerun FILE --web-viewer`",
                stacklevel=3,
            )
            return
        import matplotlib.pyplot as plt  # only for a window: pyplot holds global state

        self._plt = plt
        plt.ion()

    def show(self, frame: np.ndarray) -> None:
        if self._plt is None:
            return
        if self._image is None:
            fig, ax = self._plt.subplots(num="uav_swarm_v0")
            ax.set_axis_off()
            self._image = ax.imshow(frame)
        else:
            self._image.set_data(frame)
        self._plt.pause(self.interval)

    def close(self) -> None:
        if self._plt is not None and self._image is not None:
            self._plt.close(self._image.figure)
        self._image = None


NON_INTERACTIVE = {"agg", "pdf", "ps", "svg", "pgf", "cairo", "template", "module://matplotlib_inline.backend_inline"}
