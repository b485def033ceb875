"""Helpers of the run tests (tests/training, tests/agents): a run stopped on purpose, and
learner states compared tensor by tensor."""

from __future__ import annotations

from pathlib import Path

import torch

from pipeline.core import checkpoint as ckpt


class Stop(Exception):
    pass


def weights(run_dir: Path) -> dict:
    return ckpt.load(run_dir / "final.pt")["learner"]


def assert_same_learner(a: dict, b: dict) -> None:
    for net in ("actor", "critic", "actor_target", "critic_target"):
        for name, tensor in a[net].items():
            assert torch.equal(tensor, b[net][name]), f"{net}.{name} differs"
    assert a["actor_opt"]["state"][0]["exp_avg"].equal(b["actor_opt"]["state"][0]["exp_avg"])
    assert torch.equal(a["generator"], b["generator"]) and a["rng"] == b["rng"]
