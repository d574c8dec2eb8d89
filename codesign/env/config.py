"""Environment settings: thesis App. C (Tab. V domain randomisation, Tab. VII, Tab. VIII weights).

One frozen dataclass with its defaults here, loaded from the `[env]` table of a preset or study TOML;
unknown keys and out-of-range values are refused before anything compiles.
"""

from __future__ import annotations

import dataclasses
from typing import Any

REWARD_WEIGHTS: dict[str, float] = {  # Tab. VIII; each key is a `_reward_<key>` term and a metric
    "tracking_lin_vel": 1.5,
    "tracking_ang_vel": 0.8,
    "lin_vel_z": -2.0,
    "ang_vel_xy": -0.05,
    "orientation": -35.0,
    "torques": -0.0015,  # on P_mech of Eq. 4 (W): the CoT power model, as the selection cost
    "action_rate": -0.1,
    "feet_air_time": 10.0,
    "hip_close_to_initial": -0.20,
    "stand_still": -0.15,
    "step_height": -1.75,
    "termination": -1.0,
    "foot_slip": -0.1,
}


class EnvConfigError(ValueError):
    """A malformed or out-of-range environment setting."""


@dataclasses.dataclass(frozen=True)
class EnvConfig:
    """Every environment setting; defaults are the thesis's."""

    # Tab. VII
    command_vx: tuple[float, float] = (-0.6, 0.6)
    command_vy: tuple[float, float] = (-0.8, 0.6)
    command_yaw: tuple[float, float] = (-1.0, 1.0)
    zero_command_probability: float = 0.1
    command_resample_steps: int = 500
    observation_noise: float = 0.065  # uniform ±, on everything but the design
    action_scale: tuple[float, float, float] = (0.4, 0.5, 1.2)  # hip abduction, hip pitch, knee
    kick_velocity: float = 0.12  # m/s, random horizontal direction
    push_interval_steps: int = 10  # control steps (0.2 s), as the MJX quadruped tutorial
    tracking_sigma: float = 0.25
    contact_threshold: float = 0.001  # foot sphere bottom above the floor, m
    height_termination_ratio: float = 0.18 / 0.234  # Tab. VII's 0.18 m at the nominal height, scaled
    step_height_ratio: float = 0.09 / 0.234  # Tab. VII's 0.09 m at the nominal height, scaled
    early_termination_steps: int = 500
    clip_reward_at_zero: bool = True  # as the quadruped env the thesis builds on
    # Joint ranges as MuJoCo limit rows in the MJX step. Off (default): the episode ends when any joint
    # leaves its range (the `termination` term), so a limit row could only push back a joint that has
    # already crossed; dropping the 16 rows (of 56) speeds the step. On: the model exactly as built.
    joint_limit_rows: bool = False
    # Spring offset noise, re-drawn every 100 steps (Sec. III-C2); the thesis gives no size.
    spring_offset_noise_mm: float = 1.0
    spring_noise_interval_steps: int = 100
    # Tab. V domain randomisation (design ranges are the design box itself)
    friction_scale: tuple[float, float] = (1.0, 2.0)
    kp_offset: tuple[float, float] = (-2.5, 2.5)
    kd_offset: tuple[float, float] = (-0.2, 0.35)
    damping_offset: tuple[float, float] = (0.0, 0.3)
    torso_mass_scale: tuple[float, float] = (0.75, 1.5)
    torso_inertia_scale: tuple[float, float] = (0.5, 2.5)
    torso_com_offset_x: tuple[float, float] = (-0.035, 0.05)  # Tab. V "[0.035, 0.05] m, addition"
    domain_randomisation: bool = True
    # Designs: a bank of designs drawn uniformly from the design space's box; each reset draws one (see
    # bank.py). The space: a shipped name or a .toml file (geometry/spaces, docs/design_spaces.md); its
    # sha256, when given (the trainer writes it into the run's config.toml), must match the file's. Its
    # parameters may drive the spec numbers the batched model fields vary per design
    # (mjcf_builder.fields.unbatched); the policy observes its designs as its `observation` says.
    design_space: str = "thesis"
    design_space_sha256: str = ""
    design_bank_size: int = 16384
    # A specialised policy (thesis Sec. IV-D2) trains on one design: its values over the space here.
    fixed_design: tuple[float, ...] = ()
    payload_kg: float = 0.0
    # Physics backend: "jax" (MJX's JAX implementation, the default and the CPU's) or "warp" (MuJoCo
    # Warp through MJX, for NVIDIA GPUs; needs the `warp` extra). Same model and design fields.
    backend: str = "jax"
    reward_weights: dict[str, float] = dataclasses.field(default_factory=lambda: dict(REWARD_WEIGHTS))

    def __post_init__(self) -> None:
        for name in ("command_vx", "command_vy", "command_yaw", "friction_scale", "kp_offset", "kd_offset",
                     "damping_offset", "torso_mass_scale", "torso_inertia_scale", "torso_com_offset_x"):
            lo, hi = getattr(self, name)
            if not lo <= hi:
                raise EnvConfigError(f"env.{name} = [{lo}, {hi}] must be [low, high] with low ≤ high")
        checks = {
            "zero_command_probability": (0.0, 1.0), "observation_noise": (0.0, 1.0),
            "kick_velocity": (0.0, 5.0), "tracking_sigma": (1e-6, 10.0), "spring_offset_noise_mm": (0.0, 10.0),
            "height_termination_ratio": (0.0, 1.0), "step_height_ratio": (0.0, 1.0), "payload_kg": (0.0, 10.0),
        }
        for name, (lo, hi) in checks.items():
            v = getattr(self, name)
            if not lo <= v <= hi:
                raise EnvConfigError(f"env.{name} = {v!r} is out of range; allowed: {lo} to {hi}")
        for name in ("command_resample_steps", "push_interval_steps", "spring_noise_interval_steps",
                     "design_bank_size", "early_termination_steps"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int) or v < 1:
                raise EnvConfigError(f"env.{name} = {v!r} must be an integer ≥ 1")
        if self.backend not in ("jax", "warp"):
            raise EnvConfigError(f"env.backend = {self.backend!r} is unknown; allowed: jax, warp")
        unknown = sorted(set(self.reward_weights) - set(REWARD_WEIGHTS))
        if unknown:
            raise EnvConfigError(f"env.reward_weights: unknown term(s) {', '.join(unknown)}; "
                                 f"terms: {', '.join(REWARD_WEIGHTS)}")
        space = self.space  # the space file's refusals, and its sha256 against the recorded one
        if not space.core_only:  # refused here, before anything compiles (the bank would refuse it later)
            from mjcf_builder.fields import unbatched

            refused = unbatched(space)  # a spec number the batched model fields cannot vary per design
            if refused:
                raise EnvConfigError(f"env.design_space = {self.design_space!r}: {refused[0]}")
        if self.fixed_design:
            from geometry.design import Design

            if len(self.fixed_design) != space.dimension:
                raise EnvConfigError(f"env.fixed_design must be {space.dimension} numbers {space.vector_text()}, "
                                     f"got {self.fixed_design!r}")
            Design.from_vector(self.fixed_design, space)  # the design box's refusals
        if self.torso_mass_scale[0] <= 0 or self.torso_inertia_scale[0] <= 0:
            raise EnvConfigError("env.torso_mass_scale and torso_inertia_scale must be positive")

    @property
    def space(self):
        """The design space (geometry.space.DesignSpace) the env draws its designs from."""
        from geometry.space import load_space

        space = load_space(self.design_space)
        if self.design_space_sha256 and self.design_space_sha256 != space.sha256:
            raise EnvConfigError(
                f"env.design_space = {self.design_space!r} has sha256 {space.sha256[:12]}, but this config was "
                f"written for {self.design_space_sha256[:12]}: the space file changed since")
        return space

    @classmethod
    def from_dict(cls, table: dict[str, Any] | None) -> "EnvConfig":
        table = dict(table or {})
        fields = {f.name: f for f in dataclasses.fields(cls)}
        unknown = sorted(set(table) - set(fields))
        if unknown:
            raise EnvConfigError(f"[env]: unknown key(s) {', '.join(unknown)}; keys: {', '.join(fields)}")
        kwargs: dict[str, Any] = {}
        for key, value in table.items():
            default = getattr(cls(), key)
            if key == "reward_weights":
                if not isinstance(value, dict):
                    raise EnvConfigError("env.reward_weights must be a table of term = weight")
                kwargs[key] = {**REWARD_WEIGHTS, **{k: float(v) for k, v in value.items()}}
            elif key == "fixed_design":
                if not isinstance(value, list) or not all(isinstance(v, (int, float)) for v in value):
                    raise EnvConfigError("env.fixed_design must be a list of numbers (one per parameter of the "
                                         f"design space), got {value!r}")
                kwargs[key] = tuple(float(v) for v in value)
            elif key == "backend":
                if not isinstance(value, str):
                    raise EnvConfigError(f"env.backend must be a string (jax or warp), got {value!r}")
                kwargs[key] = value
            elif key in ("design_space", "design_space_sha256"):
                if not isinstance(value, str):
                    raise EnvConfigError(f"env.{key} must be a string, got {value!r}")
                kwargs[key] = value
            elif isinstance(default, tuple):
                if not isinstance(value, list) or len(value) != len(default):
                    raise EnvConfigError(f"env.{key} must be a list of {len(default)} numbers, got {value!r}")
                kwargs[key] = tuple(float(v) for v in value)
            elif isinstance(default, bool):
                if not isinstance(value, bool):
                    raise EnvConfigError(f"env.{key} must be true or false, got {value!r}")
                kwargs[key] = value
            elif isinstance(default, int):
                if isinstance(value, bool) or not isinstance(value, int):
                    raise EnvConfigError(f"env.{key} must be an integer, got {value!r}")
                kwargs[key] = value
            else:
                if isinstance(value, bool) or not isinstance(value, (int, float)):
                    raise EnvConfigError(f"env.{key} must be a number, got {value!r}")
                kwargs[key] = float(value)
        return cls(**kwargs)

    def to_dict(self) -> dict[str, Any]:
        return {k: (list(v) if isinstance(v, tuple) else v) for k, v in dataclasses.asdict(self).items()}
