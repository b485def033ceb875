"""Progress (issue 35): a long `play` shows train's bar while someone watches a terminal, and
nothing but its result line when its output goes to a pipe or a file."""

from __future__ import annotations

import fcntl
import os
import pty
import struct
import subprocess
import sys
import termios

from cli_helpers import REPO, cli

PLAY = ("play", "--policy", "results/policies/train_high/hmaddpg_3v3_s0", "--episodes", "8", "--enemy", "pursuit")


def on_a_terminal(*argv: str) -> tuple[int, str]:
    """(exit status, everything written) of `python -m pipeline` with stdout and stderr on a pseudo-terminal."""
    leader, follower = pty.openpty()
    fcntl.ioctl(follower, termios.TIOCSWINSZ, struct.pack("HHHH", 24, 120, 0, 0))  # a new pty is 0 columns wide
    proc = subprocess.Popen(
        [sys.executable, "-m", "pipeline", *argv],
        cwd=REPO,
        stdin=subprocess.DEVNULL,
        stdout=follower,
        stderr=follower,
        env={**os.environ, "PYTHONPATH": str(REPO)},
    )
    os.close(follower)
    chunks = []
    while True:
        try:
            chunk = os.read(leader, 4096)
        except OSError:  # the terminal closes when the process ends
            break
        if not chunk:
            break
        chunks.append(chunk)
    os.close(leader)
    return proc.wait(timeout=120), b"".join(chunks).decode(errors="replace")


def test_play_on_a_terminal_shows_progress():
    code, text = on_a_terminal(*PLAY)
    assert code == 0, text
    assert "hmaddpg_3v3_s0 vs pursuit: " in text and "step" in text and "%|" in text  # tqdm's bar
    assert "win_rate" in text.splitlines()[-1]


def test_play_into_a_pipe_prints_only_its_result():
    result = cli(*PLAY)  # captured: neither stream is a terminal
    assert result.returncode == 0, result.stderr
    assert result.stderr == ""
    assert result.stdout.count("\n") == 1 and "win_rate" in result.stdout
