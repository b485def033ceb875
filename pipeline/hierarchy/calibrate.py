"""Win/draw/loss of macro-level reference policies over a low level (DESIGN.md sections 3, 6).

Each arena of one MacroBatch plays one episode (autoreset off), so 1,000 episodes are one batch
run to the end. `python -m pipeline calibrate --macro` prints the table; the expert was tuned on
seed 1 and is reported on CALIBRATION_SEED. Win rates there (1,000 episodes, no obstacles,
3v3 / 5v5 / 10v10, scripted low level):

    setting                        expert          escape_then_chase(90)  chase_fire      random
    interval 5                     .51 .45 .27     .57 .53 .22            .09 .06 .05     .02 .00 .00
    interval 5, fire_interrupt     .88 .93 .92     .88 .91 .83            .51 .55 .69     .31 .28 .20
    interval 1                     .86 .88 .91     .85 .84 .74            .51 .58 .73     .00 .00 .00

Without the interrupt a UAV under Chase cannot shoot until the next decision, up to four steps
after its target entered the sector, and every macro script loses its edge.
"""

from __future__ import annotations

import time

import numpy as np

from pipeline.env import SwarmConfig, rollout
from pipeline.env.rng import CALIBRATION_SEED
from pipeline.hierarchy.macros import NUM_MACROS
from pipeline.hierarchy.references import REFERENCES, MacroPolicy
from pipeline.hierarchy.runner import LowLevel, MacroBatch
from pipeline.hierarchy.scripted import scripted_low_level


def play_macro(
    cfg: SwarmConfig,
    policy: MacroPolicy,
    episodes: int = 1000,
    seed: int = CALIBRATION_SEED,
    interval: int = 5,
    low_level: LowLevel = scripted_low_level,
    **batch_options,
) -> dict:
    """Play `episodes` episodes (arenas 0..episodes-1 of stream `seed`); return rates and the
    share of agent-decisions given to each macro. `batch_options` go to MacroBatch."""
    sim = MacroBatch(cfg, num_envs=episodes, seed=seed, interval=interval, autoreset=False, **batch_options)
    counts = np.zeros(NUM_MACROS, np.int64)

    def count(decision: rollout.Decision) -> None:  # the macros chosen, available or not
        counts[:] += np.bincount(decision.choices[decision.live], minlength=NUM_MACROS)

    stats = rollout.play(
        sim, lambda view: policy(cfg, view.swarm, view.macro_mask), on_decision=count, low_level=low_level
    )
    return {
        "n_per_team": cfg.n_per_team,
        "obstacles": cfg.obstacles,
        "interval": interval,
        **batch_options,
        "episodes": episodes,
        "seed": seed,
        **{key: stats[key] for key in ("win_rate", "draw_rate", "loss_rate", "mean_length")},
        "red_lost": stats["losses"],
        "blue_lost": stats["kills"],
        "macro_share": (counts / max(counts.sum(), 1)).round(3).tolist(),
    }


SETTINGS = (
    {"interval": 5, "fire_interrupt": False},  # DESIGN.md as written (the default)
    {"interval": 5, "fire_interrupt": True},  # Fire preempts the chosen macro when available
    {"interval": 1, "fire_interrupt": False},  # a decision every step
)


def settings_table(
    episodes: int = 1000,
    scales=(3, 5, 10),
    settings=SETTINGS,
    policies=tuple(REFERENCES),
    obstacles: bool = False,
    seed: int = CALIBRATION_SEED,
    verbose: bool = False,
) -> list[dict]:
    """`play_macro` for every setting x scale x reference policy."""
    rows = []
    for options in settings:
        for n in scales:
            cfg = SwarmConfig(n_per_team=n, obstacles=obstacles)
            for name in policies:
                t0 = time.perf_counter()
                row = {"policy": name, **play_macro(cfg, REFERENCES[name], episodes, seed, **options)}
                row["seconds"] = round(time.perf_counter() - t0, 1)
                rows.append(row)
                if verbose:
                    print(_line(row), flush=True)
    return rows


def _line(row: dict) -> str:
    return (
        f"{row['policy']:>18} {row['n_per_team']:>2}v{row['n_per_team']:<2} interval={row['interval']} "
        f"interrupt={int(row.get('fire_interrupt', False))}  win {row['win_rate']:.3f}  draw "
        f"{row['draw_rate']:.3f}  loss {row['loss_rate']:.3f}  len {row['mean_length']:.0f}"
    )
