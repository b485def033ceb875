"""`python -m pipeline view`: a recording in Rerun's web viewer, served on 127.0.0.1 only.

    python -m pipeline view results/recordings/examples/pursuit_3v3_obstacles.rrd   # prints the URL
    python -m pipeline view FILE.rrd --screenshot viewer.png                         # headless

Without --screenshot it serves the file until Ctrl-C (or SIGTERM); with it, it opens the page
in headless Chromium, waits until the arena shows both teams and writes the screenshot
(`pipeline.record.web_viewer`, the code of the browser test). Either way every process it
started (the `rerun` launcher, the viewer it runs as a child, Chromium) is gone when it ends.
"""

from __future__ import annotations

import argparse
import signal
import sys
from pathlib import Path

from pipeline.core.errors import UserError


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("rrd", type=Path, metavar="FILE.rrd", help="the recording (`python -m pipeline record`)")
    p.add_argument(
        "--screenshot", type=Path, metavar="PNG", help="headless: write the viewer's screenshot here and stop"
    )
    p.add_argument("--force", action="store_true", help="overwrite the --screenshot PNG if it exists")
    p.add_argument("--timeout", type=float, default=120.0, help="seconds the headless viewer may take (default 120)")


def run(args: argparse.Namespace) -> int:
    # numpy and the viewer's helpers load here, not when the parser is built: --help answers at once
    from pipeline.record.web_viewer import RERUN, save_screenshot, web_viewer

    if not args.rrd.is_file():
        raise UserError(f"{args.rrd}: no such file")
    if not RERUN.exists():
        raise UserError(f"no rerun CLI at {RERUN} (make install)")
    # SIGTERM unwinds like Ctrl-C, so the with-blocks below stop what they started
    signal.signal(signal.SIGTERM, lambda *_: sys.exit(128 + signal.SIGTERM))
    if args.screenshot is not None:
        if args.screenshot.exists() and not args.force:
            raise UserError(f"--screenshot {args.screenshot}: exists; --force overwrites it, or give another PNG")
        try:
            shot = save_screenshot(args.rrd, args.screenshot, budget=args.timeout)
        except FileNotFoundError as err:  # no Chromium
            raise UserError(str(err)) from None
        except (RuntimeError, TimeoutError) as err:
            raise UserError(f"{args.rrd}: {err}") from None
        print(f"wrote {args.screenshot} ({shot.seconds:.0f} s)")
        return 0
    try:
        with web_viewer(args.rrd) as viewer:
            print(f"the web viewer: {viewer.url}", flush=True)
            print("Ctrl-C stops it", flush=True)
            viewer.process.wait()
    except (RuntimeError, TimeoutError) as err:
        raise UserError(f"{args.rrd}: {err}") from None
    except KeyboardInterrupt:
        pass
    return 0
