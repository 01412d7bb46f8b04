"""Scenario configuration: one frozen, validated dataclass holding every docs/environment.md#scenario-defaults value.

Every field has a one-line docstring (the comment under it), a default from ``docs/environment.md`` and a
validation rule. :func:`UAVConfig.from_dict` builds a config from user input (``--env key=value``
overrides, ``config.json``) and rejects unknown keys with a :class:`ValueError` naming them.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields
from typing import Any, Mapping

OBS_MODES = ("extended", "paper")


def _tuple_of_floats(values: Any, name: str) -> tuple[float, ...]:
    try:
        out = tuple(float(v) for v in values)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{name} must be a sequence of numbers, got {values!r}") from exc
    return out


@dataclass(frozen=True)
class UAVConfig:
    """Every scenario value of docs/environment.md#scenario-defaults (and the flow-field, reward and observation knobs of the sections after it)."""

    # --- teams and arena (docs/environment.md#scenario-defaults) ---
    n_per_team: int = 4
    """Drones per team; agent ids are ``red_0..red_{n-1}`` and ``blue_0..blue_{n-1}``."""
    arena_x: float = 8.0
    """Arena length in metres along x (the axis the teams cross); x in [0, arena_x]."""
    arena_y: float = 6.0
    """Arena width in metres along y; y in [0, arena_y]."""
    z_min: float = 0.2
    """Lowest flight height in metres."""
    z_max: float = 2.0
    """Highest flight height in metres."""
    red_start_x: float = 1.0
    """x of the red start line; blue starts at the mirror image ``arena_x - red_start_x``."""
    start_y: tuple[float, ...] = ()
    """y of each drone's start (drone k of both teams); empty = ``n_per_team`` lines 1 m apart centred in the arena."""
    start_z: float = 0.5
    """Start (and target) height in metres."""

    # --- drones (docs/environment.md#scenario-defaults) ---
    drone_radius: float = 0.1
    """Drone sphere radius rho_u in metres."""
    speed: float = 0.2
    """Constant drone speed C in m/s."""
    detect_radius: float = 0.4
    """Detection range R_u in metres."""
    detect_angle_deg: float = 60.0
    """Full angle chi_u of the detection cone in degrees, in (0, 360]; the half-angle is chi_u / 2."""
    blood: int = 3
    """Hit points per drone; a hit removes one, at zero the drone is destroyed."""
    p_hit: float = 0.3
    """Probability that one detection (attack) in one step hits, in [0, 1]."""

    # --- obstacles (docs/environment.md#scenario-defaults) ---
    obstacle_radius: float = 0.4
    """Cylinder radius rho_o in metres."""
    obstacle_height: float = 1.0
    """Cylinder height H in metres (standing on z = 0)."""
    obstacle_x: tuple[float, ...] = (4.0, 4.0, 4.0)
    """x of each cylinder's centre; one entry per cylinder (may be empty for no obstacles)."""
    obstacle_y: tuple[float, ...] = (1.5, 3.0, 4.5)
    """y of each cylinder's centre at t = 0."""
    obstacle_amplitude: float = 0.5
    """Amplitude A in metres of the in-phase motion y(t) = y0 + A sin(omega t)."""
    obstacle_max_speed: float = 0.05
    """Peak obstacle speed v_max in m/s (omega = v_max / A); 0 gives static cylinders."""

    # --- time and constraints (docs/environment.md#scenario-defaults) ---
    dt: float = 0.1
    """Time step in seconds."""
    max_yaw_step_deg: float = 15.0
    """Largest heading change per step in the horizontal plane, in degrees."""
    max_pitch_deg: float = 30.0
    """Largest absolute pitch angle, in degrees."""
    max_path_length: float = 12.0
    """Largest total flown length L_max per drone in metres; a drone that reaches it stops (done)."""
    complete_distance: float = 0.15
    """Mission-complete distance d_com in metres."""
    max_steps: int = 5000
    """Steps before the episode is truncated."""

    # --- flow field (docs/environment.md#flow-field) ---
    rho0: float = 2.5
    """Repulsion weight scale rho_0."""
    sigma0: float = 0.5
    """Tangential weight scale sigma_0."""
    saturation: float = 0.1
    """Saturation threshold of tau (varsigma bar), > 0 (0.1, not the paper's 0.01: docs/design.md#environment)."""
    stall_ratio: float = 0.25
    """Below this ||ū|| / C the drone slows in proportion: it stalls at the flow's head-on saddle point."""
    cylinder_z_exponent: int = 4
    """Exponent r of the cylinder's z term in Gamma (p = q = 1); must be > 1."""
    safety_margin: float = 0.02
    """Extra radius added to rho_o + rho_u for the flow field's grown cylinder, in metres."""
    moving_obstacle_flow: bool = True
    """Use the moving-obstacle flow (u - v_k) + v_k of docs/environment.md#flow-field."""

    # --- rewards (docs/environment.md#rewards) ---
    k_collision: float = 1.0
    """Collision penalty gain k_c."""
    k_distance: float = 1.0
    """Weight of the remaining-distance term r_e (1 = docs/environment.md#rewards; 0 leaves the engagement terms alone)."""
    r_detect: float = 0.05
    """Reward per detected enemy per step."""
    r_hit: float = 1.0
    """Reward per successful hit."""
    enemy_attack_weight: float = 1.0
    """lambda: weight of the enemy's attack reward subtracted from a team's reward."""

    # --- observations (docs/environment.md#observations) ---
    obs_mode: str = "extended"
    """``"extended"`` (default, 31 numbers) or ``"paper"`` (the paper's 9 numbers plus the alive and done
    flags: 11)."""

    def __post_init__(self) -> None:
        for f in fields(self):
            value = getattr(self, f.name)
            if f.type == "float" and not isinstance(value, float):
                if isinstance(value, bool) or not isinstance(value, (int, float)):
                    raise ValueError(f"UAVConfig.{f.name}={value!r}: must be a number")
                object.__setattr__(self, f.name, float(value))
        for name in ("start_y", "obstacle_x", "obstacle_y"):
            object.__setattr__(self, name, _tuple_of_floats(getattr(self, name), name))
        if not self.start_y:
            n = self.n_per_team if isinstance(self.n_per_team, int) else 0
            centre = self.arena_y / 2.0
            ys = tuple(centre + (k - (n - 1) / 2.0) for k in range(max(n, 0)))
            object.__setattr__(self, "start_y", ys)
        self._validate()

    # ------------------------------------------------------------------ validation
    def _validate(self) -> None:
        def fail(name: str, why: str) -> None:
            raise ValueError(f"UAVConfig.{name}={getattr(self, name)!r}: {why}")

        if not isinstance(self.n_per_team, int) or isinstance(self.n_per_team, bool) or self.n_per_team < 1:
            fail("n_per_team", "must be an integer >= 1")
        for name in ("max_steps", "blood"):
            value = getattr(self, name)
            if not isinstance(value, int) or isinstance(value, bool) or value < 1:
                fail(name, "must be an integer >= 1")
        for f in fields(self):
            value = getattr(self, f.name)
            if isinstance(value, float) and not math.isfinite(value):
                fail(f.name, "must be finite")
        positive = (
            "arena_x", "arena_y", "drone_radius", "speed", "detect_radius", "obstacle_radius",
            "obstacle_height", "dt", "max_path_length", "complete_distance", "rho0", "sigma0",
            "saturation", "max_pitch_deg", "max_yaw_step_deg",
        )
        for name in positive:
            if not getattr(self, name) > 0:
                fail(name, "must be > 0")
        non_negative = ("stall_ratio", "obstacle_amplitude", "obstacle_max_speed", "safety_margin", "k_collision", "k_distance",
                        "r_detect", "r_hit", "enemy_attack_weight")
        for name in non_negative:
            if not getattr(self, name) >= 0:
                fail(name, "must be >= 0")
        if self.obstacle_max_speed > 0 and self.obstacle_amplitude == 0:
            fail("obstacle_amplitude", "must be > 0 when obstacle_max_speed > 0")
        if not 0.0 < self.detect_angle_deg <= 360.0:
            fail("detect_angle_deg", "must be in (0, 360]")
        if not 0.0 <= self.p_hit <= 1.0:
            fail("p_hit", "must be in [0, 1]")
        if not self.z_min < self.z_max:
            fail("z_min", f"must be < z_max={self.z_max}")
        if not self.z_min >= 0:
            fail("z_min", "must be >= 0")
        if not self.z_min <= self.start_z <= self.z_max:
            fail("start_z", f"must be within [z_min, z_max] = [{self.z_min}, {self.z_max}]")
        if not 0.0 < self.red_start_x < self.arena_x / 2.0:
            fail("red_start_x", f"must be in (0, arena_x / 2) = (0, {self.arena_x / 2})")
        if len(self.start_y) != self.n_per_team:
            fail("start_y", f"needs one entry per drone (n_per_team={self.n_per_team})")
        if any(not 0.0 <= y <= self.arena_y for y in self.start_y):
            fail("start_y", f"entries must lie within [0, arena_y={self.arena_y}]")
        if len(self.obstacle_x) != len(self.obstacle_y):
            fail("obstacle_y", f"needs as many entries as obstacle_x ({len(self.obstacle_x)})")
        if any(not 0.0 <= x <= self.arena_x for x in self.obstacle_x):
            fail("obstacle_x", f"entries must lie within [0, arena_x={self.arena_x}]")
        if any(not 0.0 <= y <= self.arena_y for y in self.obstacle_y):
            fail("obstacle_y", f"entries must lie within [0, arena_y={self.arena_y}]")
        if not isinstance(self.cylinder_z_exponent, int) or self.cylinder_z_exponent < 2:
            fail("cylinder_z_exponent", "must be an integer > 1")
        if self.max_pitch_deg >= 90.0:
            fail("max_pitch_deg", "must be < 90")
        if self.max_yaw_step_deg > 180.0:
            fail("max_yaw_step_deg", "must be <= 180")
        if self.obs_mode not in OBS_MODES:
            fail("obs_mode", f"must be one of {OBS_MODES}")

    # ------------------------------------------------------------------ derived values
    @property
    def n_agents(self) -> int:
        """Drones in the arena (both teams)."""
        return 2 * self.n_per_team

    @property
    def n_obstacles(self) -> int:
        """Number of cylinders."""
        return len(self.obstacle_x)

    @property
    def step_length(self) -> float:
        """Distance C * dt flown in one unconstrained step (L_min of docs/environment.md#scenario-defaults)."""
        return self.speed * self.dt

    @property
    def flow_radius(self) -> float:
        """Radius of the grown cylinder the flow field keeps the drone's centre out of."""
        return self.obstacle_radius + self.drone_radius + self.safety_margin

    @property
    def obstacle_omega(self) -> float:
        """Angular frequency omega = v_max / A of the obstacle motion (0 when static)."""
        if self.obstacle_max_speed == 0.0:
            return 0.0
        return self.obstacle_max_speed / self.obstacle_amplitude

    # ------------------------------------------------------------------ (de)serialisation
    @classmethod
    def field_names(cls) -> tuple[str, ...]:
        """Names a user may set."""
        return tuple(f.name for f in fields(cls) if f.init)

    @classmethod
    def from_dict(cls, values: Mapping[str, Any] | None = None, **overrides: Any) -> "UAVConfig":
        """Build a config from a mapping plus keyword overrides; unknown keys raise ValueError."""
        merged = dict(values or {})
        merged.update(overrides)
        unknown = sorted(set(merged) - set(cls.field_names()))
        if unknown:
            raise ValueError(f"unknown UAVConfig field(s): {', '.join(unknown)}; "
                             f"valid fields: {', '.join(cls.field_names())}")
        return cls(**merged)

    def replace(self, **changes: Any) -> "UAVConfig":
        """A copy with ``changes`` applied (validated; unknown keys raise ValueError)."""
        return self.from_dict(self.to_dict(), **changes)

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready dict of every user-settable field."""
        out = {}
        for name in self.field_names():
            value = getattr(self, name)
            out[name] = list(value) if isinstance(value, tuple) else value
        return out


def parse_env_overrides(pairs: list[str] | tuple[str, ...]) -> dict[str, Any]:
    """Parse ``key=value`` strings (the ``--env`` flag) into typed UAVConfig overrides.

    Values are converted to the field's type (int, float, bool, str, or comma-separated tuple of floats).

    :raises ValueError: on a malformed pair, an unknown key or a value of the wrong type.
    """
    types = {f.name: f.type for f in fields(UAVConfig) if f.init}
    defaults = UAVConfig()
    out: dict[str, Any] = {}
    for pair in pairs:
        if "=" not in pair:
            raise ValueError(f"--env expects key=value, got {pair!r}")
        key, raw = (s.strip() for s in pair.split("=", 1))
        if key not in types:
            raise ValueError(f"unknown env key {key!r}; valid keys: {', '.join(types)}")
        default = getattr(defaults, key)
        try:
            if isinstance(default, bool):
                if raw.lower() not in ("true", "false", "1", "0"):
                    raise ValueError(raw)
                value: Any = raw.lower() in ("true", "1")
            elif isinstance(default, int):
                value = int(raw)
            elif isinstance(default, float):
                value = float(raw)
            elif isinstance(default, tuple):
                value = tuple(float(v) for v in raw.split(",") if v.strip())
            else:
                value = raw
        except ValueError as exc:
            raise ValueError(f"--env {key}: cannot parse {raw!r} as {type(default).__name__}") from exc
        out[key] = value
    return out


__all__ = ["UAVConfig", "OBS_MODES", "parse_env_overrides"]
