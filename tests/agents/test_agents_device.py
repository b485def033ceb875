"""Learners on a torch device: the CPU default unchanged, one transfer per act and per batch
array, bfloat16 autocast, state dicts that load across devices, the replay ring on a device;
and, where CUDA is present, determinism on the GPU and its agreement with the CPU."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from pipeline.agents import make_learner
from pipeline.agents import buffer as buffer_module
from pipeline.agents import gumbel as gumbel_module
from pipeline.agents.base import DDPGConfig
from pipeline.agents.buffer import ReplayBuffer
from pipeline.core import checkpoint as ckpt
from pipeline.core import device as dev
from pipeline.core.errors import UserError
from pipeline.env import NUM_ACTIONS, SwarmBatch, SwarmConfig
from pipeline.training.config import TrainConfig, train_config

ENV = SwarmConfig(n_per_team=3)
CUDA = pytest.mark.skipif(not torch.cuda.is_available(), reason="needs a CUDA device")


def filled(algo: str = "maddpg", cfg: DDPGConfig | None = None, state: str = "store", device: str | None = None):
    """A learner and a buffer of 8 arenas x 12 steps of its own play (`state`: the buffer's mode)."""
    env = ENV if state == "store" else ENV.replace(state_mode="concat")
    learner = make_learner(algo, cfg or DDPGConfig(batch_size=32), env, seed=4)
    sim = SwarmBatch(env, num_envs=8, seed=2)
    view = sim.reset()
    mode = state if learner.uses_state else "none"
    args = (8 * 16, 8, env.n_per_team, learner.obs_dim, learner.state_dim, NUM_ACTIONS)
    buf = ReplayBuffer(*args, state=mode, device=device)
    for _ in range(12):
        action = learner.act(view, explore=True)
        out = sim.step(action)
        buf.add(view, action, out.reward, out.done)
        view = out.view
    return learner, buf, view


def updated(learner, buf, updates: int = 3) -> list[dict]:
    rng = np.random.default_rng(0)
    return [learner.update(buf.sample(32, rng)) for _ in range(updates)]


def same_weights(a: dict, b: dict) -> bool:
    return all(torch.equal(a[net][k], b[net][k]) for net in ("actor", "critic", "critic_target") for k in a[net])


# ---- the CPU default ------------------------------------------------------------------------


def test_an_explicit_cpu_device_is_the_default_bit_for_bit():
    a, buf, _ = filled()
    b = make_learner("maddpg", DDPGConfig(batch_size=32, device="cpu"), ENV, seed=4, device="cpu")
    assert updated(a, buf) == updated(b, buf)
    assert same_weights(a.state_dict(), b.state_dict())
    assert a.device == b.device == torch.device("cpu")


def test_device_and_precision_stay_out_of_the_config_dict_at_their_defaults():
    assert "device" not in DDPGConfig().to_dict() and "precision" not in DDPGConfig().to_dict()
    assert DDPGConfig(device="cpu", precision="fp32").to_dict() == DDPGConfig().to_dict()
    assert train_config("hmaddpg", {"learner.device": "cpu"}).to_dict() == train_config("hmaddpg").to_dict()
    changed = DDPGConfig(device="cuda", precision="bf16").to_dict()  # a config only: nothing runs on cuda
    assert (changed["device"], changed["precision"]) == ("cuda", "bf16")
    assert TrainConfig.from_dict({"learner": changed}).learner == DDPGConfig(device="cuda", precision="bf16")


def test_auto_resolves_to_this_machines_device():
    learner = make_learner("iddpg", DDPGConfig(device="auto"), ENV, seed=0)
    assert learner.device.type == ("cuda" if torch.cuda.is_available() else "cpu")


@pytest.mark.skipif(torch.cuda.is_available(), reason="a machine without CUDA")
def test_a_cuda_learner_without_cuda_is_one_user_error_and_a_cpu_override_flies_it():
    with pytest.raises(UserError, match="learner.device cuda: .* sees no CUDA device"):
        make_learner("maddpg", DDPGConfig(device="cuda"), ENV, seed=0)
    learner = make_learner("hmaddpg", DDPGConfig(device="cuda"), ENV, seed=0, device="cpu")  # a GPU policy, flown here
    assert learner.device == torch.device("cpu")


# ---- transfers ------------------------------------------------------------------------------


def counting(monkeypatch, module) -> list:
    calls: list = []
    real = module.to_device

    def spy(x, device):
        calls.append(tuple(x.shape))
        return real(x, device)

    monkeypatch.setattr(module, "to_device", spy)
    return calls


@pytest.mark.parametrize("explore", [True, False])
def test_act_takes_the_stacked_observations_over_in_one_transfer(monkeypatch, explore):
    learner, _, view = filled()
    calls = counting(monkeypatch, gumbel_module)  # where every learner's act takes its logits
    actions = learner.act(view, explore=explore)
    assert calls == [view.obs.shape] and actions.shape == (8, 3)


@pytest.mark.parametrize("state, arrays", [("store", 11), ("concat", 9)])
def test_update_takes_each_batch_array_over_once(monkeypatch, state, arrays):
    """Eleven arrays of a stored-state batch; a concatenated state views the observations and
    is made again from them on the device, so it never travels."""
    learner, buf, _ = filled(state=state)
    batch = buf.sample(32, np.random.default_rng(0))
    moved, noise = counting(monkeypatch, buffer_module), counting(monkeypatch, gumbel_module)
    learner.update(batch)
    assert len(moved) == arrays and len(set(map(id, moved))) == len(moved)
    assert noise == [(32, 3, NUM_ACTIONS)] * 2  # the target's and the actor loss's Gumbel noise


def test_moving_a_batch_to_its_own_device_copies_nothing():
    _, buf, _ = filled(state="concat")
    batch = buf.sample(16, np.random.default_rng(1))
    same = batch.to(torch.device("cpu"))
    assert same.obs is batch.obs and same.state is batch.state and same.reward is batch.reward


# ---- bfloat16 -------------------------------------------------------------------------------


def test_bf16_updates_are_finite_and_close_to_fp32_but_not_equal():
    fp32, buf, view = filled()
    bf16 = make_learner("maddpg", DDPGConfig(batch_size=32, precision="bf16"), ENV, seed=4)
    a, b = updated(fp32, buf, 2), updated(bf16, buf, 2)
    assert all(np.isfinite(list(m.values())).all() for m in b)
    assert a != b
    for ma, mb in zip(a, b):
        for key in ma:
            assert mb[key] == pytest.approx(ma[key], rel=0.05, abs=0.02), key
    la = fp32.actor(torch.from_numpy(view.obs))
    lb = bf16.actor(torch.from_numpy(view.obs))
    assert lb.dtype == torch.float32 and torch.allclose(la, lb, rtol=0.05, atol=0.05)
    assert all(p.dtype == torch.float32 for p in bf16.actor.parameters())


def test_bf16_runs_the_matrix_products_in_bfloat16(monkeypatch):
    learner = make_learner("iddpg", DDPGConfig(precision="bf16"), ENV, seed=0)
    seen = []
    real = torch.matmul

    def spy(a, b):
        out = real(a, b)
        seen.append(out.dtype)
        return out

    monkeypatch.setattr(torch, "matmul", spy)
    learner.actor(torch.zeros(2, 3, learner.obs_dim))
    assert seen == [torch.bfloat16]


# ---- persistence ----------------------------------------------------------------------------


def test_state_dict_holds_cpu_tensors_and_loads_into_a_learner_on_another_device(tmp_path):
    learner, buf, view = filled()
    updated(learner, buf, 2)
    d = learner.state_dict()
    tensors = [t for net in ("actor", "critic", "actor_target", "critic_target") for t in d[net].values()]
    tensors += [t for s in d["critic_opt"]["state"].values() for t in s.values() if isinstance(t, torch.Tensor)]
    assert all(t.device.type == "cpu" for t in tensors)
    ckpt.save({"learner": d}, tmp_path / "c.pt")
    other = "cuda" if torch.cuda.is_available() else "cpu"
    fresh = make_learner("maddpg", DDPGConfig(batch_size=32), ENV, seed=99, device=other)
    fresh.load_state_dict(ckpt.load(tmp_path / "c.pt")["learner"])
    assert same_weights(fresh.state_dict(), learner.state_dict())
    obs = torch.from_numpy(view.obs)
    assert torch.allclose(fresh.actor(obs.to(fresh.device)).cpu(), learner.actor(obs), atol=1e-5)
    if other == "cpu":  # the same weights and generators: the same actions
        assert np.array_equal(fresh.act(view, explore=True), learner.act(view, explore=True))


# ---- the replay ring on a device ------------------------------------------------------------


@pytest.mark.parametrize("state", ["store", "concat"])
def test_a_ring_on_a_device_samples_what_the_host_ring_samples(state):
    learner, host, _ = filled(state=state)
    dev = "cuda" if torch.cuda.is_available() else "cpu"
    _, ring, _ = filled(state=state, device=dev)
    a, b = host.sample(32, np.random.default_rng(5)), ring.sample(32, np.random.default_rng(5))
    for name in ("obs", "state", "action", "action_mask", "alive", "reward", "done", "next_obs", "next_alive"):
        assert torch.equal(getattr(a, name), getattr(b, name).cpu()), name
    rows = ring.export_rows(ring.written - 4, ring.written)
    host_rows = host.export_rows(host.written - 4, host.written)
    assert all(np.array_equal(rows[k], host_rows[k]) and rows[k].dtype == host_rows[k].dtype for k in rows)
    copy = ReplayBuffer(8 * 16, 8, 3, learner.obs_dim, ring.state_dim, NUM_ACTIONS, state=ring.state_mode, device=dev)
    copy.import_rows(ring.written - 4, rows)
    assert np.array_equal(copy.export_rows(ring.written - 4, ring.written)["obs"], rows["obs"])


@pytest.mark.parametrize("state,steps", [("store", False), ("concat", True), ("none", False)])
def test_a_rings_footprint_is_what_its_arrays_take(state, steps):
    args = (8 * 16, 8, 3, 30, 40, NUM_ACTIONS)
    ring = ReplayBuffer(*args, state=state, steps=steps)
    assert ReplayBuffer.footprint(*args, state=state, steps=steps) == sum(a.nbytes for a in ring.arrays.values())


def test_a_cuda_learners_ring_goes_to_the_gpu_only_where_its_share_of_the_memory_holds_it(monkeypatch):
    free = 20 << 30
    monkeypatch.setattr(torch.cuda, "mem_get_info", lambda device=None: (free, 80 << 30))
    cuda = torch.device("cuda")
    monkeypatch.delenv(dev.JOBS_ENV, raising=False)
    assert dev.replay_device(cuda, 5 << 30) == "cuda"  # one run: 18 GiB less 1.5 for itself
    monkeypatch.setenv(dev.JOBS_ENV, "8")  # 8 runs: 2.25 GiB each less 1.5
    assert dev.replay_device(cuda, 5 << 30) is None
    assert dev.replay_device(cuda, 1 << 29) == "cuda"
    assert dev.replay_device(torch.device("cpu"), 1) is None  # a CPU learner's ring is the host's


# ---- on a GPU -------------------------------------------------------------------------------


@CUDA
def test_the_same_config_twice_on_the_gpu_gives_the_same_numbers():
    cfg = DDPGConfig(batch_size=32, device="cuda")
    (a, buf, _), (b, _, _) = filled(cfg=cfg), filled(cfg=cfg)
    assert updated(a, buf, 4) == updated(b, buf, 4)
    assert same_weights(a.state_dict(), b.state_dict())
    assert torch.are_deterministic_algorithms_enabled()


@CUDA
@pytest.mark.parametrize("precision", ["fp32", "bf16"])
def test_the_gpu_update_is_close_to_the_cpu_update(precision):
    cpu, buf, view = filled()
    gpu = make_learner("maddpg", DDPGConfig(batch_size=32, device="cuda", precision=precision), ENV, seed=4)
    for ma, mb in zip(updated(cpu, buf, 2), updated(gpu, buf, 2)):
        for key in ma:
            tol = {"rel": 0.05, "abs": 0.02} if precision == "bf16" else {"rel": 1e-3, "abs": 1e-4}
            assert mb[key] == pytest.approx(ma[key], **tol), key
    assert gpu.act(view, explore=False).shape == (8, 3)


@CUDA
def test_a_checkpoint_written_on_the_gpu_loads_on_the_cpu(tmp_path):
    gpu, buf, view = filled(cfg=DDPGConfig(batch_size=32, device="cuda"))
    updated(gpu, buf, 2)
    ckpt.save({"learner": gpu.state_dict()}, tmp_path / "c.pt")
    cpu = make_learner("maddpg", DDPGConfig(batch_size=32), ENV, seed=0)
    cpu.load_state_dict(ckpt.load(tmp_path / "c.pt")["learner"])
    assert same_weights(cpu.state_dict(), gpu.state_dict())
    assert cpu.actor_opt.state_dict()["state"][0]["exp_avg"].device.type == "cpu"
