"""The low level of the hierarchy: one Q-network per macro, shared by every UAV (paper sections
4.1-4.3; DESIGN.md sections 5-6), its file format and its use as a `MacroBatch` low level.

Shape of the skills [ours, within the paper's "parameter sharing among the same macro actions
of agents"]: five small MLPs, one per macro, each mapping the 27-feature intrinsic observation
x_i (`pipeline.hierarchy.intrinsic`, its macro one-hot included) to six action values. One network
per macro rather than one network with a macro one-hot, because the macros' rewards differ in
kind and scale (Fire counts hits, the others are distance changes) and a shared trunk would
trade one skill's accuracy for another's; the five networks are evaluated as one batched
matmul (`SkillNet`), so the split costs nothing. No agent one-hot: a skill does not depend on
who flies it, and the same file must serve 3, 5 and 10 UAVs.

Acting: the greedy action of the running macro's network over the low-level mask (the macro's
primitive subset AND the simulator's action mask, `pipeline.hierarchy.low_level_mask`), so the
low level can never leave its macro's subset. Masked entries are -inf before the argmax.

The file `skills.pt` is a verified checkpoint (`pipeline.core.checkpoint`: torch.save of a
frame with a SHA-256 of the payload, loadable with weights_only=True) holding
{"header": JSON-able dict, "state": SkillNet state dict}. The header names the format, the
macros, the primitive actions and the intrinsic features the networks were trained on, so a
file from another version of the observation is refused instead of silently misread.
"""

from __future__ import annotations

import math
import os
from pathlib import Path
from typing import Sequence

import numpy as np
import torch
from torch import nn

from pipeline.core import checkpoint as ckpt
from pipeline.env import ACTION_NAMES, NUM_ACTIONS, rng
from pipeline.env.config import SwarmConfig
from pipeline.env.state import SwarmState
from pipeline.hierarchy import INTRINSIC_DIM, INTRINSIC_FEATURES, MACRO_NAMES, NUM_MACROS, SUBSETS, Targets

SKILLS_FORMAT = "h-maddpg-skills/1"


class SkillsError(ckpt.CheckpointError):
    """A skills file is missing, corrupt, or was made for another observation or action set."""


class SkillNet(nn.Module):
    """NUM_MACROS independent MLPs evaluated together: x [M, B, X] -> Q [M, B, A].

    Layer k holds weight [M, in, out] and bias [M, 1, out]; each macro's slice is initialised
    as `nn.Linear` initialises its own layer (uniform in +-1/sqrt(fan_in)).
    """

    def __init__(
        self,
        hidden: Sequence[int] = (128, 128),
        seed: int = 0,
        in_dim: int = INTRINSIC_DIM,
        n_actions: int = NUM_ACTIONS,
        n_macros: int = NUM_MACROS,
    ):
        super().__init__()
        widths = [in_dim, *hidden, n_actions]
        g = torch.Generator().manual_seed(seed)
        self.weights = nn.ParameterList()
        self.biases = nn.ParameterList()
        for a, b in zip(widths[:-1], widths[1:]):
            bound = 1.0 / math.sqrt(a)
            self.weights.append(nn.Parameter((torch.rand(n_macros, a, b, generator=g) * 2 - 1) * bound))
            self.biases.append(nn.Parameter((torch.rand(n_macros, 1, b, generator=g) * 2 - 1) * bound))
        self.hidden = tuple(int(h) for h in hidden)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        last = len(self.weights) - 1
        for k, (w, b) in enumerate(zip(self.weights, self.biases)):
            x = torch.baddbmm(b, x, w)
            if k < last:
                x = torch.relu(x)
        return x

    def numpy_layers(self) -> list[tuple[np.ndarray, np.ndarray]]:
        """Copies of the layers as float32 numpy arrays (for fast small-batch acting)."""
        return [(w.detach().numpy().copy(), b.detach().numpy()[:, 0].copy()) for w, b in zip(self.weights, self.biases)]


def mixed_q(layers: list[tuple[np.ndarray, np.ndarray]], x: np.ndarray, macro: np.ndarray) -> np.ndarray:
    """Q [R, A] of rows x [R, X] under each row's macro [R], with numpy layers."""
    out = np.zeros((x.shape[0], layers[-1][0].shape[2]), np.float32)
    last = len(layers) - 1
    for m in np.unique(macro):
        rows = np.flatnonzero(macro == m)
        h = x[rows]
        for k, (w, b) in enumerate(layers):
            h = h @ w[m] + b[m]
            if k < last:
                np.maximum(h, 0.0, out=h)
        out[rows] = h
    return out


def masked_argmax(q: np.ndarray, mask: np.ndarray) -> np.ndarray:
    """argmax over the allowed actions of rows q [..., A] (mask [..., A], never all zero)."""
    return np.where(mask > 0, q, -np.inf).argmax(-1)


class Skills:
    """The frozen low level: `skills(cfg, state, macro, targets, x, low_mask) -> actions [E, n]`,
    the signature of `pipeline.hierarchy.runner.LowLevel`. `epsilon` > 0 (pretraining only) takes a
    uniform action inside the mask with that probability, drawn from `explore_rng`."""

    __name__ = "pretrained"

    def __init__(self, net: SkillNet, header: dict | None = None):
        self.net = net
        self.header = dict(header or {})
        self.layers = net.numpy_layers()

    def refresh(self) -> None:
        """Re-read the network's weights (the learner changed them)."""
        self.layers = self.net.numpy_layers()

    def q(self, x: np.ndarray, macro: np.ndarray) -> np.ndarray:
        """Q [..., A] of intrinsic observations x [..., X] under macros [...]."""
        lead = macro.shape
        return mixed_q(
            self.layers, x.reshape(-1, x.shape[-1]).astype(np.float32, copy=False), macro.reshape(-1)
        ).reshape(*lead, -1)

    def __call__(
        self,
        cfg: SwarmConfig,
        state: SwarmState,
        macro: np.ndarray,
        targets: Targets,
        intrinsic_obs: np.ndarray,
        low_mask: np.ndarray,
        epsilon: float = 0.0,
        explore_rng: np.random.Generator | None = None,
    ) -> np.ndarray:
        actions = masked_argmax(self.q(intrinsic_obs, np.asarray(macro, np.int64)), low_mask)
        if epsilon > 0:
            assert explore_rng is not None, "exploring (epsilon > 0) needs explore_rng"
            u = explore_rng.random(actions.shape)
            actions = np.where(u < epsilon, rng.kth_allowed(low_mask, explore_rng.random(actions.shape)), actions)
        return actions.astype(np.int64)


def random_low_level(salt: int = 0):
    """A low level uniform over each UAV's low-level mask (its macro's subset AND the action
    mask), drawn from the arena's counter-based stream (seed, arena, episode, step, agent)."""

    def low_level(cfg, state, macro, targets, intrinsic_obs, low_mask):
        n = low_mask.shape[1]
        u = rng.per_uav(state, n, rng.RANDOM_LOW_LEVEL + 100 * salt)
        return rng.kth_allowed(np.asarray(low_mask), u).astype(np.int64)

    low_level.__name__ = "random"
    return low_level


# ---- the file ------------------------------------------------------------------------------


def skills_header(**fields) -> dict:
    """The identifying part of a skills file's header, plus `fields` (JSON-able)."""
    return {
        "format": SKILLS_FORMAT,
        "macros": list(MACRO_NAMES),
        "actions": list(ACTION_NAMES),
        "features": list(INTRINSIC_FEATURES),
        "subsets": SUBSETS.tolist(),
        **fields,
    }


def save_skills(net: SkillNet, header: dict, path: str | os.PathLike) -> Path:
    """Write `skills.pt` atomically (module docstring)."""
    path = Path(path)
    ckpt.save(
        {
            "header": {**skills_header(), **header, "hidden": list(net.hidden)},
            "state": {k: v.detach().clone() for k, v in net.state_dict().items()},
        },
        path,
    )
    return path


def load_skills(path: str | os.PathLike) -> Skills:
    """Read and check a skills file; any problem raises `SkillsError` naming the file."""
    path = Path(path)
    if not path.is_file():
        raise SkillsError(f"skills file {path} does not exist (make one with `python -m pipeline pretrain`)")
    try:
        d = ckpt.load(path)
    except ckpt.CheckpointError as exc:
        raise SkillsError(f"skills file {path} is corrupt or truncated; pretrain again ({exc})") from exc
    if not isinstance(d, dict) or not isinstance(d.get("header"), dict) or not isinstance(d.get("state"), dict):
        raise SkillsError(f"skills file {path} is not a skills file (no header/state)")
    h = d["header"]
    expected = skills_header()
    for key in ("format", "macros", "actions", "features", "subsets"):
        if h.get(key) != expected[key]:
            raise SkillsError(
                f"skills file {path} was made for another {key} "
                f"({h.get(key)!r}, this version has {expected[key]!r}); pretrain again"
            )
    try:
        net = SkillNet(hidden=h["hidden"])
        net.load_state_dict(d["state"])
    except (KeyError, RuntimeError, TypeError) as exc:
        raise SkillsError(f"skills file {path} holds weights of the wrong shape ({exc})") from exc
    net.requires_grad_(False)
    return Skills(net, h)
