"""pipeline.core.device and the command line around it: device resolution, determinism setup,
transfers, `--jobs auto` on described machines, and `--device` on train and reproduce, whose
configs and keys stay the published ones at the default."""

from __future__ import annotations

import argparse
import os

import numpy as np
import pytest
import torch

from pipeline.cli import reproduce
from pipeline.cli import train as train_cli
from pipeline.core import device as dev
from pipeline.core.device import JobChoice, Machine, choose_jobs, resolve_device
from pipeline.core.errors import UserError
from pipeline.engine import graph

NO_CUDA = pytest.mark.skipif(torch.cuda.is_available(), reason="a machine without CUDA")
GIB = 1 << 30


# ---- resolution and determinism -------------------------------------------------------------


def test_auto_is_cuda_where_torch_sees_a_gpu_else_cpu():
    assert resolve_device("auto") == ("cuda" if torch.cuda.is_available() else "cpu")
    assert resolve_device("cpu") == "cpu"
    with pytest.raises(UserError, match="--device tpu: the device must be one of cpu, cuda, auto"):
        resolve_device("tpu")


@NO_CUDA
def test_cuda_without_a_gpu_is_a_user_error_naming_where_it_was_asked():
    with pytest.raises(UserError, match=r"^--set learner.device=cuda: torch .* sees no CUDA device"):
        resolve_device("cuda", "--set learner.device=cuda")


def test_configure_leaves_a_cpu_process_as_it_is(monkeypatch):
    monkeypatch.delenv("CUBLAS_WORKSPACE_CONFIG", raising=False)
    before = torch.are_deterministic_algorithms_enabled()
    assert dev.configure("cpu") == "cpu"
    assert "CUBLAS_WORKSPACE_CONFIG" not in os.environ and torch.are_deterministic_algorithms_enabled() == before


@NO_CUDA
def test_configure_sets_the_cublas_workspace_before_anything_can_touch_cuda(monkeypatch):
    monkeypatch.delenv("CUBLAS_WORKSPACE_CONFIG", raising=False)
    assert dev.configure("auto") == "cpu"  # resolved to cpu here, but set first, as on a GPU machine
    assert os.environ["CUBLAS_WORKSPACE_CONFIG"] == dev.CUBLAS_WORKSPACE
    assert not torch.are_deterministic_algorithms_enabled()


def test_to_device_returns_the_tensor_itself_where_it_is_already_and_to_host_is_a_view():
    x = torch.arange(6.0).reshape(2, 3)
    assert dev.to_device(x, torch.device("cpu")) is x
    h = dev.to_host(x)
    assert h.dtype == np.float32 and np.shares_memory(h, x.numpy())


def test_autocast_is_bfloat16_for_bf16_and_nothing_for_fp32():
    a = torch.ones(4, 4)
    with dev.autocast(torch.device("cpu"), "bf16"):
        assert (a @ a).dtype == torch.bfloat16
    with dev.autocast(torch.device("cpu"), "fp32"):
        assert (a @ a).dtype == torch.float32


# ---- --jobs auto ----------------------------------------------------------------------------


def test_jobs_auto_on_a_cpu_machine_is_a_run_per_core_on_one_thread():
    assert choose_jobs(Machine(16), "cpu") == JobChoice(16, 1, "16 CPU cores, learners on cpu")
    # a GPU there but learners on the CPU: the same
    assert choose_jobs(Machine(16, "H100", 80 * GIB), "cpu").jobs == 16


def test_jobs_auto_on_a_gpu_takes_a_run_per_core_while_its_memory_holds_them():
    big = choose_jobs(Machine(16, "NVIDIA H100 80GB HBM3", 79 * GIB, mps=True), "cuda")
    assert (big.jobs, big.threads) == (16, 1)
    small = choose_jobs(Machine(16, "a small GPU", 6 * GIB), "cuda")  # 6 * 0.9 / 1.5 = 3 runs
    assert (small.jobs, small.threads) == (3, 5)
    line = small.describe()
    assert "\n" not in line and line.startswith("--jobs auto: 3 jobs x 5 torch threads (16 CPU cores; a small GPU")
    assert "MPS off" in line and "MPS on" in big.describe()
    assert choose_jobs(Machine(8, "tiny", GIB // 2), "cuda").jobs == 1  # at least one


def test_mps_is_seen_by_its_control_pipe(tmp_path, monkeypatch):
    monkeypatch.setattr(dev, "MPS_PIPE", tmp_path)
    assert not dev.mps_running()
    (tmp_path / "control").touch()
    assert dev.mps_running()


def reproduce_args(*argv: str) -> argparse.Namespace:
    p = argparse.ArgumentParser()
    reproduce.add_arguments(p)
    return p.parse_args(["--profile", "smoke", *argv])


def test_reproduce_jobs_auto_prints_its_choice_in_one_line(monkeypatch, capsys):
    monkeypatch.setattr(reproduce, "this_machine", lambda: Machine(12))
    assert reproduce.choose(reproduce_args("--jobs", "auto")) == (12, 1)
    assert capsys.readouterr().out == "--jobs auto: 12 jobs x 1 torch thread (12 CPU cores, learners on cpu)\n"
    assert reproduce.choose(reproduce_args("--jobs", "3")) == (3, 1)
    assert reproduce.choose(reproduce_args()) == (None, 1)
    with pytest.raises(SystemExit):
        reproduce_args("--jobs", "many")


# ---- the keys: --device at its default changes nothing --------------------------------------


def plan_of(*argv: str, threads: int = 1) -> graph.Plan:
    stages, profile = reproduce.resolve_common(reproduce_args(*argv), threads)
    return graph.build_plan(stages, profile)


def learner_specs(plan: graph.Plan) -> list:
    return [s for s in plan.runs.values() if s.fn == "stages.runs:train_learner"]


@pytest.fixture(scope="module")
def default_keys() -> set[str]:
    return set(plan_of().runs)


@pytest.mark.parametrize("argv", [["--device", "cpu"], ["--set", "learner.precision=fp32"]] + [["--device", "auto"]])
def test_reproduce_device_at_the_default_keeps_every_key(argv, default_keys):
    if argv == ["--device", "auto"] and torch.cuda.is_available():
        pytest.skip("auto is cuda on this machine")
    assert set(plan_of(*argv).runs) == default_keys


def test_reproduce_adds_precision_and_threads_to_every_learner_run_only(default_keys):
    plan = plan_of("--set", "learner.precision=bf16", threads=2)
    specs = learner_specs(plan)
    assert specs and all(s.config["learner"]["precision"] == "bf16" and s.config["threads"] == 2 for s in specs)
    others = [s for s in plan.runs.values() if s.fn != "stages.runs:train_learner" and not s.inputs]
    assert others and all("precision" not in str(s.config) for s in others)
    assert {s.key() for s in specs}.isdisjoint(default_keys)


@NO_CUDA
def test_reproduce_device_cuda_here_and_a_bad_precision_are_one_error_line_each():
    with pytest.raises(UserError, match="^--device cuda: torch .* sees no CUDA device"):
        plan_of("--device", "cuda")
    with pytest.raises(UserError, match=r"^--set learner.precision=fp16: DDPGConfig.precision must be one of"):
        plan_of("--set", "learner.precision=fp16")


def train_args(*argv: str) -> argparse.Namespace:
    p = argparse.ArgumentParser()
    train_cli.add_arguments(p)
    return p.parse_args(["--algo", "hmaddpg", "--scale", "3", "--out", "unused", *argv])


def test_train_device_auto_or_cpu_gives_the_default_config_dict():
    default = train_cli.config_from(train_args()).to_dict()
    here = "cuda" if torch.cuda.is_available() else "cpu"
    for argv, device in (
        (["--device", "cpu"], "cpu"),
        (["--set", "learner.device=auto"], here),
        (["--device", "auto"], here),
    ):
        cfg = train_cli.config_from(train_args(*argv))
        assert cfg.learner.device == device
        if device == "cpu":
            assert cfg.to_dict() == default
    bf16 = train_cli.config_from(train_args("--set", "learner.precision=bf16")).to_dict()
    assert bf16["learner"].pop("precision") == "bf16" and bf16 == default
