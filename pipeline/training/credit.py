"""When the learners take their gradient steps: the update credit of both training loops
(`train.Run.learn`, the skills' `pretrain`)."""

from __future__ import annotations


def updates_due(credit: int, steps: int, every: int, started: bool) -> tuple[int, int]:
    """(gradient updates due now, credit carried over) after `steps` new environment steps:
    steps count only once learning has `started`, one update per `every` of them, and the
    remainder is carried to the next call, so a batch of E arena-steps pays E / every updates
    on average whatever E is."""
    return divmod(credit + steps if started else credit, every)
