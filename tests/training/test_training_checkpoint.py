"""Checkpoints: atomic, verified, resumable to the same weights, corrupt files refused."""

import argparse
import dataclasses
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import torch
from run_helpers import Stop, assert_same_learner, weights

from pipeline.cli import train as cli
from pipeline.cli.train import add_arguments
from pipeline.core import checkpoint as ckpt
from pipeline.env import SwarmBatch, SwarmConfig
from pipeline.training.train import train

ROOT = Path(__file__).resolve().parents[2]


def test_round_trip_and_weights_only_loading(tmp_path):
    obj = {"w": torch.arange(5.0), "n": 3, "rng": {"state": {"state": 2**100 + 7, "inc": 5}}, "rows": [{"a": 1.5}]}
    ckpt.save(obj, tmp_path / "x.pt")
    back = ckpt.load(tmp_path / "x.pt")
    assert torch.equal(back["w"], obj["w"]) and back["rng"] == obj["rng"] and back["rows"] == obj["rows"]
    frame = torch.load(tmp_path / "x.pt", weights_only=True)  # the outer frame itself
    assert frame["format"] == ckpt.FORMAT and frame["length"] == frame["payload"].numel()
    assert [p.name for p in tmp_path.iterdir()] == ["x.pt"]  # no temporary left behind


def test_simulator_state_round_trips_through_a_checkpoint(tmp_path):
    sim = SwarmBatch(SwarmConfig(n_per_team=2), num_envs=3, seed=4)
    view = sim.reset()
    ckpt.save({"sim": ckpt.dump_dataclass(sim.state), "view": ckpt.dump_dataclass(view)}, tmp_path / "s.pt")
    back = ckpt.load(tmp_path / "s.pt")
    state, again = ckpt.restore_dataclass(sim.state, back["sim"]), ckpt.restore_dataclass(view, back["view"])
    for a, b in [(sim.state, state), (view, again)]:
        _assert_same_dataclass(a, b)


def _assert_same_dataclass(a, b, where: str = "") -> None:
    assert type(a) is type(b), where
    if dataclasses.is_dataclass(a):
        for f in dataclasses.fields(a):
            _assert_same_dataclass(getattr(a, f.name), getattr(b, f.name), f"{where}.{f.name}")
    elif isinstance(a, np.ndarray):
        assert a.dtype == b.dtype and np.array_equal(a, b), where
    else:
        assert a == b, where


@pytest.mark.parametrize("damage", ["flip", "truncate", "empty"])
def test_corrupt_checkpoint_is_detected_and_not_loaded(tmp_path, damage):
    path = tmp_path / "checkpoint.pt"
    ckpt.save({"w": torch.randn(1000)}, path)
    data = bytearray(path.read_bytes())
    if damage == "flip":
        data[len(data) // 2] ^= 0xFF
    elif damage == "truncate":
        data = data[: len(data) - 100]
    else:
        data = bytearray()
    path.write_bytes(bytes(data))
    with pytest.raises(ckpt.CheckpointError, match=str(path)):
        ckpt.load(path)


def test_corrupt_buffer_chunk_is_detected(tmp_path):
    entry = ckpt.save_arrays({"obs": np.arange(100, dtype=np.float16)}, tmp_path / "buffer_0.npz")
    assert ckpt.load_arrays(tmp_path, entry)["obs"][7] == 7
    path = tmp_path / "buffer_0.npz"
    data = bytearray(path.read_bytes())
    data[-30] ^= 0x01
    path.write_bytes(bytes(data))
    with pytest.raises(ckpt.CheckpointError, match="buffer_0.npz"):
        ckpt.load_arrays(tmp_path, entry)


def test_interrupted_run_resumes_to_the_same_weights(tmp_path, tiny_run):
    cfg = tiny_run(steps=2400, ckpt_every=600, learner={"buffer_size": 800})  # the ring wraps
    full = train(cfg, tmp_path / "full", progress=False)

    def crash(env_steps):
        if env_steps >= 1200:
            raise Stop

    with pytest.raises(Stop):
        train(cfg, tmp_path / "cut", progress=False, on_checkpoint=crash)
    assert not (tmp_path / "cut" / "final.pt").exists()
    resumed = train(cfg, tmp_path / "cut", progress=False)
    assert_same_learner(weights(tmp_path / "full"), weights(tmp_path / "cut"))
    cols = ["env_steps", "win_rate", "mean_return", "loss/critic", "updates"]
    assert resumed[cols].equals(full[cols])


def test_training_refuses_a_corrupt_checkpoint(tmp_path, tiny_run):
    cfg = tiny_run(steps=1600)

    def crash(env_steps):
        raise Stop

    with pytest.raises(Stop):
        train(cfg, tmp_path, progress=False, on_checkpoint=crash)
    path = tmp_path / "ckpt" / "checkpoint.pt"
    data = bytearray(path.read_bytes())
    data[len(data) // 3] ^= 0x10
    path.write_bytes(bytes(data))
    with pytest.raises(ckpt.CheckpointError, match="checkpoint.pt"):
        train(cfg, tmp_path, progress=False)


def test_killed_process_resumes_to_the_same_weights(tmp_path):
    """SIGKILL a real `python -m pipeline train` after its first checkpoint, start it again,
    and compare with an uninterrupted run of the same command in this process."""
    argv = [
        "train",
        "--algo",
        "maddpg",
        "--scale",
        "3",
        "--seed",
        "1",
        "--steps",
        "3000",
        "--num-envs",
        "16",
        "--eval-every",
        "100000",
        "--eval-episodes",
        "4",
        "--ckpt-every",
        "1000",
        "--no-record",
        "--no-progress",
        "--set",
        "update_every=10",
        "--set",
        "batch_size=32",
        "--set",
        "learning_starts=500",
        "--set",
        "buffer_size=4000",
    ]
    cut = tmp_path / "cut"
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    proc = subprocess.Popen(
        [sys.executable, "-m", "pipeline", *argv, "--out", str(cut)],
        cwd=ROOT,
        env=env,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
    )
    deadline = time.time() + 60
    while not (cut / "ckpt" / "checkpoint.pt").exists() and proc.poll() is None and time.time() < deadline:
        time.sleep(0.02)
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    assert proc.returncode == -signal.SIGKILL, proc.stderr.read().decode()[-2000:]
    assert not (cut / "final.pt").exists()
    parser = argparse.ArgumentParser()
    add_arguments(parser)
    assert cli.run(parser.parse_args(argv[1:] + ["--out", str(cut)])) == 0  # resumes
    assert cli.run(parser.parse_args(argv[1:] + ["--out", str(tmp_path / "full")])) == 0  # uninterrupted
    assert_same_learner(weights(tmp_path / "full"), weights(cut))


def test_finished_run_with_kept_checkpoint_extends_like_a_longer_run(tmp_path, tiny_run):
    short = tiny_run(steps=1600, eval_every=800, keep_checkpoint=True, algo="iddpg")
    train(short, tmp_path / "ext", progress=False)
    longer = train(tiny_run(steps=2400, eval_every=800, algo="iddpg"), tmp_path / "ext", progress=False)
    straight = train(tiny_run(steps=2400, eval_every=800, algo="iddpg"), tmp_path / "straight", progress=False)
    assert_same_learner(weights(tmp_path / "ext"), weights(tmp_path / "straight"))
    assert longer.env_steps.tolist() == straight.env_steps.tolist() == [0, 800, 1600, 2400]
    with pytest.raises(ValueError, match="cannot be extended"):  # its checkpoint is gone now
        train(tiny_run(steps=3200, eval_every=800, algo="iddpg"), tmp_path / "ext", progress=False)
