"""An episode recording opens in Rerun's web viewer, in headless Chromium, in its blueprint's
layout: the arena view shows both teams (where the blueprint puts it), which the viewer's
welcome screen does not. About 15-40 s; skipped without Chromium, which `make browser-test`
installs (and there a missing Chromium fails the test instead: WEB_VIEWER_TEST=required).
"""

from __future__ import annotations

import os

import pytest
from web_viewer import RERUN, capture, chromium, example_recording

REQUIRED = os.environ.get("WEB_VIEWER_TEST") == "required"


@pytest.fixture
def browser_ready():
    missing = (
        "no chromium on PATH (`make browser-test` apt-get installs it)"
        if chromium() is None
        else f"no rerun CLI at {RERUN}"
        if not RERUN.exists()
        else None
    )
    if missing:
        if REQUIRED:
            pytest.fail(missing)
        pytest.skip(missing)


def test_the_web_viewer_shows_the_arena(browser_ready, tmp_path):
    rrd = example_recording(tmp_path / "episode.rrd")
    shot = capture(rrd, budget=180.0)  # bounds a hung browser; a loaded machine needs > 40 s
    (tmp_path / "viewer.png").write_bytes(shot.png)  # to look at when this fails
    (tmp_path / "welcome.png").write_bytes(shot.bare_png)
    where = f"(screenshots in {tmp_path})"
    # The welcome screen rendered (WebGL works) and the check tells it from the arena.
    assert shot.bare_stats.rendered(), f"the viewer drew nothing: {shot.bare_stats} {where}"
    assert not shot.bare_stats.shows_arena(), f"{shot.bare_stats} {where}"
    assert shot.stats.shows_arena(), f"no arena with both teams: {shot.stats} {where}"
    assert shot.stats.colors > shot.bare_stats.colors, where


def test_the_committed_screenshot_shows_the_arena():
    """results/recordings/examples/viewer.png (written by `python tests/record/web_viewer.py`)
    is the blueprint's layout: one large arena with both teams."""
    from web_viewer import SCREENSHOT, stats

    if not SCREENSHOT.exists():
        pytest.skip(f"no {SCREENSHOT}")
    assert SCREENSHOT.stat().st_size < 300_000
    assert stats(SCREENSHOT.read_bytes()).shows_arena()
