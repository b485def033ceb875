"""Rerun's web viewer in headless Chromium: serve a recording on 127.0.0.1, load it, take a
screenshot (`python -m pipeline view`, and the browser test tests/record/test_web_viewer.py).

Chromium is driven over the DevTools protocol on a pipe (`--remote-debugging-pipe`: JSON
messages, each ending in a NUL byte, on its file descriptors 3 and 4), so nothing beyond the
standard library, numpy and Pillow is needed. The viewer draws with WebGL, which headless
Chromium renders in software (SwiftShader); on two busy cores a load takes 10-30 s. The venv's
`rerun` is a Python launcher that runs the real viewer as its child, so both it and Chromium
run in process groups of their own, killed whole when they are done with (stopping the
launcher alone leaves the child holding its ports).

The page fetches the recording itself, over HTTP from a server of this process (`serve_file`):
`rerun FILE --web-viewer` (0.41) keeps polling a file it was given, a whole core for as long
as it serves, which is what `view` does until stopped; given an http:// URL, it only hosts
the viewer's page.
"""

from __future__ import annotations

import base64
import fcntl
import http.server
import io
import json
import os
import select
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import threading
import time
import urllib.parse
import urllib.request
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path

import numpy as np

RERUN = Path(sys.executable).parent / "rerun"
SIZE = (1280, 800)
CHROMIUM_FLAGS = (
    "--headless=new",
    "--no-sandbox",
    "--disable-dev-shm-usage",
    "--no-first-run",
    "--no-default-browser-check",
    "--disable-extensions",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
    "--mute-audio",
    "--hide-scrollbars",
    # WebGL in software: the viewer needs a GL context and there is no GPU.
    "--use-gl=angle",
    "--use-angle=swiftshader",
    "--enable-unsafe-swiftshader",
    "--ignore-gpu-blocklist",
    # The viewer's wasm runs on the baseline compiler alone: no optimising recompile of
    # ~30 MB competing for the cores while the page loads.
    "--js-flags=--no-wasm-tier-up",
)

# The arena's team colours are pipeline.record.episode.COLORS, red (220, 50, 47) and blue
# (38, 110, 220). A pixel counts as red (blue) when its red (blue) channel exceeds both others
# by TINT: the points, arrows and red labels by far, the half-transparent sectors too, the
# greys of the bounds and the obstacles not at all.
TINT = 60
# Where the blueprint puts the arena view (the left two thirds, below the top bar and above
# the time panel), as fractions of the page: (left, top, right, bottom). The team colours are
# counted there only, since the viewer's own widgets are blue too (the welcome screen's
# highlighted "Welcome to rerun" lies above and left of this box).
ARENA_BOX = (0.08, 0.12, 0.60, 0.94)
# The arena's bounds are a grey square (episode.OBSTACLE_COLOR): in the blueprint's layout its
# side spans nearly the page's height; in rerun's automatic layout (a grid of small views, the
# arena one of them) it is a third of that. Its side is measured as the longest straight run
# of dark grey pixels in the left two thirds of the page (the view's column).
ARENA_COLUMN = (0.0, 0.04, 0.66, 0.97)
MIN_ARENA_SIDE = 0.6  # of the page's height


def chromium() -> str | None:
    """The Chromium executable ($CHROMIUM, or chromium on PATH), or None."""
    for name in (os.environ.get("CHROMIUM"), "chromium", "chromium-browser", "google-chrome"):
        if name and (path := shutil.which(name)):
            return path
    return None


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


# ---- the viewer -------------------------------------------------------------------------


@dataclass(frozen=True)
class Viewer:
    process: subprocess.Popen
    web_port: int
    file_url: str  # where the page fetches the recording from (`serve_file`)

    @property
    def url(self) -> str:
        """The web viewer, opening the recording."""
        return f"http://127.0.0.1:{self.web_port}/?url={urllib.parse.quote(self.file_url, safe='')}"

    @property
    def bare_url(self) -> str:
        """The web viewer with no recording: its welcome screen."""
        return f"http://127.0.0.1:{self.web_port}/"


def viewer_command(url: str, web_port: int = 9090) -> list[str]:
    """Host the web viewer on a local port only, for a recording at an http:// `url`."""
    return [str(RERUN), "--web-viewer", "--bind", "127.0.0.1", "--web-viewer-port", str(web_port), url]


class _OneFile(http.server.BaseHTTPRequestHandler):
    """GET /<name> answers the file's bytes, read at each request; anything else is a 404. The
    viewer's page lies on another port, hence the CORS header."""

    server: "_FileServer"

    def do_GET(self) -> None:
        if urllib.parse.unquote(self.path.split("?")[0]) != "/" + self.server.path.name:
            self.send_error(404)
            return
        body = self.server.path.read_bytes()
        self.send_response(200)
        self.send_header("Content-Type", "application/octet-stream")
        self.send_header("Content-Length", str(len(body)))
        self.send_header("Access-Control-Allow-Origin", "*")
        self.end_headers()
        self.wfile.write(body)

    def log_message(self, format: str, *args) -> None:
        pass  # the viewer's requests are not the user's business


class _FileServer(http.server.ThreadingHTTPServer):
    daemon_threads = True

    def __init__(self, path: Path):
        self.path = path
        super().__init__(("127.0.0.1", 0), _OneFile)


@contextmanager
def serve_file(rrd: str | os.PathLike) -> Iterator[str]:
    """`rrd` over HTTP on a free port of 127.0.0.1, until the block ends: its URL."""
    server = _FileServer(Path(rrd).resolve())
    thread = threading.Thread(target=server.serve_forever, name="rrd-server", daemon=True)
    thread.start()
    try:
        yield f"http://127.0.0.1:{server.server_address[1]}/{urllib.parse.quote(server.path.name)}"
    finally:
        server.shutdown()
        server.server_close()
        thread.join(timeout=5)


@contextmanager
def web_viewer(rrd: str | os.PathLike, timeout: float = 20.0) -> Iterator[Viewer]:
    """The web viewer on a free port, in a process group of its own (the venv's `rerun` is a
    Python launcher that runs the real binary as a child), for `rrd` served by this process:
    the whole group is killed and the file's server stopped on exit."""
    if not RERUN.exists():
        raise FileNotFoundError(f"no rerun CLI at {RERUN}")
    web = free_port()
    # BROWSER=true: rerun would open a browser on the URL; here it opens nothing.
    env = {**os.environ, "BROWSER": "true", "RUST_LOG": "warn"}
    with serve_file(rrd) as file_url, tempfile.TemporaryFile() as log:
        proc = subprocess.Popen(
            viewer_command(file_url, web),
            stdin=subprocess.DEVNULL,
            stdout=log,
            stderr=subprocess.STDOUT,
            env=env,
            start_new_session=True,
        )
        try:
            deadline = time.monotonic() + timeout
            while True:
                if proc.poll() is not None:
                    log.seek(0)
                    raise RuntimeError(
                        f"rerun exited with {proc.returncode}: {log.read().decode(errors='replace')[-2000:]}"
                    )
                try:
                    with urllib.request.urlopen(f"http://127.0.0.1:{web}/", timeout=2):
                        break
                except OSError:
                    if time.monotonic() > deadline:
                        raise TimeoutError(f"the web viewer did not answer on port {web} in {timeout} s")
                    time.sleep(0.2)
            yield Viewer(proc, web, file_url)
        finally:
            _kill_group(proc)


def _kill_group(proc: subprocess.Popen) -> None:
    """SIGTERM to the process group of `proc`, SIGKILL after 5 s."""
    for sig in (signal.SIGTERM, signal.SIGKILL):
        try:
            os.killpg(proc.pid, sig)
        except ProcessLookupError:
            break
        try:
            proc.wait(timeout=5)
            break
        except subprocess.TimeoutExpired:
            continue
    # The group may outlive its leader for a moment; it gets the SIGKILL regardless.
    try:
        os.killpg(proc.pid, signal.SIGKILL)
    except ProcessLookupError:
        pass
    if proc.poll() is None:
        proc.wait(timeout=5)


# ---- the browser ------------------------------------------------------------------------


class Browser:
    """Headless Chromium, one page at a time, driven over the DevTools protocol on a pipe."""

    def __init__(self, exe: str, size: tuple[int, int] = SIZE, timeout: float = 20.0):
        self.size = size
        self.session: str | None = None
        self.target: str | None = None
        self._buffer = b""
        self._next_id = 0
        self._events: list[dict] = []
        self._profile = tempfile.mkdtemp(prefix="chromium-profile-")
        from_chromium, theirs_out = os.pipe()
        theirs_in, to_chromium = os.pipe()
        # Chromium reads fd 3 and writes fd 4. Its ends go above both first, so that the
        # child's two dup2s cannot overwrite one another.
        hi_in = fcntl.fcntl(theirs_in, fcntl.F_DUPFD_CLOEXEC, 100)
        hi_out = fcntl.fcntl(theirs_out, fcntl.F_DUPFD_CLOEXEC, 100)
        os.close(theirs_in)
        os.close(theirs_out)

        def pipes_at_3_and_4() -> None:
            os.dup2(hi_in, 3)
            os.dup2(hi_out, 4)

        args = [
            exe,
            *CHROMIUM_FLAGS,
            "--remote-debugging-pipe",
            f"--user-data-dir={self._profile}",
            f"--window-size={size[0]},{size[1]}",
            "about:blank",
        ]
        try:
            self.process = subprocess.Popen(
                args,
                stdin=subprocess.DEVNULL,
                stdout=subprocess.DEVNULL,
                stderr=subprocess.DEVNULL,
                pass_fds=(3, 4),
                preexec_fn=pipes_at_3_and_4,
                start_new_session=True,
            )
        finally:
            os.close(hi_in)
            os.close(hi_out)
        self._in, self._out = from_chromium, to_chromium
        try:
            self.call("Target.getTargets", timeout=timeout)  # Chromium is up
        except BaseException:
            self.close()
            raise

    def call(self, method: str, timeout: float = 15.0, **params) -> dict:
        """Send one command (to the open page, once there is one) and wait for its answer."""
        self._next_id += 1
        msg = {"id": self._next_id, "method": method, "params": params}
        if self.session and not method.startswith("Target."):
            msg["sessionId"] = self.session
        os.write(self._out, json.dumps(msg).encode() + b"\0")
        deadline = time.monotonic() + timeout
        while True:
            for reply in self._read(deadline - time.monotonic()):
                if reply.get("id") == self._next_id:
                    if "error" in reply:
                        raise RuntimeError(f"{method}: {reply['error'].get('message', reply['error'])}")
                    return reply.get("result", {})
                if "method" in reply:
                    self._events.append(reply)
            if time.monotonic() > deadline:
                raise TimeoutError(f"Chromium did not answer {method} in {timeout:.0f} s")

    def _read(self, timeout: float) -> list[dict]:
        ready, _, _ = select.select([self._in], [], [], max(timeout, 0))
        if not ready:
            return []
        chunk = os.read(self._in, 1 << 20)
        if not chunk:
            raise RuntimeError(f"Chromium closed its pipe (exit code {self.process.poll()})")
        self._buffer += chunk
        *messages, self._buffer = self._buffer.split(b"\0")
        return [json.loads(m) for m in messages if m]

    def open(self, url: str, timeout: float = 20.0) -> None:
        """Show `url` in a new page, closing the last one; returns once it has loaded. (A new
        page, because the viewer's page holds up any navigation away from it.)"""
        if self.target is not None:
            self.call("Target.closeTarget", targetId=self.target)
            self.target = self.session = None
        self.target = self.call("Target.createTarget", url="about:blank")["targetId"]
        self.session = self.call("Target.attachToTarget", targetId=self.target, flatten=True)["sessionId"]
        self.call(
            "Emulation.setDeviceMetricsOverride",
            width=self.size[0],
            height=self.size[1],
            deviceScaleFactor=1,
            mobile=False,
        )
        self.call("Page.enable")
        self._events.clear()
        self.call("Page.navigate", url=url)
        self._wait_event("Page.loadEventFired", timeout)

    def _wait_event(self, method: str, timeout: float) -> dict:
        deadline = time.monotonic() + timeout
        while True:
            for event in self._events:
                if event.get("method") == method and event.get("sessionId") == self.session:
                    return event.get("params", {})
            if time.monotonic() > deadline:
                raise TimeoutError(f"no {method} from Chromium in {timeout:.0f} s")
            self._events += self._read(min(0.5, deadline - time.monotonic()))

    def screenshot(self, timeout: float = 30.0) -> bytes:
        """The page as PNG bytes."""
        return base64.b64decode(self.call("Page.captureScreenshot", format="png", timeout=timeout)["data"])

    def close(self) -> None:
        """Close Chromium (killing its process group if it does not go) and remove its profile."""
        try:
            if self.process.poll() is None:
                try:
                    os.write(self._out, json.dumps({"id": 0, "method": "Browser.close"}).encode() + b"\0")
                    self.process.wait(timeout=5)
                except (OSError, subprocess.TimeoutExpired):
                    pass
            _kill_group(self.process)
        finally:
            for fd in (self._in, self._out):
                try:
                    os.close(fd)
                except OSError:
                    pass
            shutil.rmtree(self._profile, ignore_errors=True)

    def __enter__(self) -> Browser:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


# ---- what a screenshot shows ------------------------------------------------------------


@dataclass(frozen=True)
class Stats:
    """Pixel statistics of a screenshot."""

    red: int  # red-tinted pixels in the arena view's box
    blue: int  # blue-tinted pixels there
    side: float  # the arena square's side drawn, as a fraction of the page's height
    colors: int  # distinct colours over the page (quantised to 5 bits a channel)

    def shows_arena(self, min_team_pixels: int = 100) -> bool:
        """One large arena, both teams drawn in it, where the blueprint puts it."""
        return self.red >= min_team_pixels and self.blue >= min_team_pixels and self.side >= MIN_ARENA_SIDE

    def rendered(self) -> bool:
        """The viewer drew its interface (a blank or loading page has a handful of colours)."""
        return self.colors > 40


def rgb(png: bytes) -> np.ndarray:
    from PIL import Image

    return np.asarray(Image.open(io.BytesIO(png)).convert("RGB"), np.int16)


def _crop(img: np.ndarray, box: tuple[float, float, float, float]) -> np.ndarray:
    h, w = img.shape[:2]
    return img[int(box[1] * h) : int(box[3] * h), int(box[0] * w) : int(box[2] * w)]


def _longest_run(mask: np.ndarray) -> int:
    """The longest run of True along any row of `mask`."""
    best = 0
    for row in mask:
        edges = np.diff(np.concatenate([[0], row.astype(np.int8), [0]]))
        starts, ends = np.flatnonzero(edges == 1), np.flatnonzero(edges == -1)
        if len(starts):
            best = max(best, int((ends - starts).max()))
    return best


def stats(png: bytes) -> Stats:
    img = rgb(png)
    r, g, b = _crop(img, ARENA_BOX).reshape(-1, 3).T
    column = _crop(img, ARENA_COLUMN)
    grey = (column.max(2) - column.min(2) < 16) & (column.max(2) < 170)
    quant = (img.reshape(-1, 3) >> 3).astype(np.int64)
    return Stats(
        red=int((r - np.maximum(g, b) > TINT).sum()),
        blue=int((b - np.maximum(r, g) > TINT).sum()),
        side=round(min(_longest_run(grey), _longest_run(grey.T)) / img.shape[0], 3),
        colors=len(np.unique(quant[:, 0] << 10 | quant[:, 1] << 5 | quant[:, 2])),
    )


def wait_for(
    browser: Browser, done: Callable[[Stats], bool], timeout: float, every: float = 0.5
) -> tuple[bytes, Stats]:
    """Screenshots until `done(stats)` holds on two in a row that look alike (the page has
    settled; four in a row will do) or `timeout` s have passed; returns the last one."""
    deadline = time.monotonic() + timeout
    hits, last = 0, None
    while True:
        left = deadline - time.monotonic()
        try:
            png = browser.screenshot(timeout=max(5.0, min(30.0, left + 5.0)))
        except RuntimeError:  # between two documents: nothing to capture yet
            if left <= 0:
                raise
            time.sleep(every)
            continue
        s = stats(png)
        hits = hits + 1 if done(s) else 0
        if (hits >= 2 and s == last) or hits >= 4 or time.monotonic() > deadline:
            return png, s
        last = s
        time.sleep(every)


@dataclass(frozen=True)
class Capture:
    png: bytes  # the viewer showing the recording
    stats: Stats
    bare_png: bytes | None  # the viewer with no recording (its welcome screen)
    bare_stats: Stats | None
    seconds: float


def capture(rrd: str | os.PathLike, budget: float = 40.0, bare: bool = True) -> Capture:
    """Serve `rrd` to the web viewer and screenshot it in headless Chromium (with `bare`, the
    welcome screen first), every wait cut to what is left of `budget` s (one screenshot may run
    5 s over, and closing both takes a few more); the viewer and Chromium are gone when this
    returns."""
    exe = chromium()
    if exe is None:
        raise FileNotFoundError("no chromium on PATH (apt-get install chromium)")
    start = time.monotonic()

    def left(at_most: float = budget) -> float:
        return max(1.0, min(at_most, start + budget - time.monotonic()))

    # each wait ends as soon as its page is there; the caps only matter on a loaded machine
    with web_viewer(rrd, timeout=left(60)) as viewer, Browser(exe, timeout=left(60)) as browser:
        bare_png = bare_stats = None
        if bare:
            browser.open(viewer.bare_url, timeout=left(60))
            bare_png, bare_stats = wait_for(browser, Stats.rendered, left(budget / 3))
        browser.open(viewer.url, timeout=left(60))
        png, s = wait_for(browser, Stats.shows_arena, left())
    return Capture(png, s, bare_png, bare_stats, time.monotonic() - start)


def small_png(png: bytes, colors: int = 96) -> bytes:
    """The screenshot as a palette PNG: tens of KiB instead of hundreds."""
    from PIL import Image

    img = Image.open(io.BytesIO(png)).convert("RGB").quantize(colors=colors, method=Image.Quantize.MEDIANCUT)
    out = io.BytesIO()
    img.save(out, format="PNG", optimize=True)
    return out.getvalue()


def save_screenshot(rrd: str | os.PathLike, out: Path, budget: float = 60.0) -> Capture:
    """Screenshot `rrd` in the web viewer (its blueprint's layout, the last frame) and write it
    to `out` as a small PNG; a page that never shows the arena with both teams is a
    RuntimeError naming what it showed, and writes nothing."""
    shot = capture(rrd, budget=budget, bare=False)
    if not shot.stats.shows_arena():
        raise RuntimeError(f"the web viewer did not show the arena in {shot.seconds:.0f} s: {shot.stats}")
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_bytes(small_png(shot.png))
    return shot
