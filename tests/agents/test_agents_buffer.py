"""The replay ring: next views, episode ends, wrap-around, masks, export/import."""

import numpy as np
import pytest
import torch

from pipeline.agents.buffer import ReplayBuffer
from pipeline.env import RedView

E, N, D = 4, 2, 3


def view(step: int) -> RedView:
    """Every feature of batched step `step` in arena e is 100 * step + e."""
    val = (100 * step + np.arange(E))[:, None, None].astype(np.float32)
    mask = np.zeros((E, N, 6), np.int8)
    mask[..., step % 6] = 1
    return RedView(
        obs=np.broadcast_to(val, (E, N, D)).copy(),
        state=np.broadcast_to(-val, (E, N, D)).copy(),
        action_mask=mask,
        alive=np.full((E, N), step % 2 == 0),
    )


def filled(rows: int, steps: int, state: str = "store") -> ReplayBuffer:
    buf = ReplayBuffer(rows * E, E, N, D, D if state != "concat" else N * D, 6, state=state)
    for t in range(steps):
        buf.add(view(t), np.full((E, N), t % 6), np.full((E, N), float(t)), np.full(E, t % 5 == 4))
    return buf


def test_next_view_is_the_next_row_and_masks_travel():
    buf = filled(rows=50, steps=20)
    assert len(buf) == 19 * E
    b = buf.sample(500, np.random.default_rng(0))
    step = (b.obs[:, 0, 0] // 100).long()
    env = b.obs[:, 0, 0] % 100
    assert torch.all(b.next_obs[:, 0, 0] == 100 * (step + 1) + env)
    assert torch.all(b.state == -b.obs) and torch.all(b.next_state == -b.next_obs)
    assert torch.all(b.action[:, 0] == step % 6) and torch.all(b.reward[:, 0] == step.float())
    assert torch.all(b.done == (step % 5 == 4).float())
    assert torch.all(b.action_mask[torch.arange(500), 0, step % 6])
    assert torch.all(b.next_action_mask[torch.arange(500), 0, (step + 1) % 6])
    assert torch.all(b.alive[:, 0] == (step % 2 == 0)) and torch.all(b.next_alive[:, 0] == (step % 2 == 1))
    assert step.max() == 18  # the newest row waits for its next view


def test_wrapped_ring_samples_only_the_newest_rows():
    buf = filled(rows=5, steps=23)
    b = buf.sample(400, np.random.default_rng(1))
    step = (b.obs[:, 0, 0] // 100).long()
    assert set(step.tolist()) == {18, 19, 20, 21}
    assert torch.all(b.next_obs[:, 0, 0] // 100 == step + 1)


def test_concat_state_is_rebuilt_and_none_is_not_kept():
    buf = filled(rows=10, steps=6, state="concat")
    b = buf.sample(16, np.random.default_rng(2))
    assert b.state.shape == (16, N, N * D)
    assert torch.equal(b.state[:, 1], b.obs.reshape(16, N * D))
    none = filled(rows=10, steps=6, state="none")
    assert "state" not in none.arrays and none.sample(4, np.random.default_rng(0)).state is None


def test_export_import_round_trip_keeps_sampling_identical():
    buf = filled(rows=6, steps=15)
    copy = ReplayBuffer(6 * E, E, N, D, D, 6)
    copy.import_rows(9, buf.export_rows(9, 12))
    copy.import_rows(12, buf.export_rows(12, 15))
    assert copy.written == buf.written
    for name in buf.arrays:
        assert np.array_equal(copy.arrays[name], buf.arrays[name])
    a, b = buf.sample(64, np.random.default_rng(3)), copy.sample(64, np.random.default_rng(3))
    assert torch.equal(a.obs, b.obs) and torch.equal(a.next_obs, b.next_obs)
    with pytest.raises(ValueError, match="not in the buffer"):
        buf.export_rows(0, 5)  # overwritten rows
