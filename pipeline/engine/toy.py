"""Toy run kinds and stages for the engine's tests and for trying the engine without torch.

    python -m pipeline reproduce --profile smoke --stages-module pipeline.engine.toy --results /tmp/toy

`count_run` is a resumable "training" run: `steps` steps, each a deterministic function of
the seed, the step and the previous value, checkpointed after every step; `sum_run`
consumes count runs and adds their results up. The graph (`toy_stages()`):

    roots      count runs, scale in {1, 2} x profile seeds
    sweep      count runs, scale in {1, 3} x profile seeds   (scale 1 is the same run as in roots)
    consumers  one sum run per (scale, seed) of roots, consuming that root run
    report     a sum run over every consumer; its after hook writes results/toy/report.json

PIPELINE_TOY_SLEEP (seconds per step, default 0) slows count runs down without changing
their config or results, so a test can kill a run mid-stage. PIPELINE_TOY_FAIL and
PIPELINE_TOY_CRASH hold comma-separated run keys that raise, or kill their worker process.
"""

from __future__ import annotations

import json
import os
import time
from pathlib import Path
from typing import Any

import numpy as np

from pipeline.engine.cache import RunContext, write_atomic
from pipeline.engine.profiles import Profile
from pipeline.engine.spec import RunSpec, Stage, StageContext

SLEEP_ENV = "PIPELINE_TOY_SLEEP"
FAIL_ENV = "PIPELINE_TOY_FAIL"
CRASH_ENV = "PIPELINE_TOY_CRASH"


def checkpoint_steps(results: Path) -> dict[str, int]:
    """{key: step} of the count runs under `results` that hold a checkpoint (tests of resume)."""
    out = {}
    for state in (Path(results) / "cache").glob("*/ckpt/state.json"):
        try:
            out[state.parent.parent.name] = json.loads(state.read_text())["step"]
        except (OSError, ValueError):
            pass
    return out


def _maybe_fail(ctx: RunContext) -> None:
    if ctx.key in os.environ.get(FAIL_ENV, "").split(","):
        raise RuntimeError("toy failure requested")
    if ctx.key in os.environ.get(CRASH_ENV, "").split(","):
        os._exit(3)


def count_run(config: dict, seed: int, ctx: RunContext) -> None:
    steps, scale = int(config["steps"]), float(config["scale"])
    sleep = float(os.environ.get(SLEEP_ENV, "0") or 0)
    ckpt = ctx.checkpoint_dir / "state.json"
    state: dict[str, Any] = {"step": 0, "values": []}  # the checkpoint's JSON
    if ckpt.exists():
        state = json.loads(ckpt.read_text())
        print(f"resumed at step {state['step']}")
    per_step = int(config["env_steps"]) // steps
    _maybe_fail(ctx)
    while state["step"] < steps:
        i = state["step"]
        rng = np.random.default_rng([seed, i])
        prev = state["values"][-1] if state["values"] else 0.0
        state["values"].append(round(prev * 0.5 + scale * float(rng.random()), 12))
        state["step"] = i + 1
        time.sleep(sleep)
        write_atomic(ckpt, json.dumps(state))
        ctx.report_progress(state["step"] * per_step, total=steps * per_step)
    write_atomic(ctx.run_dir / "result.json", json.dumps({"final": state["values"][-1], "values": state["values"]}))
    with open(ctx.run_dir / "curve.csv", "w") as f:
        f.write("step,value\n" + "".join(f"{i + 1},{v!r}\n" for i, v in enumerate(state["values"])))


def _check_count(config: dict) -> None:
    unknown = sorted(set(config) - {"steps", "scale", "env_steps", "tag"})
    if unknown:
        raise ValueError(f"unknown config key(s) {', '.join(unknown)}")
    if int(config["steps"]) < 1:
        raise ValueError("steps must be >= 1")


count_run.check_config = _check_count  # type: ignore[attr-defined]


def sum_run(config: dict, seed: int, ctx: RunContext) -> None:
    _maybe_fail(ctx)
    total = 0.0
    for name in sorted(ctx.inputs):
        total += json.loads((ctx.inputs[name] / "result.json").read_text())["final"]
    write_atomic(
        ctx.run_dir / "result.json",
        json.dumps({"final": round(total * float(config["weight"]), 12), "inputs": sorted(ctx.inputs)}),
    )
    ctx.report_progress(1, total=1)


def threads_run(config: dict, seed: int, ctx: RunContext) -> None:
    """Writes the thread settings a worker gives a run that imports torch."""
    import torch  # here, not above: the toy graph's drivers and workers start without torch

    write_atomic(
        ctx.run_dir / "threads.json",
        json.dumps(
            {
                "OMP_NUM_THREADS": os.environ.get("OMP_NUM_THREADS"),
                "MKL_NUM_THREADS": os.environ.get("MKL_NUM_THREADS"),
                "torch": torch.get_num_threads(),
            }
        ),
    )


COUNT = "pipeline.engine.toy:count_run"
SUM = "pipeline.engine.toy:sum_run"
THREADS = "pipeline.engine.toy:threads_run"


def toy_stages(steps: int = 6, tweak: dict[str, dict] | None = None, roots_version: str = "1") -> list[Stage]:
    """The toy graph. `tweak` maps a count run's name to config values merged into it;
    `roots_version` is the code version of the count runs."""
    tweak = tweak or {}

    def count_spec(profile: Profile, scale: int, seed: int) -> RunSpec:
        name = f"count_x{scale}_s{seed}"
        config = profile.apply({"steps": steps, "scale": scale, "env_steps": 0, "tag": "toy"})
        return roots.run(name, COUNT, {**config, **tweak.get(name, {})}, seed)

    def roots_runs(profile: Profile) -> list[RunSpec]:
        return [count_spec(profile, scale, seed) for scale in (1, 2) for seed in profile.seeds]

    def sweep_runs(profile: Profile) -> list[RunSpec]:
        return [count_spec(profile, scale, seed) for scale in (1, 3) for seed in profile.seeds]

    def consumer_spec(profile: Profile, scale: int, seed: int) -> RunSpec:
        return consumers.run(
            f"sum_x{scale}_s{seed}",
            SUM,
            profile.apply({"weight": 1.0}),
            seed,
            inputs={"root": count_spec(profile, scale, seed)},
        )

    def consumers_runs(profile: Profile) -> list[RunSpec]:
        return [consumer_spec(profile, scale, seed) for scale in (1, 2) for seed in profile.seeds]

    def report_runs(profile: Profile) -> list[RunSpec]:
        inputs = {f"c_{s.name}": s for s in consumers_runs(profile)}
        return [report.run("total", SUM, profile.apply({"weight": 0.5}), 0, inputs=inputs)]

    def report_after(ctx: StageContext) -> None:
        out = ctx.results / "toy" / "report.json"
        out.parent.mkdir(parents=True, exist_ok=True)
        rows = {spec.name: json.loads((rdir / "result.json").read_text())["final"] for spec, rdir in ctx.runs}
        write_atomic(out, json.dumps({"profile": ctx.profile.name, "runs": rows}, sort_keys=True))

    roots = Stage("roots", roots_version, roots_runs, doc="count runs, scales 1 and 2")
    sweep = Stage("sweep", "1", sweep_runs, doc="count runs, scales 1 and 3 (shares scale 1 with roots)")
    consumers = Stage("consumers", "1", consumers_runs, doc="one sum per root run")
    report = Stage("report", "1", report_runs, after=report_after, doc="the sum of all consumers")
    return [roots, sweep, consumers, report]


ALL = toy_stages()
