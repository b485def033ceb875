"""`make bench`'s TorchRL peer (`pipeline.analysis.peer`): the pipeline learns from a tiny 2v2
batch with the networks MAPPO has, and the bench prints ours beside it with the ratio."""

from __future__ import annotations

import argparse
import importlib
import warnings

import pytest
import torch

from pipeline.analysis import throughput
from pipeline.cli import bench as bench_cli
from pipeline.env import NUM_ACTIONS, SwarmConfig, obs_dim

pytestmark = [
    pytest.mark.filterwarnings("ignore:PettingZoo in TorchRL is tested"),
    pytest.mark.filterwarnings("ignore::DeprecationWarning"),
]


@pytest.fixture(scope="module")
def peer():
    """`pipeline.analysis.peer`, imported here rather than at collection: torchrl's ~3 s would
    be paid by every pytest worker, whether it runs this file or not."""
    pytest.importorskip("torchrl")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", DeprecationWarning)  # torchrl 0.15's own, at import
        return importlib.import_module("pipeline.analysis.peer")


@pytest.fixture(autouse=True)
def restore_torch_threads():
    """peer_throughput pins one torch thread, as the bench measures; other tests get theirs back."""
    threads = torch.get_num_threads()
    yield
    torch.set_num_threads(threads)


def weights(net: torch.nn.Module) -> list[tuple[int, ...]]:
    return [tuple(p.shape) for name, p in net.named_parameters() if name.endswith("weight")]


def test_the_peer_has_mappos_networks_and_learns_from_a_tiny_batch(peer):
    n, p = 2, peer.Peer(2, num_envs=2, frames_per_batch=32)
    try:
        d = obs_dim(SwarmConfig(n_per_team=n))
        # one set of weights for every agent (share_params): no leading agent dimension
        assert weights(p.actor_net) == [(64, d), (64, 64), (NUM_ACTIONS, 64)]
        assert weights(p.critic_net) == [(64, n * d), (64, 64), (1, 64)]  # centralised over the observations
        assert (p.ppo.epochs, p.ppo.minibatches, p.ppo.lr) == (5, 1, 5e-4)
        before = [t.detach().clone() for t in p.loss.parameters()]
        assert p.batch() == 32
        assert p.update_time > 0
        assert all(torch.isfinite(t).all() for t in p.loss.parameters())
        assert any(not torch.equal(a, b) for a, b in zip(before, p.loss.parameters()))
    finally:
        p.close()


def test_the_peer_rate_is_positive(peer):
    r = peer.peer_throughput(2, seconds=0.0, num_envs=2, frames_per_batch=16, repeats=1)
    assert r["frames_per_batch"] == 16 and r["env_steps_per_s"] > 0 and 0 < r["update_share"] < 1
    assert r["env_steps_per_cpu_s"] > 0
    assert torch.get_num_threads() == 1


def test_the_bench_prints_ours_beside_the_peer_with_the_ratio(peer, capsys, monkeypatch):
    monkeypatch.setattr(
        throughput,  # the command imports it from there when it runs
        "training_throughput",
        lambda algo, n, s: {"env_steps_per_s": 300.0 * n, "env_steps_per_cpu_s": 600.0 * n, "update_share": 0.5},
    )
    monkeypatch.setattr(
        peer,
        "peer_throughput",
        lambda n, s: {
            "env_steps_per_s": 100.0,
            "env_steps_per_cpu_s": 100.0,
            "update_share": 0.2,
            "load_avg_1min": 1.0,
        },
    )
    bench_cli.run(argparse.Namespace(seconds=0.01, only=["peer"]))
    out = capsys.readouterr().out
    assert "3v3" in out and "10v10" in out and "ratio_cpu" in out
    assert "ours / TorchRL's: 9.0x at worst in wall time, 18.0x in CPU time (goal >= 3x; load average 1.0" in out
