"""Counter-based random numbers: one seeded stream per arena, with no loop over arenas.

A draw is a hash of (seed, arena, episode, step, slot, purpose). Arena e's k-th episode is
therefore the same whatever the number of arenas stepped beside it, and a batch of draws is
one vectorised expression. The hash is SplitMix64's finaliser, applied to a key mixed with
odd 64-bit constants.

Every fixed seed and every purpose of the project is defined here, once (the seed table
below), so that no two uses share a stream by accident.
"""

from __future__ import annotations

import numpy as np

# ---- the seed table [ours] ---------------------------------------------------------------
# A simulator seed names a stream; arena e's k-th episode is a function of (seed, e, k). Two
# uses share episodes only if they share a seed, so each use has its own seeds:
#
#   training simulators       TRAIN_SEED_STRIDE * seed + 1      1, 1001, 2001, ...
#   pretraining simulators    PRETRAIN_SEED_STRIDE * seed + 2   2, 1002, 2002, ...
#   evaluation episodes       EVAL_SEED_BASE + n_per_team       10_003, 10_005, 10_010
#   calibration tables        CALIBRATION_SEED                  20_000
#   skill-quality episodes    SKILL_EVAL_SEED_BASE + n_per_team 30_003, 30_005, 30_010
#   cross-play episodes       CROSSPLAY_SEED_BASE + n_per_team  50_003, 50_005, 50_010
#
# For run seeds 0..9 the training and pretraining seeds stay below 10_000, so no run trains
# on the episodes it is evaluated on, nor on those of the calibration tables.
# The + 1 and + 2 keep a run seed's training and pretraining streams apart.

TRAIN_SEED_STRIDE = 1000
PRETRAIN_SEED_STRIDE = 1000
EVAL_SEED_BASE = 10_000
CALIBRATION_SEED = 20_000
SKILL_EVAL_SEED_BASE = 30_000
CROSSPLAY_SEED_BASE = 50_000


def train_sim_seed(seed: int) -> int:
    """The training simulator's seed of run seed `seed`."""
    return TRAIN_SEED_STRIDE * seed + 1


def pretrain_sim_seed(seed: int) -> int:
    """The pretraining simulator's seed of run seed `seed`."""
    return PRETRAIN_SEED_STRIDE * seed + 2


def crossplay_seed(cfg) -> int:
    """The fixed seed of a scale's cross-play episodes (policies against the opponent panel),
    disjoint from training's, evaluation's and the skills' episodes."""
    return CROSSPLAY_SEED_BASE + cfg.n_per_team


MIRROR_SEED_OFFSET = 1 << 40
"""Added to a state's seed when it is seen from blue (`pipeline.env.mirror`): red-side code
flying blue draws from streams no red-side code flying red shares (run seeds stay far below)."""


def mirrored_seed(seed: int) -> int:
    """The seed of a state mirrored to the blue side (and back: the offset is an xor)."""
    return seed ^ MIRROR_SEED_OFFSET


def eval_seed(cfg) -> int:
    """The fixed seed of a scale's evaluation episodes (`cfg`: a SwarmConfig): every run of a
    scale, whatever its own seed, is evaluated on the same episodes."""
    return EVAL_SEED_BASE + cfg.n_per_team


def skill_eval_seed(cfg) -> int:
    """The fixed seed of a scale's skill-quality episodes, disjoint from evaluation's."""
    return SKILL_EVAL_SEED_BASE + cfg.n_per_team


# Purposes of a draw: within a seed, each gets its own stream. `normal` also draws from
# purpose + 1000, so the purposes it is given stay below 1000; the hierarchy's random
# policies add 100 * salt, so their bases stay 10 apart below 100.
JITTER_X, JITTER_Y, JITTER_HEADING, OBSTACLE_X, OBSTACLE_Y, SHOT = range(1, 7)  # the simulator
TEAM_POLICY = 10  # + side (0 red, 1 blue): scripted random team policies
MACRO_POLICY = 40  # + 100 * salt: the random macro policy (hierarchy.references)
RANDOM_LOW_LEVEL = 50  # + 100 * salt: the random low level (hierarchy.skills)
OPPONENT = 60  # which member of a population flies an arena's episode (env.population)
LEAGUE = 70  # league: the scripted mix or a snapshot, and which snapshot (training.league)

_M1 = np.uint64(0xBF58476D1CE4E5B9)
_M2 = np.uint64(0x94D049BB133111EB)
_GOLDEN = np.uint64(0x9E3779B97F4A7C15)
_KEY_MULT = tuple(
    np.uint64(c)
    for c in (
        0xD6E8FEB86659FD93,
        0xA0761D6478BD642F,
        0xE7037ED1A0B428DB,
        0x8EBC6AF09C88C6E3,
        0x589965CC75374CC3,
        0x1D8E4E27C47D124F,
    )
)


def _mix(x: np.ndarray) -> np.ndarray:
    x = x + _GOLDEN
    x = (x ^ (x >> np.uint64(30))) * _M1
    x = (x ^ (x >> np.uint64(27))) * _M2
    return x ^ (x >> np.uint64(31))


def uniform(seed: int, arena, episode, step, slot, purpose: int) -> np.ndarray:
    """Uniform draws in [0, 1), broadcast over the array arguments."""
    parts = np.broadcast_arrays(
        np.uint64(seed & 0xFFFFFFFFFFFFFFFF),
        np.asarray(arena, np.uint64),
        np.asarray(episode, np.uint64),
        np.asarray(step, np.uint64),
        np.asarray(slot, np.uint64),
        np.uint64(purpose),
    )
    key = np.zeros(parts[0].shape, np.uint64)
    with np.errstate(over="ignore"):
        for part, mult in zip(parts, _KEY_MULT):
            key = _mix(key ^ (part * mult))
    return (key >> np.uint64(11)).astype(np.float64) * (1.0 / (1 << 53))


def per_uav(state, count: int, purpose: int) -> np.ndarray:
    """One uniform draw per arena and UAV slot [E, count] at `state`'s (episode, step): the
    stream of a scripted or random policy acting in that state."""
    return uniform(
        state.seed, state.arena[:, None], state.episode[:, None], state.t[:, None], np.arange(count)[None, :], purpose
    )


def kth_allowed(mask: np.ndarray, u: np.ndarray) -> np.ndarray:
    """A uniform pick among the allowed choices of each row of `mask` [..., A]: the k-th allowed
    one with k = floor(u * count), for uniform draws `u` [...]."""
    count = mask.sum(-1)
    pick = np.minimum((u * count).astype(np.int64), count - 1)
    return np.argmax(np.cumsum(mask, axis=-1) > pick[..., None], axis=-1)


def normal(seed: int, arena, episode, step, slot, purpose: int) -> np.ndarray:
    """Standard normal draws (Box-Muller over two independent uniform streams)."""
    u1 = 1.0 - uniform(seed, arena, episode, step, slot, purpose)  # (0, 1], log is finite
    u2 = uniform(seed, arena, episode, step, slot, purpose + 1000)
    return np.sqrt(-2.0 * np.log(u1)) * np.cos(2.0 * np.pi * u2)
