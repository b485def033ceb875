"""The screenshot of docs/usage.md, and the helpers of test_web_viewer.py (the code itself is
`pipeline.record.web_viewer`, which `python -m pipeline view` runs too):

    .venv/bin/python tests/record/web_viewer.py viewer.png                 # the example episode
    .venv/bin/python tests/record/web_viewer.py viewer.png --rrd FILE.rrd  # another recording
    .venv/bin/python tests/record/web_viewer.py results/recordings/examples/viewer.png   # the committed one

The output is named every time: the committed screenshot is replaced only when asked for.
"""

from __future__ import annotations

import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
if str(ROOT) not in sys.path:  # run as a script, from anywhere
    sys.path.insert(0, str(ROOT))

from pipeline.record.web_viewer import (  # noqa: E402  (the path above first)
    RERUN,
    chromium,
    save_screenshot,
    stats,
)

SCREENSHOT = ROOT / "results" / "recordings" / "examples" / "viewer.png"
__all__ = ["RERUN", "SCREENSHOT", "chromium", "example_recording", "stats"]


def example_recording(path: Path) -> Path:
    """5v5 with obstacles, seeded random red against the heuristic blue: 200 steps, and both
    teams still flying in the last frame (which the viewer opens at), red labelled."""
    from pipeline.env import SwarmConfig
    from pipeline.record import make_policy, play_episode, write_recording

    cfg = SwarmConfig(n_per_team=5, obstacles=True)
    trace = play_episode(cfg, make_policy(cfg, "random", 0), seed=0)
    return write_recording(trace, cfg, path)


def main(argv: list[str] | None = None) -> int:
    """Write the example episode (with its blueprint) to a temporary file, open it in the web
    viewer in headless Chromium, and save the screenshot."""
    import argparse

    p = argparse.ArgumentParser(description=main.__doc__)
    p.add_argument("out", type=Path, help=f"the PNG to write (the committed one: {SCREENSHOT.relative_to(ROOT)})")
    p.add_argument("--rrd", type=Path, help="show this recording instead of the example")
    args = p.parse_args(argv)
    with tempfile.TemporaryDirectory() as tmp:
        rrd = args.rrd or example_recording(Path(tmp) / "example.rrd")
        try:
            shot = save_screenshot(rrd, args.out)
        except RuntimeError as err:
            print(err, file=sys.stderr)
            return 1
    print(f"wrote {args.out} ({args.out.stat().st_size // 1024} KiB, {shot.seconds:.0f} s): {shot.stats}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
