"""`python -m pipeline view FILE.rrd` (issue 35): serves the recording to the web viewer on
127.0.0.1 and, when stopped, leaves no process holding its ports (the `rerun` launcher runs
the viewer as a child). Its `--screenshot` in headless Chromium: tests/record/test_web_viewer.py."""

from __future__ import annotations

import os
import re
import signal
import socket
import subprocess
import sys
import urllib.request

import pytest
from cli_helpers import REPO, cli
from test_cli_errors import one_error_line

from pipeline.record.web_viewer import RERUN


@pytest.fixture(scope="module")
def rrd(tmp_path_factory):
    out = tmp_path_factory.mktemp("view") / "episode.rrd"
    assert cli("record", "--scale", "2", "--policy", "pursuit", "--out", str(out)).returncode == 0
    return out


def port_free(port: int) -> bool:
    with socket.socket() as s:
        try:
            s.bind(("127.0.0.1", port))
        except OSError:
            return False
    return True


@pytest.mark.skipif(not RERUN.exists(), reason=f"no rerun CLI at {RERUN}")
def test_view_serves_on_localhost_and_stopping_it_frees_the_ports(rrd):
    proc = subprocess.Popen(
        [sys.executable, "-m", "pipeline", "view", str(rrd)],
        cwd=REPO,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env={**os.environ, "PYTHONPATH": str(REPO)},
    )
    try:
        line = proc.stdout.readline()
        assert line.startswith("the web viewer: http://127.0.0.1:"), line + proc.stderr.read()
        # the viewer's page, and the recording it fetches (served by `view` itself)
        web, files = (int(p) for p in re.findall(r"127\.0\.0\.1(?::|%3A)(\d+)", line))
        with urllib.request.urlopen(f"http://127.0.0.1:{web}/", timeout=10) as page:
            assert page.status == 200
        assert not port_free(web) and not port_free(files)
        proc.send_signal(signal.SIGTERM)  # as a service manager or `kill` stops it
        proc.wait(timeout=30)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert port_free(web) and port_free(files)  # the viewer child is gone too


def test_view_of_what_is_no_recording(tmp_path):
    line = one_error_line(cli("view", str(tmp_path / "none.rrd")))
    assert line == f"error: {tmp_path / 'none.rrd'}: no such file"


def test_view_screenshot_keeps_an_existing_png(rrd, tmp_path):
    png = tmp_path / "viewer.png"
    png.write_bytes(b"mine")
    line = one_error_line(cli("view", str(rrd), "--screenshot", str(png)))
    assert line == f"error: --screenshot {png}: exists; --force overwrites it, or give another PNG"
    assert png.read_bytes() == b"mine"
