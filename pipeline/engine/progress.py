"""The progress display of `reproduce`: runs done / running / left, and each running run's
environment steps (read from its progress.json).

On a terminal the block below is redrawn every `interval` seconds:

    runs: 12 done, 2 running, 31 left  (0 failed)  elapsed 0:03:10
      train_high/hmaddpg_3v3_s0       120,000 / 1,000,000 env steps (12%)   0:01:05
      baselines/maddpg_5v5_s2          40,000 / 1,000,000 env steps  (4%)   0:00:21

Elsewhere (a log file, CI) it prints one line per change of state and nothing in between.

With `log`, every line of the second kind also goes to that file with a full date, plus a
heartbeat every `heartbeat` seconds, so a killed invocation's log still says how long it ran
(to within one heartbeat): `walltime.py` sums these logs into a profile's wall time.
"""

from __future__ import annotations

import sys
import time
from pathlib import Path
from typing import TextIO

from pipeline.engine.cache import read_progress


def clock(seconds: float) -> str:
    s = int(seconds)
    return f"{s // 3600}:{s % 3600 // 60:02d}:{s % 60:02d}"


class Progress:
    def __init__(
        self,
        total: int,
        done: int = 0,
        stream: TextIO | None = None,
        tty: bool | None = None,
        interval: float = 2.0,
        max_rows: int = 20,
        log: TextIO | None = None,
        heartbeat: float = 300.0,
    ):
        self.stream = stream or sys.stderr
        self.log, self.heartbeat = log, heartbeat
        self.tty = self.stream.isatty() if tty is None else tty
        self.total, self.done, self.failed = total, done, 0
        self.interval, self.max_rows = interval, max_rows
        self.running: dict[str, tuple[str, Path, float]] = {}  # key -> (label, run dir, start)
        self.t0 = time.monotonic()
        self._last_draw = 0.0
        self._last_log = self.t0
        self._drawn = 0

    # ---- events ---------------------------------------------------------------------
    def started(self, key: str, label: str, rdir: Path) -> None:
        self.running[key] = (label, rdir, time.monotonic())
        self._event(f"start {label} ({key})")

    def finished(self, key: str, ok: bool, seconds: float, error: str = "", log: str = "") -> None:
        label = self.running.pop(key, (key, None, 0.0))[0]
        if ok:
            self.done += 1
            self._event(f"done  {label} in {seconds:.1f}s")
        else:
            self.failed += 1
            self._event(f"FAIL  {label}: {error} (log: {log})")

    def planned(self, runs: int, done: int) -> None:
        """A round of the command planned `runs` more runs, `done` of them already done."""
        self.total += runs
        self.done += done

    def note(self, text: str) -> None:
        self._event(text)

    def requeued(self) -> None:
        """A run counted done has to run again (an input it consumed was rebuilt differently);
        the note saying so and where its directory went is the caller's."""
        self.done = max(0, self.done - 1)

    # ---- drawing --------------------------------------------------------------------
    def counts(self) -> str:
        left = self.total - self.done - self.failed - len(self.running)
        return (
            f"runs: {self.done} done, {len(self.running)} running, {left} left"
            f"  ({self.failed} failed)  elapsed {clock(time.monotonic() - self.t0)}"
        )

    def _rows(self) -> list[str]:
        rows = [self.counts()]
        items = list(self.running.values())
        width = max((len(label) for label, _, _ in items), default=0)
        for label, rdir, start in items[: self.max_rows]:
            p = read_progress(rdir)
            steps, total = p.get("env_steps"), p.get("total")
            if steps is None:
                what = "starting"
            elif total:
                what = f"{steps:>11,} / {total:,} env steps ({100 * steps / total:3.0f}%)"
            else:
                what = f"{steps:>11,} env steps"
            rows.append(f"  {label:<{width}}  {what}   {clock(time.monotonic() - start)}")
        if len(items) > self.max_rows:
            rows.append(f"  ... and {len(items) - self.max_rows} more")
        return rows

    def _erase(self) -> None:
        if self._drawn:
            self.stream.write(f"\x1b[{self._drawn}F\x1b[J")
            self._drawn = 0

    def _log(self, text: str) -> None:
        if self.log is not None:
            self.log.write(f"[{time.strftime('%Y-%m-%d %H:%M:%S')}] {text}  [{self.counts()}]\n")
            self.log.flush()
            self._last_log = time.monotonic()

    def _event(self, text: str) -> None:
        self._log(text)
        stamp = time.strftime("%H:%M:%S")
        if self.tty:
            self._erase()
            self.stream.write(f"[{stamp}] {text}\n")
            self.tick(force=True)
        else:
            self.stream.write(f"[{stamp}] {text}  [{self.counts()}]\n")
            self.stream.flush()

    def tick(self, force: bool = False) -> None:
        """Redraw the block if on a terminal and `interval` seconds have passed; write the
        log's heartbeat when it is due."""
        now = time.monotonic()
        if self.log is not None and now - self._last_log >= self.heartbeat:
            self._log(f"running: {', '.join(label for label, _, _ in self.running.values()) or 'nothing'}")
        if not self.tty:
            return
        if not force and now - self._last_draw < self.interval:
            return
        self._last_draw = now
        self._erase()
        rows = self._rows()
        self.stream.write("\n".join(rows) + "\n")
        self.stream.flush()
        self._drawn = len(rows)

    def close(self) -> None:
        self._log("finished")
        if self.tty:
            self._erase()
            self.stream.write(self.counts() + "\n")
            self.stream.flush()
