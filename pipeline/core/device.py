"""Where torch computes: the device of a learner (`DDPGConfig.device`), its precision, the
determinism of a CUDA process, the transfers between host and device, and how many runs a
machine takes at once (`reproduce --jobs auto`). docs/gpu.md is the user's side of it.

A run's config dict names a concrete device ("cpu" or "cuda"): "auto" is resolved by the
command line before a config is hashed (`resolve_device`), so a run key says where its numbers
came from. On CUDA, `configure` turns on torch's deterministic algorithms and cuBLAS's fixed
workspace (`CUBLAS_WORKSPACE_CONFIG`, read when cuBLAS starts, so it is set before CUDA
initialises): the same config on the same GPU and software gives the same numbers. On CPU it
does nothing: every CPU kernel used here is deterministic already.

torch is imported by the functions that ask it something, not with this module: the configs'
device fields (`DEVICES`, `PRECISIONS`, the choices of `train --device`) are read where torch
is not loaded, as `train --help` reads them.
"""

from __future__ import annotations

import contextlib
import os
import shutil
import subprocess
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, ContextManager

import numpy as np

from pipeline.core.errors import UserError

if TYPE_CHECKING:
    import torch

DEVICES = ("cpu", "cuda", "auto")
"""The values of `DDPGConfig.device` (and of `--device`)."""
PRECISIONS = ("fp32", "bf16")
"""The values of `DDPGConfig.precision`: float32, or bfloat16 autocast of the forward passes."""
CUBLAS_WORKSPACE = ":4096:8"
"""cuBLAS's deterministic workspace setting (torch's reproducibility notes)."""
RUN_GPU_BYTES = 3 << 29
"""GPU memory one learner run is given by `choose_jobs` (1.5 GiB): its CUDA context (about
0.5 GiB without MPS), the caching allocator's blocks and the batches. The replay buffer comes
on top only where it fits (`replay_device`; a 10v10 buffer is 4.9 GB)."""
JOBS_ENV = "PIPELINE_RUNS_AT_ONCE"
"""How many runs share this machine, set by `reproduce` for its workers (unset: one)."""
GPU_SHARE = 0.9
"""Share of the GPU's free memory `choose_jobs` hands out (the rest: fragmentation, MPS)."""
MPS_PIPE = Path(os.environ.get("CUDA_MPS_PIPE_DIRECTORY", "/tmp/nvidia-mps"))


def cuda_available() -> bool:
    import torch

    return torch.cuda.is_available()


def resolve_device(name: str, where: str | None = None) -> str:
    """The concrete device of `name`: "auto" is cuda where torch sees a GPU, else cpu; "cuda"
    on a machine without one is a UserError naming `where` (default `--device NAME`)."""
    where = where or f"--device {name}"
    if name not in DEVICES:
        raise UserError(f"{where}: the device must be one of {', '.join(DEVICES)}")
    if name == "auto":
        return "cuda" if cuda_available() else "cpu"
    if name == "cuda" and not cuda_available():
        import torch

        raise UserError(f"{where}: torch {torch.__version__} sees no CUDA device on this machine")
    return name


def configure(device: str, where: str | None = None) -> str:
    """Make this process's torch deterministic on `device` (module docstring) and return the
    concrete device (`resolve_device`). Call it before anything touches CUDA: a learner does,
    as it is made."""
    if device != "cpu":
        os.environ.setdefault("CUBLAS_WORKSPACE_CONFIG", CUBLAS_WORKSPACE)
    name = resolve_device(device, where)
    if name == "cuda":
        import torch

        # on CPU this would only cost a 2 s import of torch._inductor: its kernels are deterministic
        torch.use_deterministic_algorithms(True)
        torch.backends.cudnn.benchmark = False
    return name


# ---- transfers ------------------------------------------------------------------------


def to_device(x: torch.Tensor, device: torch.device) -> torch.Tensor:
    """`x` on `device`: itself where it is there already, else one copy, from pinned host
    memory without blocking the host where it goes to CUDA (the stream keeps the order)."""
    if x.device.type == device.type:
        return x
    if device.type == "cuda" and x.device.type == "cpu":
        return x.pin_memory().to(device, non_blocking=True)
    return x.to(device)


def to_host(x: torch.Tensor) -> np.ndarray:
    """`x` as a float32 numpy array (a view of it on CPU in float32, else one copy back)."""
    return x.detach().float().cpu().numpy()


def autocast(device: torch.device, precision: str) -> ContextManager:
    """bfloat16 autocast of the matrix products on `device` for precision "bf16"; nothing for fp32."""
    if precision == "bf16":
        import torch

        return torch.autocast(device.type, dtype=torch.bfloat16)
    return contextlib.nullcontext()


def replay_device(learner: torch.device, nbytes: int) -> str | None:
    """Where a learner on `learner` keeps a replay ring of `nbytes`: on its GPU where this
    run's share of the GPU's free memory (`JOBS_ENV` runs share it, each keeping
    `RUN_GPU_BYTES` for itself) holds the whole ring, else on the host (None). The choice
    never changes a number (the ring's rows and samples are the same either way), so it is
    no part of a run's key."""
    if learner.type != "cuda":
        return None
    import torch

    jobs = max(1, int(os.environ.get(JOBS_ENV) or 1))
    free, _ = torch.cuda.mem_get_info(learner)
    share = int(free * GPU_SHARE) // jobs - RUN_GPU_BYTES
    return str(learner) if nbytes <= share else None


# ---- runs per machine: --jobs auto ----------------------------------------------------


@dataclass(frozen=True)
class Machine:
    """What `choose_jobs` goes by."""

    cores: int
    """CPU cores this process may use."""
    gpu: str | None = None
    """The GPU's name (None: no CUDA device)."""
    gpu_free: int = 0
    """Bytes free on the GPU."""
    mps: bool = False
    """Whether a CUDA MPS control daemon runs (several processes then share the GPU at once)."""


def available_cores() -> int:
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # pragma: no cover - not Linux
        return os.cpu_count() or 1


def this_machine() -> Machine:
    """This machine, the GPU read by nvidia-smi (no CUDA context in this process) or else torch."""
    cores = available_cores()
    if not cuda_available():
        return Machine(cores)
    name, free = _nvidia_smi() or _torch_gpu()
    return Machine(cores, name, free, mps_running())


def _nvidia_smi() -> tuple[str, int] | None:
    exe = shutil.which("nvidia-smi")
    if exe is None:
        return None
    try:
        out = subprocess.run(
            [exe, "--query-gpu=name,memory.free", "--format=csv,noheader,nounits", "--id=0"],
            capture_output=True,
            text=True,
            timeout=20,
            check=True,
        ).stdout
        name, free_mib = out.strip().rsplit(",", 1)
        return name.strip(), int(float(free_mib)) << 20
    except (OSError, ValueError, subprocess.SubprocessError):
        return None


def _torch_gpu() -> tuple[str, int]:
    import torch

    free, _ = torch.cuda.mem_get_info(0)
    return torch.cuda.get_device_name(0), free


def mps_running() -> bool:
    """Whether a CUDA MPS control daemon listens (its pipe directory holds `control`)."""
    return (MPS_PIPE / "control").exists()


@dataclass(frozen=True)
class JobChoice:
    jobs: int
    """Runs at once."""
    threads: int
    """torch intra-op threads of each run (`TrainConfig.threads`, part of a run's key)."""
    why: str

    def describe(self) -> str:
        plural = "s" if self.threads > 1 else ""
        return f"--jobs auto: {self.jobs} jobs x {self.threads} torch thread{plural} ({self.why})"


def choose_jobs(machine: Machine, device: str, run_bytes: int = RUN_GPU_BYTES) -> JobChoice:
    """Runs at once and threads per run. On CPU: a run per core, one thread each (the keys of
    the published runs). On CUDA: a run per core as long as the GPU's free memory holds them
    (`run_bytes` each); where it holds fewer, the spare cores go to the runs as threads."""
    if device != "cuda" or machine.gpu is None:
        return JobChoice(machine.cores, 1, f"{machine.cores} CPU cores, learners on cpu")
    by_memory = max(1, int(machine.gpu_free * GPU_SHARE) // run_bytes)
    jobs = min(machine.cores, by_memory)
    threads = machine.cores // jobs if jobs < machine.cores else 1
    why = (
        f"{machine.cores} CPU cores; {machine.gpu} with {machine.gpu_free / 2**30:.1f} GiB free, "
        f"{run_bytes / 2**30:.1f} GiB a run: {by_memory}; MPS {'on' if machine.mps else 'off: time-sliced'}"
    )
    return JobChoice(jobs, threads, why)
