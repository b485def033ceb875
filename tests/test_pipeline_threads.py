"""`import pipeline` caps numpy's OpenBLAS and torch's OpenMP pool at one thread
(pipeline/__init__.py), unless the user chose a number. Counted from the threads the fresh
interpreter holds after numpy loads (OpenBLAS starts its pool when it loads), and from torch's
own count."""

from __future__ import annotations

import os
import subprocess
import sys

import pytest

pytestmark = pytest.mark.skipif(not os.path.isdir("/proc/self/task"), reason="counts threads in /proc")


def fresh(code: str, **env: str) -> list[str]:
    """What `code` prints in a fresh interpreter with no thread variable but `env`, split."""
    base = {k: v for k, v in os.environ.items() if k not in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS")}
    return subprocess.run(
        [sys.executable, "-c", code], env={**base, **env}, capture_output=True, text=True, check=True
    ).stdout.split()


def threads_after(imports: str, **env: str) -> tuple[int, str]:
    code = (
        f"import {imports}, os; import numpy as np; np.ones((256, 256), np.float32) @ np.ones((256, 256), np.float32); "
        "print(len(os.listdir('/proc/self/task')), os.environ.get('OPENBLAS_NUM_THREADS', '-'))"
    )
    out = fresh(code, **env)
    return int(out[0]), out[1]


def test_import_pipeline_leaves_numpy_one_blas_thread():
    assert threads_after("pipeline") == (1, "1")


@pytest.mark.skipif(len(os.sched_getaffinity(0)) < 2, reason="OpenBLAS starts one thread per core")
def test_without_it_numpy_starts_a_thread_per_core_and_a_chosen_number_is_kept():
    assert threads_after("numpy")[0] > 1  # what the cap prevents
    assert threads_after("pipeline", OPENBLAS_NUM_THREADS="2") == (2, "2")


def torch_threads(imports: str, **env: str) -> int:
    return int(fresh(f"import {imports}; import torch; print(torch.get_num_threads())", **env)[0])


@pytest.mark.skipif(len(os.sched_getaffinity(0)) < 2, reason="torch starts one thread per core")
def test_import_pipeline_leaves_torch_one_thread_unless_chosen():
    assert torch_threads("os") > 1  # what the cap prevents
    assert torch_threads("pipeline") == 1
    assert torch_threads("pipeline", OMP_NUM_THREADS="2") == 2
