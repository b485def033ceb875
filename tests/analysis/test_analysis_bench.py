"""`make bench`'s device part: the update timer, the device line, the CPU-only output, and the
paper profile's projected wall time from per-run rates."""

from __future__ import annotations

import argparse

import pytest
import torch

from pipeline.analysis import bench
from pipeline.cli import bench as bench_cli


def test_the_paper_projection_adds_up_every_learner_run_at_its_scales_rate():
    p = bench.paper_projection({3: 1000.0, 10: 250.0}, jobs=10)
    assert (p["runs"], p["env_steps"], p["jobs"]) == (195, 195_000_000, 10)
    per_scale = 65 * 1_000_000  # 65 runs of 1M env steps at each of 3v3, 5v5, 10v10
    rate5 = (1000.0 * 250.0) ** 0.5  # 5v5 unmeasured: the geometric mean of its neighbours
    assert p["hours"] == pytest.approx(per_scale * (1 / 1000 + 1 / rate5 + 1 / 250) / 10 / 3600)


def test_an_update_step_runs_and_the_device_line_is_one_line():
    bench.update_stepper("maddpg", 3, "cpu", "bf16", batch_size=16)()
    line = bench.describe_devices()
    assert "\n" not in line and line.startswith(f"torch {torch.__version__}; devices: cpu (")


@pytest.mark.skipif(torch.cuda.is_available(), reason="the CPU-only output")
def test_bench_device_part_on_a_cpu_only_machine_prints_cpu_rows_and_says_there_is_no_gpu(capsys, monkeypatch):
    monkeypatch.setattr(bench, "DEVICE_SCALES", (3,))  # the command reads it from there when it runs
    bench_cli.run(argparse.Namespace(seconds=0.01, only=["device"]))
    out = capsys.readouterr().out
    assert "no CUDA device" in out.splitlines()[1]
    assert "cpu      fp32   3v3" in out and "cpu      bf16   3v3" in out
    assert out.rstrip().endswith("need one (docs/gpu.md)")


def test_large_swarm_rows_measure_memory_that_grows_with_the_swarm_and_a_fixed_observation():
    small, big = (bench.simulator_memory(bench.SwarmConfig(n_per_team=n), 4) for n in (10, 50))
    assert 0 < small < big  # pairwise geometry: about quadratic in the swarm
    assert bench.obs_dim(bench.SwarmConfig(n_per_team=100)) == bench.obs_dim(bench.SwarmConfig(n_per_team=20))
