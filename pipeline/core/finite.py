"""Stopping a run whose numbers went non-finite, instead of publishing NaN weights as done.

The training loops call `check_finite_metrics` after every gradient step (the losses are
Python floats by then, so it costs nothing) and `check_finite_weights` at each evaluation
and before the final weights are written. Either raises `TrainingDiverged` naming the step
and the loss or tensor; the run then has no final.pt and the engine writes no DONE.
"""

from __future__ import annotations

import math

import torch

from pipeline.core.errors import UserError


class TrainingDiverged(UserError, RuntimeError):
    """A loss or a weight became NaN or infinite: the run stops, is never marked done, and
    writes no final.pt (the settings, e.g. a learning rate, are what to change)."""


def check_finite_metrics(metrics: dict[str, float], env_steps: int, update: int) -> None:
    for name, value in metrics.items():
        if not math.isfinite(value):
            raise TrainingDiverged(
                f"training diverged at env step {env_steps} (update {update}): {name} is {value}; "
                f"the run is stopped and not marked done"
            )


def check_finite_weights(state: dict, env_steps: int) -> None:
    """Raise TrainingDiverged naming the first tensor of a (nested) state dict that holds a NaN
    or an infinity: the networks and optimiser moments of the learner."""
    stack: list[tuple[str, object]] = [("", state)]
    while stack:
        path, item = stack.pop()
        if isinstance(item, dict):
            stack.extend((f"{path}.{k}" if path else str(k), v) for k, v in reversed(list(item.items())))
        elif isinstance(item, (list, tuple)):
            stack.extend((f"{path}[{i}]", v) for i, v in reversed(list(enumerate(item))))
        elif isinstance(item, torch.Tensor) and item.is_floating_point() and not bool(torch.isfinite(item).all()):
            raise TrainingDiverged(
                f"training diverged by env step {env_steps}: tensor {path} holds "
                f"{int((~torch.isfinite(item)).sum())} non-finite value(s); "
                f"the run is stopped and not marked done"
            )
