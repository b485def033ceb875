"""What the study scripts share: their command line, their run folders and their budgets.

A study trains through the pipeline's own commands (`python -m pipeline pretrain` / `train`), so
it runs exactly the code a user runs, each run in a folder of its own under
results/studies/runs/<budget>/ (ignored by git, like results/runs). A finished run folder is
reused and a partial one resumes (the commands' own rule for `--out`), so a killed study
continues where it stopped. The table is written last, atomically.

A study names its runs and what differs between them: `train` builds the rest of the command,
`skills_of` pretrains the skills the h-MADDPG runs fly, `in_parallel` runs them `--jobs` at a
time, `evaluation_table` stacks their evaluation tables.

`--budget tiny` runs every configuration of the study with a few thousand env steps: a check
that the script still runs end to end, in minutes. Its table goes to runs/tiny/, never over the
committed one.
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import subprocess
import sys
import tempfile
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path
from typing import Callable, Iterable, Iterator, Sequence, TypeVar

import pandas as pd

from pipeline.report.table import METRICS
from pipeline.zoo import export_policy, load_policy

STUDIES = Path(__file__).resolve().parent
REPO = STUDIES.parents[1]
RUNS = STUDIES / "runs"
CSV_FLOAT = "%.4f"  # the committed study tables' format
# a run's labels and its evaluation's statistics, as the Dec 14 tables hold them
EVALUATION = ["algo", "n_per_team", "seed", "env_steps", *METRICS]
# the high level's logit penalty of the Dec 14 runs (HIGH_LEVEL_LEARNER is 1e-2 since Dec 15)
LOGIT_REG_DEC14 = ("--set", "logit_reg=0.001")
T = TypeVar("T")
R = TypeVar("R")


@dataclass(frozen=True)
class Budget:
    """None keeps the study's own value (the paper's budgets)."""

    steps: int | None = None
    eval_every: int | None = None
    eval_episodes: int | None = None
    pretrain_steps: int | None = None
    calibration_episodes: int | None = None


# tiny: past learning_starts (5,000 env steps), so every run takes some gradient steps
BUDGETS = {
    "full": Budget(),
    "tiny": Budget(steps=6_000, eval_every=3_000, eval_episodes=4, pretrain_steps=2_000, calibration_episodes=4),
}


def arguments(name: str, doc: str) -> argparse.Namespace:
    p = argparse.ArgumentParser(prog=f"results/studies/{name}.py", description=doc.splitlines()[0])
    p.add_argument(
        "--budget",
        choices=sorted(BUDGETS),
        default="full",
        help="full: the study as published (CPU time in results/studies/README.md); tiny: a minutes-long "
        "check that the script runs",
    )
    p.add_argument("--jobs", type=int, default=1, help="runs at once (each takes one core)")
    p.add_argument(
        "--out",
        type=Path,
        default=None,
        help=f"the table (default: results/studies/{name}.csv; with --budget tiny, "
        f"results/studies/runs/tiny/{name}.csv)",
    )
    args = p.parse_args()
    args.name = name
    args.work = RUNS / args.budget
    args.b = BUDGETS[args.budget]
    if args.out is None:
        args.out = STUDIES / f"{name}.csv" if args.budget == "full" else args.work / f"{name}.csv"
    return args


def pipeline(*argv: object) -> None:
    """`python -m pipeline ARGV`, from the repository root, stopping the study if it fails."""
    cmd = [sys.executable, "-m", "pipeline", *map(str, argv)]
    print("+", " ".join(cmd[1:]), flush=True)
    code = subprocess.run(cmd, cwd=REPO).returncode
    if code:
        raise SystemExit(f"study stopped: `{' '.join(cmd[1:])}` exited with status {code}")


def in_parallel(jobs: int, fn: Callable[[T], R], items: Iterable[T]) -> list[R]:
    """`fn` of each item, at most `jobs` at once; the results in the items' order."""
    if jobs <= 1:
        return [fn(item) for item in items]
    with ThreadPoolExecutor(jobs) as pool:
        return list(pool.map(fn, items))


def skills(args: argparse.Namespace, seed: int) -> Path:
    """The low-level skills pretrained with `seed` (the pipeline's defaults: 3v3 with obstacles,
    300k env steps), shared by every study of the same budget."""
    out = args.work / f"skills_s{seed}"
    if not (out / "skills.pt").is_file():
        steps = () if args.b.pretrain_steps is None else ("--steps", args.b.pretrain_steps)
        pipeline("pretrain", "--out", out, "--seed", seed, "--quality-episodes", 0, "--no-progress", *steps)
    return out / "skills.pt"


def skills_of(args: argparse.Namespace, seeds: Iterable[int]) -> dict[int, Path]:
    """{seed: its skills} for every seed (`skills`), `--jobs` pretrainings at a time."""
    seeds = sorted(set(seeds))
    return dict(zip(seeds, in_parallel(args.jobs, lambda seed: skills(args, seed), seeds)))


def train(
    args: argparse.Namespace,
    run: str,
    steps: int,
    eval_every: int,
    algo: str,
    scale: int,
    seed: int,
    *flags: object,
    obstacles: bool = False,
    skills: Path | None = None,
) -> Path:
    """One `python -m pipeline train` run in the study's folder (`run` names it), with the
    budget's steps and evaluations where it sets them; returns the run folder."""
    out = args.work / args.name / run
    b = args.b
    pipeline(
        "train",
        *("--algo", algo, "--scale", scale),
        *(("--obstacles",) if obstacles else ()),
        *("--seed", seed),
        *(("--skills", skills) if skills is not None else ()),
        *flags,
        *("--steps", b.steps or steps, "--eval-every", b.eval_every or eval_every),
        *(("--eval-episodes", b.eval_episodes) if b.eval_episodes else ()),
        *("--no-record", "--no-progress", "--out", out),
    )
    return out


def final_record(run_dir: Path, opponents: Iterable[str], episodes: int, seed: int) -> Iterator[tuple[str, dict]]:
    """(opponent, its win, draw and loss rates) of a finished run's final greedy policy against
    each opponent flying blue, `episodes` episodes of stream `seed`; the run is exported beside
    its files first (a run folder is a policy once exported)."""
    export_policy(run_dir, run_dir / "policy")
    policy = load_policy(run_dir / "policy")
    for opponent in opponents:
        stats = policy.evaluate(dataclasses.replace(policy.config.env, enemy=opponent), episodes, seed)
        yield opponent, {k: stats[k] for k in ("win_rate", "draw_rate", "loss_rate")}


def evaluations(run_dir: Path) -> pd.DataFrame:
    """The run's evaluation table (eval.parquet: one row per evaluation)."""
    return pd.read_parquet(run_dir / "eval.parquet")


def evaluation_table(run_dirs: Iterable[Path], columns: Sequence[str]) -> pd.DataFrame:
    """The runs' evaluation tables one after the other, `run` (the folder's name) on every
    row, as `columns`."""
    return pd.concat([evaluations(d).assign(run=d.name) for d in run_dirs], ignore_index=True)[list(columns)]


def write_table(args: argparse.Namespace, df: pd.DataFrame) -> Path:
    """The study's table as CSV (4 decimals, no index), written atomically."""
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=out.parent, prefix=f".{out.name}.")
    with os.fdopen(fd, "w") as f:
        df.to_csv(f, index=False, float_format=CSV_FLOAT, lineterminator="\n")
    os.replace(tmp, out)
    print(f"wrote {out} ({len(df)} rows)")
    return out
