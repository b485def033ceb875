"""The scenario's numbers, with their units (DESIGN.md section 3; paper section 3.1, 5.1).

Values the paper does not give are marked [ours] and listed in the README's deviations table.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
from dataclasses import dataclass, fields
from typing import Any, Mapping

# Primitive actions, in the order of DESIGN.md section 3.
NOOP, LEFT, RIGHT, ACCEL, DECEL, FIRE = range(6)
ACTION_NAMES = ("noop", "turn_left", "turn_right", "accelerate", "decelerate", "fire")
NUM_ACTIONS = len(ACTION_NAMES)

STATE_MODES = ("agent_specific", "concat")


@dataclass(frozen=True)
class SwarmConfig:
    """One red-vs-blue confrontation scenario. Every field is validated on construction."""

    n_per_team: int = 3
    """UAVs per team (the paper uses 3, 5 and 10)."""
    obstacles: bool = False
    """Place `n_obstacles` random discs in each episode (paper section 3.1.4)."""

    arena_half: float = 4000.0
    """Arena is -arena_half < x, y < arena_half, m; positions are clipped into it."""
    dt: float = 1.0
    """Time step, s."""
    phi_max_deg: float = 30.0
    """Heading change of one turn action, deg."""
    speed_min: float = 20.0
    """Lowest speed, m/s."""
    speed_max: float = 40.0
    """Highest speed, m/s."""
    speed_init: float = 30.0
    """Speed at the start of an episode, m/s [ours]."""
    accel: float = 5.0
    """Acceleration of the accelerate/decelerate actions, m/s^2 (paper bound |a| < 5)."""

    attack_range: float = 600.0
    """Attack sector radius R, m [ours]."""
    attack_angle_deg: float = 60.0
    """Attack sector full angle beta, deg [ours]."""
    p_kill: float = 0.5
    """Probability that a shot destroys its target [ours]."""
    ammo: int = 10
    """Shots per UAV per episode [ours]."""
    detect_range: float = 2000.0
    """Local observations hold only UAVs within this distance, m [ours]."""

    x_min: float = -1500.0
    """x of the red start line, m [ours]."""
    x_max: float = 1500.0
    """x of the blue start line, m [ours]."""
    dy: float = 200.0
    """Spacing of the start lines, m [ours]; each line is centred on y = 0."""
    jitter_pos: float = 50.0
    """Standard deviation of the start position jitter, m [ours]; truncated at 3 sigma."""
    jitter_heading_deg: float = 10.0
    """Start heading jitter, uniform in +-this, deg [ours]."""

    n_obstacles: int = 2
    """Obstacle discs per episode when `obstacles` is on (paper: two)."""
    obstacle_radius: float = 300.0
    """Obstacle radius R_o, m [ours]."""
    uav_radius: float = 10.0
    """UAV radius R_u, m [ours]; a UAV crashes when closer than R_o + R_u to a centre."""
    obstacle_x_margin: float = 600.0
    """Obstacle centres keep this far from either start line in x, m [ours]: with the 3-sigma
    jitter no UAV starts closer than 140 m to a crash."""
    obstacle_y_half: float = 2000.0
    """Obstacle centres are drawn with |y| <= this, m [ours]."""

    max_steps: int = 200
    """Episode length limit T, steps [ours]."""
    reward_kill: float = 1.0
    """Reward to the shooter per kill (paper section 5.1)."""
    reward_death: float = -1.0
    """Reward to a UAV when it is destroyed, by a shot or a crash (paper section 5.1)."""
    reward_win: float = 3.0
    """Bonus to every red member when red wins (paper section 5.1)."""

    enemy: str = "heuristic"
    """Name of the blue team's policy in `pipeline.env.policies.ENEMY_POLICIES`."""
    enemy_turn_threshold_deg: float = 15.0
    """The heuristic turns only when its bearing error exceeds this, deg [ours]."""
    enemy_lookahead_steps: int = 3
    """The heuristic turns left when its course would hit an obstacle within this many steps [ours]."""

    state_mode: str = "agent_specific"
    """Critic input: "agent_specific" global state (paper section 4.5) or "concat" of local observations."""

    def __post_init__(self) -> None:
        # numpy scalars (from np.arange, pandas, ...) become Python numbers, so that configs
        # compare, hash and serialise the same whatever built them.
        for f in fields(self):
            value = getattr(self, f.name)
            if isinstance(value, np.generic):
                object.__setattr__(self, f.name, value.item())
        _check_int(self, "n_per_team", lo=1)
        _check_int(self, "ammo", lo=0)
        _check_int(self, "n_obstacles", lo=0)
        _check_int(self, "max_steps", lo=1)
        _check_int(self, "enemy_lookahead_steps", lo=0)
        for name in ("arena_half", "dt", "detect_range", "attack_range", "obstacle_radius"):
            _check_num(self, name, positive=True)
        for name in ("phi_max_deg", "attack_angle_deg", "speed_min", "accel", "jitter_pos",
                     "jitter_heading_deg", "uav_radius", "obstacle_x_margin", "obstacle_y_half",
                     "enemy_turn_threshold_deg"):
            _check_num(self, name, positive=False)
        for name in ("speed_max", "speed_init", "x_min", "x_max", "dy", "reward_kill",
                     "reward_death", "reward_win"):
            _check_num(self, name, positive=None)
        if not isinstance(self.obstacles, bool):
            raise ValueError(f"SwarmConfig.obstacles must be a bool, got {self.obstacles!r}")
        if not self.speed_min < self.speed_max:
            raise ValueError(
                f"SwarmConfig speed range is empty: speed_min={self.speed_min} >= speed_max={self.speed_max}")
        if not self.speed_min <= self.speed_init <= self.speed_max:
            raise ValueError(
                f"SwarmConfig.speed_init={self.speed_init} is outside [speed_min, speed_max]")
        if not 0.0 <= self.p_kill <= 1.0:
            raise ValueError(f"SwarmConfig.p_kill must be in [0, 1], got {self.p_kill}")
        if not 0.0 < self.attack_angle_deg <= 360.0:
            raise ValueError(f"SwarmConfig.attack_angle_deg must be in (0, 360], got {self.attack_angle_deg}")
        half_line = (self.n_per_team - 1) * self.dy / 2
        for name in ("x_min", "x_max"):
            if abs(getattr(self, name)) >= self.arena_half:
                raise ValueError(f"SwarmConfig.{name} lies outside the arena")
        if half_line >= self.arena_half:
            raise ValueError("SwarmConfig.dy: the start line does not fit in the arena")
        if self.state_mode not in STATE_MODES:
            raise ValueError(f"SwarmConfig.state_mode must be one of {STATE_MODES}, got {self.state_mode!r}")
        from .policies import ENEMY_POLICIES  # the registry imports this module

        if not isinstance(self.enemy, str) or self.enemy not in ENEMY_POLICIES:
            raise ValueError(f"SwarmConfig.enemy={self.enemy!r} is not a registered enemy policy; "
                             f"registered: {sorted(ENEMY_POLICIES)}")
        if self.obstacles and self.x_min + self.obstacle_x_margin > self.x_max - self.obstacle_x_margin:
            raise ValueError("SwarmConfig.obstacle_x_margin leaves no room between the start lines")

    # ---- derived quantities -----------------------------------------------------------
    @property
    def n_agents(self) -> int:
        """Both teams together, red first."""
        return 2 * self.n_per_team

    @property
    def phi_max(self) -> float:
        return math.radians(self.phi_max_deg)

    @property
    def half_beta(self) -> float:
        return math.radians(self.attack_angle_deg) / 2

    @property
    def obstacle_slots(self) -> int:
        """Obstacle rows in observations and snapshots: fixed per config, zero when disabled."""
        return self.n_obstacles if self.obstacles else 0

    # ---- construction from untyped input ----------------------------------------------
    @classmethod
    def from_dict(cls, values: Mapping[str, Any]) -> "SwarmConfig":
        """Build from a mapping, naming any key that is not a field."""
        known = {f.name for f in fields(cls)}
        unknown = sorted(set(values) - known)
        if unknown:
            raise ValueError(f"unknown SwarmConfig field(s): {', '.join(unknown)}")
        return cls(**values)

    def replace(self, **changes: Any) -> "SwarmConfig":
        return self.from_dict({**dataclasses.asdict(self), **changes})

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)


def _check_int(cfg: SwarmConfig, name: str, lo: int) -> None:
    value = getattr(cfg, name)
    if isinstance(value, bool) or not isinstance(value, int):
        raise ValueError(f"SwarmConfig.{name} must be an integer, got {value!r}")
    if value < lo:
        raise ValueError(f"SwarmConfig.{name} must be >= {lo}, got {value}")


def _check_num(cfg: SwarmConfig, name: str, positive: bool | None) -> None:
    """positive=True: > 0; False: >= 0; None: any finite number."""
    value = getattr(cfg, name)
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise ValueError(f"SwarmConfig.{name} must be a finite number, got {value!r}")
    if positive is True and value <= 0:
        raise ValueError(f"SwarmConfig.{name} must be > 0, got {value}")
    if positive is False and value < 0:
        raise ValueError(f"SwarmConfig.{name} must be >= 0, got {value}")
