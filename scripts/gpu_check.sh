#!/usr/bin/env bash
# The GPU check of issue 24, one prepared script for a machine with a CUDA GPU (docs/gpu.md):
#
#   1. `make bench`: the CPU rows, the devices, the update on cpu and cuda, training per run on
#      each, 8 runs sharing the GPU, and the paper profile's projected wall time;
#   2. a slice: h-MADDPG 3v3 and 10v10, seed 0, GPU_CHECK_STEPS env steps (200k), on cuda and,
#      side by side, on cpu; 3v3 on cuda twice (the determinism check: identical evaluation
#      tables) and once in bfloat16; all at once, as separate processes sharing the GPU;
#   3. a summary: determinism, the final win rates side by side, env-steps/s, and the paper
#      profile's wall time projected from the slice's rates at `--jobs auto`'s job count.
#
# About 10 minutes on a 16-core machine with one H100 (bench about 5, the slice about 5); each
# phase has a time limit. It installs nothing over the network. Run from anywhere:
#
#   scripts/gpu_check.sh              results under $OUT (default ./gpu_out), runs under $GPU_CHECK_RUNS
#   scripts/gpu_check.sh --prepare    on a machine with the project's .venv: copy the pure-Python
#                                     packages a bare GPU image lacks into .gpu_site/ (and a stand-in
#                                     for rerun-sdk, whose wheel is too big to carry), to carry along
#
# The Python it uses: $PYTHON, else .venv/bin/python, else python3, the first whose torch sees a
# CUDA device (GPU_CHECK_DEVICE=cpu accepts any: a dry run of this script on a CPU machine, e.g.
# GPU_CHECK_DEVICE=cpu GPU_CHECK_STEPS=3000 GPU_CHECK_EVAL_EVERY=1500 GPU_CHECK_BENCH=0
# GPU_CHECK_EXTRA="--num-envs 8 --eval-episodes 8 --set learner.learning_starts=500": more train flags).
# Where that Python lacks pettingzoo, gymnasium or rerun, .gpu_site/ (from --prepare) fills in.
set -uo pipefail

ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
cd "$ROOT" || exit 2
SITE="${GPU_CHECK_SITE:-$ROOT/.gpu_site}"

prepare() {
    local venv_site
    venv_site="$(.venv/bin/python -c 'import sysconfig; print(sysconfig.get_paths()["purelib"])')" || {
        echo "error: --prepare needs the project's .venv (make install)" >&2
        exit 2
    }
    rm -rf "$SITE" && mkdir -p "$SITE/pure" "$SITE/stub/rerun" "$SITE/stub/rerun_bindings"
    for pkg in pettingzoo gymnasium farama_notifications; do
        cp -r "$venv_site/$pkg" "$SITE/pure/" || exit 2
    done
    find "$SITE" -name __pycache__ -prune -exec rm -rf {} +
    local doc='"""A stand-in for rerun-sdk where it is not installed (scripts/gpu_check.sh): the imports
work, recording does not (the checks record nothing: --no-record)."""'
    printf '%s\n\n\ndef __getattr__(name):\n    raise ImportError(f"rerun-sdk is not installed here (rerun.{name})")\n' "$doc" \
        | tee "$SITE/stub/rerun/__init__.py" "$SITE/stub/rerun/blueprint.py" >"$SITE/stub/rerun_bindings/__init__.py"
    printf '%s\n\n\ndef catch_and_log_exceptions(*args, **kwargs):\n    raise ImportError("rerun-sdk is not installed here")\n' \
        "$doc" >"$SITE/stub/rerun/error_utils.py"
    echo "prepared $SITE ($(du -sh "$SITE" | cut -f1)); carry it along (device run: carry [\".gpu_site\"])"
}

if [ "${1:-}" = "--prepare" ]; then
    prepare
    exit 0
fi

DEVICE="${GPU_CHECK_DEVICE:-cuda}"
STEPS="${GPU_CHECK_STEPS:-200000}"
EVAL_EVERY="${GPU_CHECK_EVAL_EVERY:-50000}"
BENCH="${GPU_CHECK_BENCH:-1}"
read -r -a EXTRA <<<"${GPU_CHECK_EXTRA:-}"
BENCH_LIMIT="${GPU_CHECK_BENCH_LIMIT:-360}"
SLICE_LIMIT="${GPU_CHECK_SLICE_LIMIT:-390}"
OUT="${OUT:-./gpu_out}"
mkdir -p "$OUT" && OUT="$(cd "$OUT" && pwd)"
RUNS="${GPU_CHECK_RUNS:-${TMPDIR:-/tmp}/gpu_check_runs}"
LOG="$OUT/gpu_check.log"
exec > >(tee "$LOG") 2>&1
started=$(date +%s)
say() { echo "[gpu_check +$(($(date +%s) - started))s] $*"; }

pick_python() {
    local py
    for py in "${PYTHON:-}" .venv/bin/python python3 python; do
        [ -n "$py" ] && command -v "$py" >/dev/null 2>&1 || continue
        if "$py" -c "import sys, torch; sys.exit(0 if '$DEVICE' == 'cpu' or torch.cuda.is_available() else 1)" \
            2>/dev/null; then
            echo "$py"
            return 0
        fi
    done
    return 1
}

PY="$(pick_python)" || {
    say "error: no Python here whose torch sees a CUDA device (set PYTHON=...)"
    exit 2
}
export PYTHONPATH="$ROOT${PYTHONPATH:+:$PYTHONPATH}" PYTHONUNBUFFERED=1 MPLBACKEND=Agg
for pair in pettingzoo:pure gymnasium:pure rerun:stub; do
    if ! "$PY" -c "import ${pair%%:*}" 2>/dev/null; then
        [ -d "$SITE/${pair##*:}" ] || {
            say "error: $PY lacks ${pair%%:*} and there is no $SITE (scripts/gpu_check.sh --prepare)"
            exit 2
        }
        case ":$PYTHONPATH:" in *":$SITE/${pair##*:}:"*) ;; *) PYTHONPATH="$PYTHONPATH:$SITE/${pair##*:}" ;; esac
    fi
done
"$PY" -c "import pipeline.training.train" || {
    say "error: $PY cannot import the pipeline"
    exit 2
}
say "python $PY: $("$PY" -c 'import sys, torch; print(sys.version.split()[0], "torch", torch.__version__, "cuda", torch.version.cuda, "sees GPU:", torch.cuda.is_available())')"
command -v nvidia-smi >/dev/null && nvidia-smi --query-gpu=name,memory.total,memory.free,driver_version --format=csv

# Several runs share the GPU as separate processes: under MPS their kernels run at once,
# without it the GPU time-slices between their contexts (docs/gpu.md).
MPS_STARTED=0
if [ "$DEVICE" = cuda ] && command -v nvidia-cuda-mps-control >/dev/null; then
    if [ ! -e "${CUDA_MPS_PIPE_DIRECTORY:-/tmp/nvidia-mps}/control" ] && nvidia-cuda-mps-control -d; then
        MPS_STARTED=1
        say "started the CUDA MPS control daemon"
    fi
else
    say "no nvidia-cuda-mps-control here: processes time-slice the GPU"
fi
trap '[ "$MPS_STARTED" = 1 ] && echo quit | nvidia-cuda-mps-control' EXIT

# ---- 1. make bench ------------------------------------------------------------------------
if [ "$BENCH" = 1 ]; then
    say "make bench (limit ${BENCH_LIMIT}s)"
    if command -v make >/dev/null; then
        bench=(make --no-print-directory -o .venv/.installed PY="$PY" bench)  # -o: never install
    else
        bench=("$PY" -m pipeline bench)
    fi
    timeout "$BENCH_LIMIT" "${bench[@]}" | tee "$OUT/bench.txt"
    say "bench exit status ${PIPESTATUS[0]}"
fi

# ---- 2. the slice -------------------------------------------------------------------------
SKILLS="$("$PY" - <<'EOF' 2>/dev/null
from pathlib import Path
from pipeline.zoo.policy import catalog
sha = next(e.skills_sha256 for e in catalog("paper") if e.name == "hmaddpg_3v3_s0")
path = Path("results/policies/skills") / f"{sha}.pt"
print(path if path.is_file() else "")
EOF
)"
skills_args=()
if [ -n "$SKILLS" ]; then
    skills_args=(--skills "$SKILLS")
    say "slice: h-MADDPG over the published skills of seed 0 ($SKILLS)"
else
    say "slice: h-MADDPG over the scripted low level (no published skills found)"
fi
rm -rf "$RUNS" && mkdir -p "$RUNS"
declare -A slice=(
    [cuda_3v3]="3 $DEVICE fp32" [cuda_3v3_again]="3 $DEVICE fp32" [cuda_10v10]="10 $DEVICE fp32"
    [cuda_bf16_3v3]="3 $DEVICE bf16" [cpu_3v3]="3 cpu fp32" [cpu_10v10]="10 cpu fp32"
)
say "slice: ${!slice[*]}, $STEPS env steps each, all at once (limit ${SLICE_LIMIT}s)"
pids=()
for name in "${!slice[@]}"; do
    read -r scale device precision <<<"${slice[$name]}"
    timeout "$SLICE_LIMIT" "$PY" -m pipeline train --algo hmaddpg --scale "$scale" --seed 0 --steps "$STEPS" \
        --eval-every "$EVAL_EVERY" --device "$device" --set "learner.precision=$precision" "${skills_args[@]}" \
        "${EXTRA[@]}" --no-record --no-progress --out "$RUNS/$name" >"$RUNS/$name.log" 2>&1 &
    pids+=($!)
done
for pid in "${pids[@]}"; do wait "$pid"; done
for name in "${!slice[@]}"; do echo "$name: $(tail -n 1 "$RUNS/$name.log")"; done

# ---- 3. the summary -----------------------------------------------------------------------
say "summary"
RUNS="$RUNS" OUT="$OUT" EVAL_EVERY="$EVAL_EVERY" "$PY" - <<'EOF' | tee "$OUT/summary.txt"
import os
from pathlib import Path

import pandas as pd

from pipeline.analysis.bench import paper_projection, same_tables, slice_summary
from pipeline.core.device import choose_jobs, this_machine

runs, out = Path(os.environ["RUNS"]), Path(os.environ["OUT"])
done = {d.name: d for d in sorted(runs.iterdir()) if (d / "final.pt").exists()}
missing = sorted(d.name for d in runs.iterdir() if d.is_dir() and d.name not in done)
if missing:
    print(f"unfinished (time limit or error; their .log under {runs}): {', '.join(missing)}")
tables = [pd.read_parquet(d / "eval.parquet").assign(run=name) for name, d in done.items()]
if tables:
    pd.concat(tables, ignore_index=True).to_csv(out / "slice_eval.csv", index=False)
summary = slice_summary(done)
summary.to_csv(out / "slice_summary.csv", index=False)
print(summary.to_string(index=False, float_format=lambda v: f"{v:,.3f}" if v < 10 else f"{v:,.0f}"))
if {"cuda_3v3", "cuda_3v3_again"} <= set(done):
    same = same_tables(done["cuda_3v3"], done["cuda_3v3_again"])
    print(f"\ndeterminism: the same config twice on the GPU: evaluation tables {'IDENTICAL' if same else 'DIFFER'}")
rate = {n: summary.set_index("run").env_steps_per_s.get(f"cuda_{n}v{n}") for n in (3, 10)}
if all(rate.values()):
    jobs = choose_jobs(this_machine(), "cuda")
    print(jobs.describe())
    p = paper_projection(rate, jobs.jobs)
    print(
        f"paper profile: {p['runs']} learner runs, {p['env_steps'] / 1e6:,.0f}M env steps, at {p['jobs']} at once and "
        f"the slice's per-run rates (3v3 {rate[3]:,.0f}, 10v10 {rate[10]:,.0f} env-steps/s, evaluations every "
        f"{int(os.environ['EVAL_EVERY']):,} steps included, 6 runs sharing): {p['hours']:.2f} h"
    )
EOF
say "done: $(ls "$OUT" | tr '\n' ' ')"
