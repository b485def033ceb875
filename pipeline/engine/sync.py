"""A plan's runs brought from a remote cache before they are executed (remote.py).

    pulled, refused = pull_plan(plan, results, remote, stream)

`reproduce --remote` and `pull` call it, so a run done in the remote is pulled instead of
trained; `graph.execute` then finds it done like any cached run (and checks it again).
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import TextIO

from pipeline.engine import graph
from pipeline.engine.remote import Refused, Remote


def pull_plan(plan: graph.Plan, results: str | os.PathLike, remote: Remote, stream: TextIO) -> tuple[int, int]:
    """Pull every run of `plan` that is not done under `results` and that `remote` holds
    done, under the results lock; (pulled, refused), each refusal one line on `stream`."""
    pulled = refused = 0
    with graph.ResultsLock(Path(results)):
        states = graph.plan_status(plan, results, verify=False)  # execute checks them all again
        for key, spec in plan.runs.items():
            if states[key].state == "done":
                continue
            try:
                pulled += remote.pull_run(key, results)
            except Refused as err:
                refused += 1
                stream.write(f"{spec.label} ({key}): {err}; it will be trained\n")
    if pulled or refused:
        stream.write(
            f"pulled {pulled} done run(s) from {remote.shown}" + (f", refused {refused}" if refused else "") + "\n"
        )
    stream.flush()
    return pulled, refused
