"""An episode recording opens in Rerun's web viewer (`python -m pipeline view --screenshot`),
in headless Chromium, in its blueprint's layout: the arena view shows both teams (where the
blueprint puts it), which the viewer's welcome screen does not. About 15-40 s; skipped without
Chromium, which `make browser-test` installs (and there a missing Chromium fails the test
instead: WEB_VIEWER_TEST=required). tests/test_cli_view.py serves a recording without a browser.
"""

from __future__ import annotations

import os
import signal
import urllib.error
import urllib.request

import pytest
from web_viewer import RERUN, SCREENSHOT, chromium, example_recording, stats

from pipeline.cli import main
from pipeline.record import web_viewer as viewer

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


def test_view_screenshot_shows_the_arena(browser_ready, tmp_path, monkeypatch, capsys):
    """`python -m pipeline view FILE.rrd --screenshot PNG` as a user runs it, in-process so
    that the test sees the capture (the suite's one Chromium session): the viewer's welcome
    screen first (`bare`, which the command skips), then the recording."""
    rrd = example_recording(tmp_path / "episode.rrd")
    shots, capture = [], viewer.capture

    def capture_with_welcome(rrd, budget, bare):
        shots.append(capture(rrd, budget=budget, bare=True))
        return shots[-1]

    monkeypatch.setattr(viewer, "capture", capture_with_welcome)
    png = tmp_path / "viewer.png"
    sigterm = signal.getsignal(signal.SIGTERM)  # `view` makes SIGTERM unwind; not this worker's
    try:
        # bounds a hung browser; a loaded machine needs > 40 s
        assert main(["view", str(rrd), "--screenshot", str(png), "--timeout", "180"]) == 0
    finally:
        signal.signal(signal.SIGTERM, sigterm)
    assert capsys.readouterr().out.startswith(f"wrote {png} (")
    (shot,) = shots
    (tmp_path / "welcome.png").write_bytes(shot.bare_png)  # to look at when this fails
    where = f"(screenshots in {tmp_path})"
    # The welcome screen rendered (WebGL works) and the check tells it from the arena.
    assert shot.bare_stats.rendered(), f"the viewer drew nothing: {shot.bare_stats} {where}"
    assert not shot.bare_stats.shows_arena(), f"{shot.bare_stats} {where}"
    assert shot.stats.shows_arena(), f"no arena with both teams: {shot.stats} {where}"
    assert shot.stats.colors > shot.bare_stats.colors, where
    # what the command wrote: the small PNG of that screen, still showing the arena
    written = png.read_bytes()
    assert written[:8] == b"\x89PNG\r\n\x1a\n" and len(written) < 300_000
    assert stats(written).shows_arena(), f"{stats(written)} {where}"


def test_the_committed_screenshot_shows_the_arena():
    """results/recordings/examples/viewer.png (written by `python tests/record/web_viewer.py`)
    is the blueprint's layout: one large arena with both teams."""
    if not SCREENSHOT.exists():
        pytest.skip(f"no {SCREENSHOT}")
    assert SCREENSHOT.stat().st_size < 300_000
    assert stats(SCREENSHOT.read_bytes()).shows_arena()


def test_the_recording_is_served_to_the_page_alone(tmp_path):
    """The viewer's page fetches the recording from `serve_file` (rerun given the file itself
    polls it, a core for as long as it serves): its bytes, readable from the page's origin;
    nothing else of its folder."""
    rrd = tmp_path / "my episode.rrd"
    rrd.write_bytes(b"RRF2 not really")
    (tmp_path / "secret.txt").write_text("no")
    with viewer.serve_file(rrd) as url:
        assert url.startswith("http://127.0.0.1:") and url.endswith("/my%20episode.rrd")
        with urllib.request.urlopen(url, timeout=10) as answer:
            assert answer.read() == rrd.read_bytes()
            assert answer.headers["Access-Control-Allow-Origin"] == "*"
        for other in ("/secret.txt", "/", "/../secret.txt"):
            with pytest.raises(urllib.error.HTTPError, match="404"):
                urllib.request.urlopen(url.rsplit("/", 1)[0] + other, timeout=10)
    with pytest.raises(urllib.error.URLError):  # stopped with the block
        urllib.request.urlopen(url, timeout=5)
