"""Counter-based random numbers: one seeded stream per arena, with no loop over arenas.

A draw is a hash of (seed, arena, episode, step, slot, purpose). Arena e's k-th episode is
therefore the same whatever the number of arenas stepped beside it, and a batch of draws is
one vectorised expression. The hash is SplitMix64's finaliser, applied to a key mixed with
odd 64-bit constants.
"""

from __future__ import annotations

import numpy as np

# Purposes of a draw; each gets its own stream.
JITTER_X, JITTER_Y, JITTER_HEADING, OBSTACLE_X, OBSTACLE_Y, SHOT = range(1, 7)
TEAM_POLICY = 10  # + side: scripted random team policies

_M1 = np.uint64(0xBF58476D1CE4E5B9)
_M2 = np.uint64(0x94D049BB133111EB)
_GOLDEN = np.uint64(0x9E3779B97F4A7C15)
_KEY_MULT = tuple(np.uint64(c) for c in (
    0xD6E8FEB86659FD93, 0xA0761D6478BD642F, 0xE7037ED1A0B428DB,
    0x8EBC6AF09C88C6E3, 0x589965CC75374CC3, 0x1D8E4E27C47D124F))


def _mix(x: np.ndarray) -> np.ndarray:
    x = x + _GOLDEN
    x = (x ^ (x >> np.uint64(30))) * _M1
    x = (x ^ (x >> np.uint64(27))) * _M2
    return x ^ (x >> np.uint64(31))


def uniform(seed: int, arena, episode, step, slot, purpose: int) -> np.ndarray:
    """Uniform draws in [0, 1), broadcast over the array arguments."""
    parts = np.broadcast_arrays(
        np.uint64(seed & 0xFFFFFFFFFFFFFFFF), np.asarray(arena, np.uint64), np.asarray(episode, np.uint64),
        np.asarray(step, np.uint64), np.asarray(slot, np.uint64), np.uint64(purpose))
    key = np.zeros(parts[0].shape, np.uint64)
    with np.errstate(over="ignore"):
        for part, mult in zip(parts, _KEY_MULT):
            key = _mix(key ^ (part * mult))
    return (key >> np.uint64(11)).astype(np.float64) * (1.0 / (1 << 53))


def normal(seed: int, arena, episode, step, slot, purpose: int) -> np.ndarray:
    """Standard normal draws (Box-Muller over two independent uniform streams)."""
    u1 = 1.0 - uniform(seed, arena, episode, step, slot, purpose)  # (0, 1], log is finite
    u2 = uniform(seed, arena, episode, step, slot, purpose + 1000)
    return np.sqrt(-2.0 * np.log(u1)) * np.cos(2.0 * np.pi * u2)
