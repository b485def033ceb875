"""Actor and critic networks: MLPs with 2 hidden layers of 128 (paper section 5.1).

Parameter sharing (paper section 4.3): one actor and one critic serve every red UAV; the
agent's one-hot identity is appended to both inputs [ours], so the shared networks can still
tell the agents apart. Inputs are batch-first with the agent axis second: [B, n, features].

The first layer of each network is a `PartsLinear`: a Linear layer over the concatenation
(parts..., agent one-hot), computed part by part, so the concatenation is never built and a
part that is the same for every agent (the joint action in the critic target) may be given
once as [B, 1, d] and broadcast. Its parameters are those of the plain Linear layer.

With `precision="bf16"` every network runs its forward pass under bfloat16 autocast (the
matrix products in bfloat16, accumulated in float32 by the kernels; parameters, gradients and
optimiser state stay float32) and returns float32; "fp32" runs it as it is.

`GRUNet` is the recurrent counterpart of `Actor` and `Critic` (the PPO family's option,
`PPOConfig.recurrent`): the same MLP trunk up to the last hidden width, a GRU cell of that
width, and a linear head. Its hidden state is an input and an output, never kept inside it,
so one network serves any number of arena batches at once (`ppo.py`, `memory.py`).
"""

from __future__ import annotations

from typing import Sequence

import torch
from torch import nn

from pipeline.core.device import autocast


class PartsLinear(nn.Module):
    """y = W [x_1, ..., x_k, onehot(agent)] + b for parts x_k [B, n or 1, d_k] -> [B, n, out].

    W is kept as one contiguous block per part (a sliced weight would slow the matmul by a
    third), initialised as `nn.Linear` initialises the whole W (bound 1 / sqrt(fan_in)).
    """

    def __init__(self, part_dims: Sequence[int], n_agents: int, out_dim: int):
        super().__init__()
        full = nn.Linear(sum(part_dims) + n_agents, out_dim)
        blocks = torch.split(full.weight.detach(), list(part_dims) + [n_agents], dim=1)
        self.weights = nn.ParameterList(nn.Parameter(w.contiguous()) for w in blocks[:-1])
        self.agent = nn.Parameter(blocks[-1].t().contiguous())  # [n, out]: the one-hot's columns
        self.bias = nn.Parameter(full.bias.detach().clone())
        self.part_dims = tuple(part_dims)

    def forward(self, parts: Sequence[torch.Tensor]) -> torch.Tensor:
        if len(parts) != len(self.part_dims):
            raise ValueError(f"expected {len(self.part_dims)} input parts, got {len(parts)}")
        y = None
        for x, w in zip(parts, self.weights):
            if x.shape[-1] != w.shape[1]:
                raise ValueError(f"input part has {x.shape[-1]} features, expected {w.shape[1]}")
            # matmul folds a contiguous [B, rows, d] into one 2-D matmul, and its result is no
            # view, so the sums below can be taken in place (an expanded part is copied first,
            # as reshape would copy it)
            term = torch.matmul(x.contiguous(), w.t())
            y = term if y is None else _add(y, term)
        assert y is not None  # every network here has an input part (observations at least)
        return _add(y, self.agent + self.bias)


def _add(y: torch.Tensor, other: torch.Tensor) -> torch.Tensor:
    """y + other, in place when y already has the broadcast shape (the same sums, one
    [B, n, out] pass less); autograd needs neither operand of an addition."""
    if y.shape == torch.broadcast_shapes(y.shape, other.shape):
        return y.add_(other)
    return y + other


class MLP(nn.Module):
    """PartsLinear, then ReLU and Linear layers; hidden widths from `hidden`; `precision` as
    in the module docstring."""

    def __init__(
        self, part_dims: Sequence[int], n_agents: int, out_dim: int, hidden: Sequence[int], precision: str = "fp32"
    ):
        super().__init__()
        widths = list(hidden) + [out_dim]
        self.first = PartsLinear(part_dims, n_agents, widths[0])
        self.rest = nn.ModuleList(nn.Linear(a, b) for a, b in zip(widths[:-1], widths[1:]))
        self.precision = precision

    def forward(self, parts: Sequence[torch.Tensor]) -> torch.Tensor:
        if self.precision == "fp32":
            return self._forward(parts)
        with autocast(parts[0].device, self.precision):
            return self._forward(parts).float()

    def _forward(self, parts: Sequence[torch.Tensor]) -> torch.Tensor:
        x = self.first(parts)
        lead = x.shape[:-1]
        for layer in self.rest:
            # ReLU in place: no layer here keeps its output for the backward pass (ReLU keeps
            # its own result); 2-D from here: faster matmuls than [B, n, d]
            x = layer(torch.relu_(x).reshape(-1, x.shape[-1]))
        return x.reshape(*lead, -1)


class Actor(nn.Module):
    """o_i (+ agent one-hot) -> unmasked logits over the discrete actions."""

    def __init__(self, obs_dim: int, n_agents: int, n_actions: int, hidden: Sequence[int], precision: str = "fp32"):
        super().__init__()
        self.net = MLP([obs_dim], n_agents, n_actions, hidden, precision)

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        """obs [B, n, obs_dim] -> logits [B, n, n_actions]."""
        return self.net([obs])


class Critic(nn.Module):
    """The parts the learner's `critic_input` hook returns (+ agent one-hot) -> Q."""

    def __init__(self, part_dims: Sequence[int], n_agents: int, hidden: Sequence[int], precision: str = "fp32"):
        super().__init__()
        self.net = MLP(part_dims, n_agents, 1, hidden, precision)

    def forward(self, parts: Sequence[torch.Tensor]) -> torch.Tensor:
        """parts [B, n or 1, d_k] -> Q [B, n]."""
        return self.net(parts).squeeze(-1)


class GRUNet(nn.Module):
    """parts [B, n, d_k] (+ agent one-hot) and a hidden state h [B, n, H] -> (outputs
    [B, n, out_dim], the next h): the `MLP` trunk of `hidden` (its last layer's width H, then
    ReLU), a `GRUCell` of width H, a Linear head (MAPPO's RNN policy and value, Yu et al. 2022,
    without its LayerNorms). fp32 only: the PPO family runs in fp32."""

    def __init__(self, part_dims: Sequence[int], n_agents: int, out_dim: int, hidden: Sequence[int]):
        super().__init__()
        self.width = hidden[-1]
        self.trunk = MLP(part_dims, n_agents, self.width, hidden[:-1])
        self.gru = nn.GRUCell(self.width, self.width)
        self.head = nn.Linear(self.width, out_dim)

    def forward(self, parts: Sequence[torch.Tensor], h: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """One step: parts [B, n, d_k], h [B, n, H] -> (outputs [B, n, out_dim], h [B, n, H])."""
        x = torch.relu(self.trunk(parts))
        h = self.gru(x.reshape(-1, self.width), h.reshape(-1, self.width)).reshape(h.shape)
        return self.head(h), h

    def unroll(
        self, parts: Sequence[torch.Tensor], h: torch.Tensor, reset: torch.Tensor
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """L steps of B sequences (backpropagation through time): parts [L, B, n, d_k], h [B, n, H]
        the state before the first step, reset [L, B] bool (an episode starts at that step: it
        starts from zeros) -> (outputs [L, B, n, out_dim], the state after each step [L, B, n, H])."""
        steps, b = reset.shape
        n = h.shape[1]
        # the trunk and the head see every step at once; only the cell runs step by step
        x = torch.relu(self.trunk([p.reshape(steps * b, n, p.shape[-1]) for p in parts]))
        x = x.reshape(steps, b * n, self.width)
        keep = (~reset).to(h.dtype).repeat_interleave(n, dim=1)[..., None]  # [L, B * n, 1]
        state = h.reshape(b * n, self.width)
        states = []
        for t in range(steps):
            state = self.gru(x[t], state * keep[t])
            states.append(state)
        after = torch.stack(states)
        return self.head(after).reshape(steps, b, n, -1), after.reshape(steps, b, n, self.width)
