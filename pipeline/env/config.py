"""The scenario's numbers, with their units (DESIGN.md section 3; paper section 3.1, 5.1).

Values the paper does not give are marked [ours] and listed in docs/deviations.md.
Each field declares its physically meaningful range beside its default (`bounded(...)`, wide
enough for 1000 vs 1000 UAVs, arenas up to 2,000 km across, steps up to 10 s), checked on
construction with the cross-field rules below; a bad field raises `ConfigError` naming it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from pipeline.core.errors import ConfigError
from pipeline.core.fields import Config, bounded, check_fields, strict_init
from pipeline.env.registry import ENEMY_POLICIES, LOADABLE, is_enemy

# Primitive actions, in the order of DESIGN.md section 3.
NOOP, LEFT, RIGHT, ACCEL, DECEL, FIRE = range(6)
ACTION_NAMES = ("noop", "turn_left", "turn_right", "accelerate", "decelerate", "fire")
NUM_ACTIONS = len(ACTION_NAMES)

SCALES = (3, 5, 10)  # [paper] UAVs per team of the paper's three scenarios (Table 1)

STATE_MODES = ("agent_specific", "concat")


@strict_init
@dataclass(frozen=True)
class SwarmConfig(Config):
    """One red-vs-blue confrontation scenario. Every field is validated on construction."""

    n_per_team: int = bounded(3, ge=1, le=1000)
    """UAVs per team (the paper uses 3, 5 and 10)."""
    obstacles: bool = False
    """Place `n_obstacles` random discs in each episode (paper section 3.1.4)."""

    arena_half: float = bounded(4000.0, ge=100.0, le=1e6)
    """Arena is -arena_half < x, y < arena_half, m; positions are clipped into it."""
    dt: float = bounded(1.0, gt=0, le=10.0)
    """Time step, s."""
    phi_max_deg: float = bounded(30.0, ge=0, le=180.0)
    """Heading change of one turn action, deg."""
    speed_min: float = bounded(20.0, ge=0, le=1000.0)
    """Lowest speed, m/s."""
    speed_max: float = bounded(40.0, gt=0, le=1000.0)
    """Highest speed, m/s."""
    speed_init: float = bounded(30.0, ge=0, le=1000.0)
    """Speed at the start of an episode, m/s [ours]."""
    accel: float = bounded(5.0, ge=0, le=1000.0)
    """Acceleration of the accelerate/decelerate actions, m/s^2 (paper bound |a| < 5)."""

    attack_range: float = bounded(600.0, gt=0, le=1e6)
    """Attack sector radius R, m [ours]."""
    attack_angle_deg: float = bounded(60.0, gt=0, le=360.0)
    """Attack sector full angle beta, deg [ours]."""
    p_kill: float = bounded(0.5, ge=0, le=1.0)
    """Probability that a shot destroys its target [ours]."""
    ammo: int = bounded(10, ge=0, le=100_000)
    """Shots per UAV per episode [ours]."""
    detect_range: float = bounded(2000.0, gt=0, le=1e7)
    """Local observations hold only UAVs within this distance, m [ours]."""
    observe_nearest: int = bounded(19, ge=1, le=10_000, omit_default=True)
    """Other-UAV slots of an observation and of the critic's state: every other UAV while
    there are at most this many (the paper's scales, up to 10 vs 10), else the nearest this
    many [ours, DESIGN.md section 10], so a large swarm keeps a fixed width."""

    x_min: float = bounded(-1500.0, ge=-1e6, le=1e6)
    """x of the red start line, m [ours]."""
    x_max: float = bounded(1500.0, ge=-1e6, le=1e6)
    """x of the blue start line, m [ours]."""
    dy: float = bounded(200.0, ge=0, le=1e6)
    """Spacing of the start lines, m [ours]; each line is centred on y = 0."""
    line_size: int = bounded(20, ge=1, le=1000, omit_default=True)
    """UAVs per start line [ours]: a larger team starts in ranks of this many, `rank_gap` apart
    behind each other (the paper's teams, up to 10, start in one line)."""
    rank_gap: float = bounded(200.0, ge=0, le=1e6, omit_default=True)
    """Distance between the ranks of a team larger than `line_size`, m [ours]."""
    jitter_pos: float = bounded(50.0, ge=0, le=1e5)
    """Standard deviation of the start position jitter, m [ours]; truncated at 3 sigma."""
    jitter_heading_deg: float = bounded(10.0, ge=0, le=180.0)
    """Start heading jitter, uniform in +-this, deg [ours]."""

    n_obstacles: int = bounded(2, ge=0, le=100)
    """Obstacle discs per episode when `obstacles` is on (paper: two)."""
    obstacle_radius: float = bounded(300.0, gt=0, le=1e6)
    """Obstacle radius R_o, m [ours]."""
    uav_radius: float = bounded(10.0, ge=0, le=1000.0)
    """UAV radius R_u, m [ours]; a UAV crashes when closer than R_o + R_u to a centre."""
    obstacle_x_margin: float = bounded(600.0, ge=0, le=1e6)
    """Obstacle centres keep this far from either start line in x, m [ours]: with the 3-sigma
    jitter no UAV starts closer than 140 m to a crash."""
    obstacle_y_half: float = bounded(2000.0, ge=0, le=1e6)
    """Obstacle centres are drawn with |y| <= this, m [ours]."""

    max_steps: int = bounded(200, ge=1, le=100_000)
    """Episode length limit T, steps [ours]."""
    reward_kill: float = bounded(1.0, ge=-1e6, le=1e6)
    """Reward to the shooter per kill (paper section 5.1)."""
    reward_death: float = bounded(-1.0, ge=-1e6, le=1e6)
    """Reward to a UAV when it is destroyed, by a shot or a crash (paper section 5.1)."""
    reward_win: float = bounded(3.0, ge=-1e6, le=1e6)
    """Bonus to every red member when red wins (paper section 5.1)."""

    enemy: str = "heuristic"
    """Name of the blue team's policy in `pipeline.env.policies.ENEMY_POLICIES`, or
    `policy:<sha256>`, a published learned policy flying blue (`pipeline.zoo`)."""
    enemy_turn_threshold_deg: float = bounded(15.0, ge=0, le=180.0)
    """The heuristic turns only when its bearing error exceeds this, deg [ours]."""
    enemy_lookahead_steps: int = bounded(3, ge=0, le=10_000)
    """The heuristic turns left when its course would hit an obstacle within this many steps [ours]."""

    state_mode: str = bounded("agent_specific", choices=STATE_MODES)
    """Critic input: "agent_specific" global state (paper section 4.5) or "concat" of local observations."""

    def __post_init__(self) -> None:
        check_fields(self)  # types and the bounds declared beside each field (numpy scalars as numbers)
        if not self.speed_min < self.speed_max:
            raise ConfigError(
                f"SwarmConfig speed range is empty: speed_min={self.speed_min} >= speed_max={self.speed_max}"
            )
        if not self.speed_min <= self.speed_init <= self.speed_max:
            raise ConfigError(f"SwarmConfig.speed_init={self.speed_init} is outside [speed_min, speed_max]")
        half_line = (min(self.n_per_team, self.line_size) - 1) * self.dy / 2
        depth = self.ranks_behind * self.rank_gap
        for name in ("x_min", "x_max"):
            if abs(getattr(self, name)) + depth >= self.arena_half:
                raise ConfigError(
                    f"SwarmConfig.{name}={getattr(self, name)} lies outside the arena (arena_half={self.arena_half})"
                    + (f" with its {self.ranks_behind} ranks {self.rank_gap} m behind" if depth else "")
                )
        if half_line >= self.arena_half:
            raise ConfigError("SwarmConfig.dy: the start line does not fit in the arena")
        if not isinstance(self.enemy, str) or not is_enemy(self.enemy):
            raise ConfigError(
                f"SwarmConfig.enemy={self.enemy!r} is not a registered enemy policy; "
                f"registered: {sorted(ENEMY_POLICIES)}, or {' or '.join(f'{p}:<ref>' for p in LOADABLE)} "
                "(a published policy by the SHA-256 of its file)"
            )
        if self.obstacles and self.x_min + self.obstacle_x_margin > self.x_max - self.obstacle_x_margin:
            raise ConfigError("SwarmConfig.obstacle_x_margin leaves no room between the start lines")

    # ---- derived quantities -----------------------------------------------------------
    @property
    def n_agents(self) -> int:
        """Both teams together, red first."""
        return 2 * self.n_per_team

    @property
    def ranks_behind(self) -> int:
        """Start ranks behind the first (0 for a team of at most `line_size`)."""
        return (self.n_per_team - 1) // self.line_size

    @property
    def other_slots(self) -> int:
        """Other-UAV slots of an observation (`observe_nearest`)."""
        return min(self.n_agents - 1, self.observe_nearest)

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
