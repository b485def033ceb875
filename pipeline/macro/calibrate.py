"""Win/draw/loss of macro-level reference policies over a low level (DESIGN.md sections 3, 6).

Each arena of one MacroBatch plays one episode (autoreset off), so 1,000 episodes are one batch
run to the end. `python -m pipeline.macro.calibrate` prints the table; the expert was tuned on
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

from pipeline.env import SwarmConfig
from pipeline.env.calibrate import CALIBRATION_SEED

from .macros import NUM_MACROS
from .references import REFERENCES, MacroPolicy
from .runner import LowLevel, MacroBatch
from .scripted import scripted_low_level


def play_macro(cfg: SwarmConfig, policy: MacroPolicy, episodes: int = 1000, seed: int = CALIBRATION_SEED,
               interval: int = 5, low_level: LowLevel = scripted_low_level, **batch_options) -> dict:
    """Play `episodes` episodes (arenas 0..episodes-1 of stream `seed`); return rates and the
    share of agent-decisions given to each macro. `batch_options` go to MacroBatch."""
    sim = MacroBatch(cfg, num_envs=episodes, seed=seed, interval=interval, autoreset=False, **batch_options)
    view = sim.reset()
    done = np.zeros(episodes, bool)
    counts = np.zeros(NUM_MACROS, np.int64)
    while not done.all():
        macros = policy(cfg, view.swarm, view.macro_mask)
        live = view.alive & ~done[:, None]
        counts += np.bincount(np.asarray(macros)[live], minlength=NUM_MACROS)
        out = sim.step(macros, low_level)
        done |= out.done
        view = out.view
    return {
        "n_per_team": cfg.n_per_team, "obstacles": cfg.obstacles, "interval": interval, **batch_options,
        "episodes": episodes, "seed": seed,
        "win_rate": float(np.mean(out.outcome > 0)), "draw_rate": float(np.mean(out.outcome == 0)),
        "loss_rate": float(np.mean(out.outcome < 0)), "mean_length": float(out.length.mean()),
        "red_lost": float(out.red_lost.mean()), "blue_lost": float(out.blue_lost.mean()),
        "macro_share": (counts / max(counts.sum(), 1)).round(3).tolist(),
    }


SETTINGS = (
    {"interval": 5, "fire_interrupt": False},   # DESIGN.md as written (the default)
    {"interval": 5, "fire_interrupt": True},    # Fire preempts the chosen macro when available
    {"interval": 1, "fire_interrupt": False},   # a decision every step
)


def settings_table(episodes: int = 1000, scales=(3, 5, 10), settings=SETTINGS, policies=tuple(REFERENCES),
                   obstacles: bool = False, seed: int = CALIBRATION_SEED, verbose: bool = False) -> list[dict]:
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
    return (f"{row['policy']:>18} {row['n_per_team']:>2}v{row['n_per_team']:<2} interval={row['interval']} "
            f"interrupt={int(row.get('fire_interrupt', False))}  win {row['win_rate']:.3f}  draw "
            f"{row['draw_rate']:.3f}  loss {row['loss_rate']:.3f}  len {row['mean_length']:.0f}")


def main(argv=None) -> None:
    """python -m pipeline.macro.calibrate [--episodes N] [--seed S] [--obstacles] [--csv PATH]"""
    import argparse
    import csv

    p = argparse.ArgumentParser(description=main.__doc__)
    p.add_argument("--episodes", type=int, default=1000)
    p.add_argument("--seed", type=int, default=CALIBRATION_SEED)
    p.add_argument("--obstacles", action="store_true")
    p.add_argument("--csv", default=None, help="also write the rows to this CSV file")
    args = p.parse_args(argv)
    rows = settings_table(args.episodes, obstacles=args.obstacles, seed=args.seed, verbose=True)
    if args.csv:
        with open(args.csv, "w", newline="") as f:
            w = csv.DictWriter(f, fieldnames=list(rows[0]))
            w.writeheader()
            w.writerows(rows)


if __name__ == "__main__":
    main()
