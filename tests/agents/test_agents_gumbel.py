"""Gumbel-softmax sampling over masked logits (paper section 4.4)."""

import numpy as np
import pytest
import torch

from pipeline.agents import make_learner
from pipeline.agents.base import DDPGConfig
from pipeline.agents.gumbel import gumbel_sample, gumbel_softmax_st, masked_logits, sample_actions
from pipeline.env import RedView, SwarmConfig


def random_mask(rows: int, seed: int = 0) -> torch.Tensor:
    g = torch.Generator().manual_seed(seed)
    mask = torch.rand(rows, 6, generator=g) < 0.4
    mask[torch.arange(rows), torch.randint(0, 6, (rows,), generator=g)] = True  # one is available
    return mask


def test_masked_action_is_never_sampled():
    mask = random_mask(4000)
    logits = 3 * torch.randn(4000, 6, generator=torch.Generator().manual_seed(1))
    logits[:, 5] += 20  # the masked entries would win if they were not masked
    ml = masked_logits(logits, mask)
    g = torch.Generator().manual_seed(2)
    rows = torch.arange(4000)
    for _ in range(5):
        y = gumbel_softmax_st(ml, g)
        assert torch.all(y[~mask] == 0)
        assert torch.all(y.sum(-1) == 1) and torch.all((y == 0) | (y == 1))
        assert torch.all(mask[rows, gumbel_sample(ml, g)])
        assert np.all(mask.numpy()[rows.numpy(), sample_actions(ml.numpy(), np.random.default_rng(3))])


def test_masked_logit_gets_zero_gradient():
    mask = random_mask(512, seed=4)
    logits = torch.randn(512, 6, generator=torch.Generator().manual_seed(5), requires_grad=True)
    y = gumbel_softmax_st(masked_logits(logits, mask), torch.Generator().manual_seed(6))
    (y * torch.randn(512, 6, generator=torch.Generator().manual_seed(7))).sum().backward()
    grad = logits.grad
    assert torch.isfinite(grad).all()
    assert torch.all(grad[~mask] == 0)
    assert grad[mask].abs().sum() > 0
    # a row with a single available action passes no gradient at all (its softmax is constant)
    single = mask.sum(-1) == 1
    assert single.any() and torch.all(grad[single] == 0)


def test_straight_through_samples_follow_the_softmax():
    logits = torch.tensor([[1.0, 0.0, -1.0, 2.0, -5.0, 0.5]]).expand(40_000, 6)
    mask = torch.tensor([True, True, True, True, True, False]).expand(40_000, 6)
    y = gumbel_softmax_st(masked_logits(logits, mask), torch.Generator().manual_seed(8))
    expected = torch.softmax(masked_logits(logits[:1], mask[:1]), -1)[0]
    assert torch.allclose(y.mean(0), expected, atol=0.01)


@pytest.mark.parametrize("action_mask", [True, False])
def test_acting_respects_the_mask_switch(action_mask):
    cfg = SwarmConfig(n_per_team=3)
    learner = make_learner("iddpg", DDPGConfig(action_mask=action_mask), cfg, seed=0)
    with torch.no_grad():  # make fire the actor's favourite everywhere
        learner.actor.net.rest[-1].bias[5] = 50.0
    e = 64
    rng = np.random.default_rng(0)
    obs = rng.normal(size=(e, 3, learner.obs_dim)).astype(np.float32)
    mask = np.ones((e, 3, 6), np.int8)
    mask[..., 5] = 0
    view = RedView(obs=obs, state=obs, action_mask=mask, alive=np.ones((e, 3), bool))
    for explore in (True, False):
        fired = learner.act(view, explore=explore) == 5
        assert not fired.any() if action_mask else fired.all()
