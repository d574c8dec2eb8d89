"""The policy observation: one implementation shared by the MJX trainer and the robot runtime.

Every function takes the array namespace `xp` (``numpy`` or ``jax.numpy``) as its first argument and
uses only `xp` operations, with no in-place updates and no Python branching on array values, so the
trainer can jit and vmap it and the runtime can call it with plain numpy.

Per control step the observation holds 36 floats, in this order (`ObsLayout`):

====================  ====  ===================================================================
name                  size  content
====================  ====  ===================================================================
``design``            5     d = [λ1, λ2, λ3, ø (mm), o (mm)], raw thesis units
``command``           3     commanded vx (m/s), vy (m/s), yaw rate (rad/s)
``gravity``           3     unit gravity vector in the body frame (world (0, 0, -1) rotated in)
``yaw_rate``          1     body-frame gyro z (rad/s)
``joint_pos``         12    joint positions minus the standing pose (rad)
``prev_action``       12    the policy's previous action (after tanh, before scaling)
====================  ====  ===================================================================

A policy trained on another design space than the thesis's has one design entry per parameter of that
space, observed as the space's `observation` says (`geometry.space.DesignSpace.observe`; `layout_for`);
the robot runtime runs the thesis's layout.

The policy sees a history of 15 such steps, newest first, flattened to 540 inputs. Actuator order
everywhere: legs FL, FR, RL, RR; per leg (hip_abduction, hip_pitch, knee_motor); index = 3*leg + joint.
At a reset the history is filled with the first step (`fill_history`); training must do the same.
"""

from __future__ import annotations

import dataclasses
from typing import Any, Mapping

import numpy as np

OBS_VERSION = "dogger-obs-1"
LEGS: tuple[str, ...] = ("FL", "FR", "RL", "RR")
JOINTS: tuple[str, ...] = ("hip_abduction", "hip_pitch", "knee_motor")
NUM_JOINTS = len(LEGS) * len(JOINTS)
ACTUATOR_NAMES: tuple[str, ...] = tuple(f"{leg}_{joint}" for leg in LEGS for joint in JOINTS)

_NAMES: tuple[str, ...] = ("design", "command", "gravity", "yaw_rate", "joint_pos", "prev_action")
_SIZES: tuple[int, ...] = (5, 3, 3, 1, NUM_JOINTS, NUM_JOINTS)
_HISTORY = 15


@dataclasses.dataclass(frozen=True)
class ObsLayout:
    """Names, sizes and history length of the observation; what a bundle records and checks.

    Attributes:
      names: block names in step order.
      sizes: block sizes, same order.
      history: number of steps in the policy input, newest first.
      version: identifies the builder; a bundle whose version differs is refused.
    """

    names: tuple[str, ...] = _NAMES
    sizes: tuple[int, ...] = _SIZES
    history: int = _HISTORY
    version: str = OBS_VERSION

    def __post_init__(self) -> None:
        if len(self.names) != len(self.sizes):
            raise ValueError(f"observation layout: {len(self.names)} names but {len(self.sizes)} sizes")
        if len(set(self.names)) != len(self.names):
            raise ValueError(f"observation layout: duplicate block names in {self.names}")
        if any((not isinstance(s, int)) or isinstance(s, bool) or s <= 0 for s in self.sizes):
            raise ValueError(f"observation layout: sizes must be positive integers, got {self.sizes}")
        if not isinstance(self.history, int) or isinstance(self.history, bool) or self.history < 1:
            raise ValueError(f"observation layout: history must be an integer >= 1, got {self.history!r}")

    @property
    def step_size(self) -> int:
        """Floats per step (36 for the default layout)."""
        return int(sum(self.sizes))

    @property
    def size(self) -> int:
        """Flattened policy input size (540 for the default layout)."""
        return self.step_size * self.history

    @property
    def slices(self) -> dict[str, slice]:
        """Each block's slice within one step."""
        out: dict[str, slice] = {}
        start = 0
        for name, size in zip(self.names, self.sizes):
            out[name] = slice(start, start + size)
            start += size
        return out

    def flat_slice(self, name: str, step: int = 0) -> slice:
        """The slice of block `name` of history step `step` (0 = newest) in the flat input."""
        if not 0 <= step < self.history:
            raise ValueError(f"step {step} outside the history 0..{self.history - 1}")
        s = self.slices[name]
        base = step * self.step_size
        return slice(base + s.start, base + s.stop)

    def to_dict(self) -> dict[str, Any]:
        """A JSON/TOML-ready dict (lists, ints, strings)."""
        return {
            "version": self.version,
            "names": list(self.names),
            "sizes": list(self.sizes),
            "history": self.history,
        }

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> "ObsLayout":
        """Inverse of `to_dict`; raises ValueError naming the bad key."""
        if not isinstance(data, Mapping):
            raise ValueError(f"observation layout must be a table, got {type(data).__name__}")
        keys = {"version", "names", "sizes", "history"}
        unknown = sorted(set(data) - keys)
        if unknown:
            raise ValueError(f"observation layout: unknown key(s) {', '.join(unknown)}; keys: {sorted(keys)}")
        missing = sorted(keys - set(data))
        if missing:
            raise ValueError(f"observation layout: missing key(s) {', '.join(missing)}")
        if not isinstance(data["version"], str):
            raise ValueError("observation layout: version must be a string")
        names, sizes = data["names"], data["sizes"]
        if not isinstance(names, (list, tuple)) or not all(isinstance(n, str) for n in names):
            raise ValueError("observation layout: names must be a list of strings")
        if not isinstance(sizes, (list, tuple)) or not all(
            isinstance(s, int) and not isinstance(s, bool) for s in sizes
        ):
            raise ValueError("observation layout: sizes must be a list of integers")
        return cls(tuple(names), tuple(sizes), data["history"], data["version"])


DEFAULT_LAYOUT = ObsLayout()


def layout_for(design_size: int) -> ObsLayout:
    """The layout of a policy whose design observation has `design_size` entries (one per parameter of
    its design space; the thesis's 5 give DEFAULT_LAYOUT)."""
    return ObsLayout(sizes=(int(design_size),) + _SIZES[1:])


def gravity_in_body(xp: Any, quat_wxyz: Any) -> Any:
    """World gravity direction (0, 0, -1) expressed in the body frame.

    Args:
      xp: numpy or jax.numpy.
      quat_wxyz: body orientation (body to world), shape (..., 4), w first; need not be unit.

    Returns:
      Unit vectors, shape (..., 3): (0, 0, -1) for an upright body.
    """
    q = xp.asarray(quat_wxyz)
    q = q / xp.sqrt(xp.sum(q * q, axis=-1, keepdims=True))
    w, x, y, z = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    # g_body = R^T (0, 0, -1) = -(third row of R).
    gx = -2.0 * (x * z - w * y)
    gy = -2.0 * (y * z + w * x)
    gz = -(1.0 - 2.0 * (x * x + y * y))
    return xp.stack([gx, gy, gz], axis=-1)


def step_observation(
    xp: Any,
    design: Any,
    command: Any,
    gravity: Any,
    yaw_rate: Any,
    joint_pos: Any,
    standing_pose: Any,
    prev_action: Any,
    layout: ObsLayout = DEFAULT_LAYOUT,
) -> Any:
    """One step of the observation, shape (..., 36), in `DEFAULT_LAYOUT` order (another `layout`: its
    design block's size, `layout_for`).

    Leading (batch) dimensions broadcast: a single design (5,) may go with a batch of joint states.

    Args:
      xp: numpy or jax.numpy.
      design: (..., 5) [λ1, λ2, λ3, ø mm, o mm] (the design observation of the policy's design space:
        `geometry.space.DesignSpace.observe`, raw for the thesis's).
      command: (..., 3) vx, vy, yaw rate.
      gravity: (..., 3) gravity in the body frame (`gravity_in_body`).
      yaw_rate: (...) body gyro z, rad/s.
      joint_pos: (..., 12) measured joint positions, rad.
      standing_pose: (..., 12) the standing pose, rad.
      prev_action: (..., 12) previous policy action.
    """
    parts = [
        xp.asarray(design),
        xp.asarray(command),
        xp.asarray(gravity),
        xp.asarray(yaw_rate)[..., None],
        xp.asarray(joint_pos) - xp.asarray(standing_pose),
        xp.asarray(prev_action),
    ]
    for part, size, name in zip(parts, layout.sizes, layout.names):
        if part.shape[-1:] != (size,):
            raise ValueError(f"observation block {name} must end in size {size}, got shape {part.shape}")
    batch = np.broadcast_shapes(*(p.shape[:-1] for p in parts))
    parts = [xp.broadcast_to(p, batch + p.shape[-1:]) for p in parts]
    return xp.concatenate(parts, axis=-1)


def fill_history(xp: Any, step_obs: Any, history: int = _HISTORY) -> Any:
    """A history (..., history, 36) whose every step is `step_obs` (the reset state)."""
    obs = xp.asarray(step_obs)
    return xp.broadcast_to(obs[..., None, :], obs.shape[:-1] + (history, obs.shape[-1]))


def push_history(xp: Any, history: Any, step_obs: Any) -> Any:
    """Shift the history by one: `step_obs` becomes index 0, the oldest step drops out.

    Args:
      xp: numpy or jax.numpy.
      history: (..., H, 36), newest at index 0.
      step_obs: (..., 36).

    Returns:
      A new (..., H, 36) array; the input is not modified.
    """
    history = xp.asarray(history)
    return xp.concatenate([xp.asarray(step_obs)[..., None, :], history[..., :-1, :]], axis=-2)


def flat(history: Any) -> Any:
    """(..., H, 36) -> (..., H*36), newest step first: the policy input."""
    return history.reshape(history.shape[:-2] + (history.shape[-2] * history.shape[-1],))


def noise_mask(layout: ObsLayout = DEFAULT_LAYOUT) -> np.ndarray:
    """Per-step mask (36,), 1.0 where training adds observation noise (everything but the design)."""
    mask = np.ones(layout.step_size, dtype=np.float32)
    mask[layout.slices["design"]] = 0.0
    return mask
