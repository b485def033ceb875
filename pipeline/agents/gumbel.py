"""Discrete actions for DDPG-family learners: masked logits and Gumbel-softmax sampling.

Masking (paper section 4.4): an unavailable action's logit is -inf in the forward pass, so
its probability is exactly 0 and it is never sampled; `torch.where` passes no gradient to
the masked entries, and softmax has zero derivative at a zero probability, so the backward
pass is masked as well.

Straight-through Gumbel-softmax (Jang et al. 2017): the forward value is the one-hot of
argmax(logits + g), g ~ Gumbel(0, 1), i.e. an exact sample of softmax(logits); the gradient
is that of softmax((logits + g) / temperature).

The noise is drawn on the host from the learner's CPU generator and then moved to the logits'
device, so a learner on any device draws the same noise from the same stream, and its
generator state (in every checkpoint) is the same kind of state everywhere.
"""

from __future__ import annotations

import numpy as np
import torch

from pipeline.core.device import to_device, to_host


def masked_logits(logits: torch.Tensor, mask: torch.Tensor | None) -> torch.Tensor:
    """Logits [..., A] with unavailable actions (mask == 0) set to -inf; `None` = no mask."""
    if mask is None:
        return logits
    return torch.where(mask.bool(), logits, torch.full_like(logits, -torch.inf))


def gumbel_noise(shape, generator: torch.Generator | None = None) -> torch.Tensor:
    """Standard Gumbel draws; the uniform is kept inside (0, 1) so the logs stay finite."""
    u = torch.rand(shape, generator=generator).clamp_(1e-10, 1.0 - 1e-7)
    return -torch.log(-torch.log(u))


def gumbel_softmax_st(
    logits: torch.Tensor, generator: torch.Generator | None = None, temperature: float = 1.0
) -> torch.Tensor:
    """[..., A] one-hot sample (forward) carrying the soft sample's gradient (backward).

    `logits` must already be masked; a row with every entry -inf is an error of the caller.
    """
    y = (logits + to_device(gumbel_noise(logits.shape, generator), logits.device)) / temperature
    soft = torch.softmax(y, dim=-1)
    hard = torch.nn.functional.one_hot(y.argmax(-1), logits.shape[-1]).to(soft.dtype)
    return hard - soft.detach() + soft


def gumbel_sample(logits: torch.Tensor, generator: torch.Generator | None = None) -> torch.Tensor:
    """Int actions [...] drawn from softmax(logits) by Gumbel-max (no gradient)."""
    return (logits + to_device(gumbel_noise(logits.shape, generator), logits.device)).argmax(-1)


def sample_actions(logits: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """Gumbel-max sampling of int actions [...] from masked numpy logits [..., A]."""
    return np.argmax(logits + rng.gumbel(size=logits.shape).astype(logits.dtype), axis=-1)


def policy_logits(actor: torch.nn.Module, view, device: torch.device, action_mask: bool) -> np.ndarray:
    """The actor's logits [E, n, A] for a RedView's observations, on the host: one transfer
    there and one back, and the mask (-inf where unavailable, with `action_mask`) applied on
    the host, so the mask never travels (every learner's `act`)."""
    with torch.no_grad():
        obs = to_device(torch.from_numpy(np.ascontiguousarray(view.obs, np.float32)), device)
        logits = to_host(actor(obs))
    return mask_on_host(logits, view, action_mask)


def mask_on_host(logits: np.ndarray, view, action_mask: bool) -> np.ndarray:
    """Host logits [E, n, A] with -inf where the view's action mask says unavailable (with
    `action_mask`; else as they are)."""
    if action_mask:
        logits = np.where(np.asarray(view.action_mask, bool), logits, np.float32(-np.inf))
    return logits
