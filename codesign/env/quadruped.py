"""The design-aware locomotion environment on MJX (thesis Sec. III-B1, III-C, App. C).

Single-env `reset`/`step` (the trainer vmaps them, see codesign/ppo/env_api.py). Each env carries its
own design and that design's MJX model fields in its state; a reset draws a new row of the design
bank (codesign/env/bank.py) plus fresh friction, PD gains and damping. The observation is built by
`robot.observation` (the same code the robot runs) and the spring feed-forward by `robot.spring`.
"""

from __future__ import annotations

import contextlib
import copy
import io

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
from flax import struct

with contextlib.redirect_stdout(io.StringIO()):  # mjx prints "Failed to import warp" on stdout
    from mujoco import mjx

from codesign.env import backend as backend_lib
from codesign.env import physics
from codesign.env.bank import DesignBank, build_bank
from codesign.env.config import EnvConfig
from codesign.env.rewards import REWARDS, Quantities
from codesign.ppo.env_api import State
from geometry.spec import default_spec
from mjcf_builder import names
from mjcf_builder.fields import nominal_model
from robot import observation as obs_lib
from robot.energy import PowerModel
from robot.spring import spring_feedforward

SUBSTEPS = 5  # 5 × 4 ms = 20 ms: the 50 Hz policy
# How many substeps one trip of the substep loop runs (jax.lax.fori_loop's `unroll`; True: no loop).
# Read when the step is traced; only the benchmarks' `flat` variants set it (bench/step_variants.py).
SUBSTEP_UNROLL: int | bool = 1
MODEL_FIELDS_DR = ("geom_friction", "actuator_gainprm", "actuator_biasprm", "dof_damping", "tendon_lengthspring")


@struct.dataclass
class EnvInfo:
    bank_index: jax.Array
    design: jax.Array  # (dimension,) the design over the env's space, raw (the thesis's: [λ1, λ2, λ3, ø, o])
    model: dict  # this env's MJX model fields
    standing: jax.Array  # (12,)
    height: jax.Array  # ()
    command: jax.Array  # (3,)
    last_action: jax.Array  # (12,)
    history: jax.Array  # (15, 36)
    air_time: jax.Array  # (4,)
    swing_peak: jax.Array  # (4,)
    last_contact: jax.Array  # (4,) bool
    feet_pos: jax.Array  # (4, 3)
    step: jax.Array  # int32
    rng: jax.Array


DISTURBANCES = ("kick_velocity", "observation_noise", "spring_offset_noise_mm")


def disturbances(config: EnvConfig) -> np.ndarray:
    """The config's disturbance sizes as the env reads them (float32 (3,): kick velocity [m/s],
    observation noise, spring-offset noise [mm]).

    Data, not constants of the compiled programs: the trainer passes them in with the bank arrays, and
    `codesign.rollout` with each call's rows (`with_disturbances`), so an episode with the selection's
    pushes and noise and one without (an evaluation whose task keeps them out) are one program; a size
    of 0 gives exactly the undisturbed result (x + 0 · noise = x). Not part of an env's state: a
    training checkpoint holds the same arrays as before they were data."""
    return np.array([getattr(config, name) for name in DISTURBANCES], dtype=np.float32)


def power_terms(torque, joint_velocity, model: PowerModel = PowerModel()):
    """Eq. 4's two terms summed over the motors, W: the winding loss Σ(τ/K_T)²·R and the back-EMF
    term Σ K_v·τ·q̇/K_T (their sum is `robot.energy.motor_power`)."""
    current = torque / model.torque_constant
    return ((current * current).sum(-1) * model.resistance_ohm,
            (current * joint_velocity).sum(-1) * model.velocity_constant)


def stepping_model(m: mujoco.MjModel, config: EnvConfig) -> mujoco.MjModel:
    """A copy of `m` with what the env never reads switched off in the MJX step.

    Sensors: the observation is built from qpos, qvel and xquat (as the robot builds it from its IMU
    and encoders), so `sensordata` is never read; the accelerometer alone would cost a post-constraint
    RNE pass every physics step. Joint limits: see `EnvConfig.joint_limit_rows`.
    """
    m = copy.copy(m)
    m.opt.disableflags |= mujoco.mjtDisableBit.mjDSBL_SENSOR
    if not config.joint_limit_rows:
        m.opt.disableflags |= mujoco.mjtDisableBit.mjDSBL_LIMIT
    return m


class QuadrupedEnv:
    """`QuadrupedEnv(config, bank=None, seed=0, worlds=None)`; `bank` defaults to a fresh random design
    bank. `config.backend` picks the physics (codesign/env/backend.py); under "warp", `worlds` is the
    largest number of envs stepped in one vmapped call (default: the bank's size), which sizes the
    contact pool they share."""

    def __init__(self, config: EnvConfig | None = None, *, bank: DesignBank | None = None, seed: int = 0,
                 worlds: int | None = None):
        self.config = config or EnvConfig()
        self.backend = self.config.backend
        # name, sha256 and file of the design space the designs come from (recorded in checkpoints)
        self.design_space: dict[str, str] = self.config.space.record()
        self.bank = bank or build_bank(self.config, seed=seed)
        space = self.config.space
        self.layout = obs_lib.layout_for(space.dimension)
        self.model = nominal_model(self.config.payload_kg)
        m = self.model
        stepping = stepping_model(m, self.config)
        self._mx = backend_lib.put_model(stepping, self.backend)
        self.worlds = int(worlds or self.bank.size)
        self._data0 = backend_lib.data_template(stepping, self.backend, self.worlds)  # None for "jax"
        self._physics_step = backend_lib.step_fn(self.backend)
        self.dt = SUBSTEPS * m.opt.timestep
        self._fields = backend_lib.device_fields(self._mx, self.bank.fields, self.backend)
        self._designs = jnp.asarray(self.bank.space_values, dtype=jnp.float32)
        self._home = jnp.asarray(self.bank.home_qpos, dtype=jnp.float32)
        self._standing = jnp.asarray(self.bank.standing, dtype=jnp.float32)
        self._height = jnp.asarray(self.bank.height, dtype=jnp.float32)
        self._disturbance = jnp.asarray(disturbances(self.config))
        self._qadr = np.array([m.jnt_qposadr[m.actuator_trnid[i, 0]] for i in range(m.nu)])
        self._dadr = np.array([m.jnt_dofadr[m.actuator_trnid[i, 0]] for i in range(m.nu)])
        self._feet = np.array([m.site(names.foot_site(leg)).id for leg in names.LEGS])
        self._foot_geoms = np.array([m.geom(names.foot_geom(leg)).id for leg in names.LEGS])
        self._torso = m.body(names.TORSO).id
        spec = default_spec()
        r = spec.joint_ranges
        per_leg = np.array([r["hip_abduction"], r["hip_pitch"], r["knee_motor"]])
        self._lo = jnp.asarray(np.tile(per_leg[:, 0], 4), dtype=jnp.float32)
        self._hi = jnp.asarray(np.tile(per_leg[:, 1], 4), dtype=jnp.float32)
        self._flex = r["knee_flexion"]
        self._foot_radius = spec.foot_radius
        # Where the design's ø and o sit in its space's vector (None: the space fixes them at 0, no spring),
        # whether its parameters set the foot radius (then each env reads its feet's spheres from its own
        # model), and the affine map of its design observation (None: raw values).
        self._wheel_at = _index_of(space, "wheel_diameter_mm")
        self._offset_at = _index_of(space, "spring_offset_mm")
        self._foot_radius_varies = any(d.target == "legs.foot_radius" for p in space.parameters for d in p.drives)
        self._observe_box = None if space.observation == "raw" else (
            jnp.asarray(space.box_low, dtype=jnp.float32),
            jnp.asarray(space.box_high - space.box_low, dtype=jnp.float32))
        self._scale = jnp.asarray(np.tile(self.config.action_scale, 4), dtype=jnp.float32)
        self._noise_mask = jnp.asarray(obs_lib.noise_mask(self.layout))
        self._weights = dict(self.config.reward_weights)

    # ----- protocol -----------------------------------------------------------------------------
    @property
    def observation_size(self) -> int:
        return self.layout.size

    @property
    def action_size(self) -> int:
        return 12

    # The design bank's device arrays. A jitted function that closes over the env would bake them into
    # its program as constants: each bank (another seed, a fixed design) a new program to compile, and a
    # slower compile for the constants. The trainer passes them in as arguments instead (`bank_arrays`,
    # then `with_bank_arrays` inside the traced function), so every bank of one size is one program.
    _BANK_ARRAYS = ("_fields", "_designs", "_home", "_standing", "_height", "_disturbance")

    def bank_arrays(self) -> dict:
        """The bank's device arrays, as `with_bank_arrays` takes them."""
        return {name: getattr(self, name) for name in self._BANK_ARRAYS}

    def with_bank_arrays(self, arrays: dict) -> "QuadrupedEnv":
        """This env drawing from `arrays` (`bank_arrays()` of an env of the same config, or their tracers)."""
        env = copy.copy(self)
        for name in self._BANK_ARRAYS:
            setattr(env, name, arrays[name])
        return env

    def with_disturbances(self, sizes: jax.Array) -> "QuadrupedEnv":
        """This env with other disturbance sizes (`disturbances(config)`, or a tracer of them)."""
        env = copy.copy(self)
        env._disturbance = sizes
        return env

    def reset(self, rng: jax.Array) -> State:
        k_index, k_rest = jax.random.split(rng)
        index = jax.random.randint(k_index, (), 0, self.bank.size)
        return self.reset_at(k_rest, index)

    def reset_at(self, rng: jax.Array, index: jax.Array) -> State:
        """Reset with bank row `index`."""
        return self.reset_from(rng, self.row(index))

    def row(self, index) -> dict:
        """One design's bank entry (or a batch of them, for an array of indices)."""
        return {"bank_index": jnp.asarray(index), "fields": jax.tree_util.tree_map(lambda x: x[index], self._fields),
                "design": self._designs[index], "home": self._home[index], "standing": self._standing[index],
                "height": self._height[index]}

    def rows_of(self, bank: DesignBank, config: EnvConfig | None = None) -> dict:
        """Bank entries of another bank (same model) as arrays: evaluate new designs without a recompile.
        Each row also carries the disturbance sizes of `config` (default: the env's own), which
        `codesign.rollout` hands to `with_disturbances`."""
        fields = backend_lib.device_fields(self._mx, {k: v for k, v in bank.fields.items() if k in self._fields},
                                           self.backend)
        sizes = disturbances(config or self.config)
        return {"bank_index": jnp.arange(bank.size), "fields": fields,
                "design": jnp.asarray(bank.space_values, jnp.float32), "home": jnp.asarray(bank.home_qpos, jnp.float32),
                "standing": jnp.asarray(bank.standing, jnp.float32), "height": jnp.asarray(bank.height, jnp.float32),
                "disturbance": jnp.asarray(np.tile(sizes, (bank.size, 1)))}

    def reset_from(self, rng: jax.Array, row: dict) -> State:
        """Reset with an explicit bank entry (`row`)."""
        k_dr, k_cmd, k_spring, k_obs, k_next = jax.random.split(rng, 5)
        design, sizes = row["design"], self._disturbance
        model = self._randomise(row["fields"], design, k_dr)
        model["tendon_lengthspring"] = self._spring_lengths(design, k_spring, sizes[2])
        mx = self._mx.tree_replace(model)
        data = (mjx.make_data(mx) if self._data0 is None else self._data0).replace(qpos=row["home"])
        data = (physics.traced_once(mjx.forward) if self.backend == "jax" else mjx.forward)(mx, data)
        command = self.sample_command(k_cmd)
        standing = row["standing"]
        zero_action = jnp.zeros(12)
        step_obs = self._observe(data, design, command, standing, zero_action, k_obs, sizes[1])
        feet = data.site_xpos[self._feet]
        info = EnvInfo(
            bank_index=row["bank_index"], design=design, model=model, standing=standing, height=row["height"],
            command=command, last_action=zero_action, history=obs_lib.fill_history(jnp, step_obs),
            air_time=jnp.zeros(4), swing_peak=jnp.zeros(4), last_contact=jnp.ones(4, dtype=bool),
            feet_pos=feet, step=jnp.zeros((), jnp.int32), rng=k_next,
        )
        metrics = {k: jnp.zeros(()) for k in self._metric_keys()}
        return State(obs=obs_lib.flat(info.history), reward=jnp.zeros(()), done=jnp.zeros(()),
                     metrics=metrics, info=info, pipeline_state=data)

    def step(self, state: State, action: jax.Array) -> State:
        info, data = state.info, state.pipeline_state
        rng, k_push, k_cmd, k_spring, k_obs = jax.random.split(info.rng, 5)
        step = info.step + 1
        model = dict(info.model)
        resample_spring = (step % self.config.spring_noise_interval_steps) == 0
        model["tendon_lengthspring"] = jnp.where(resample_spring,
                                                 self._spring_lengths(info.design, k_spring, self._disturbance[2]),
                                                 model["tendon_lengthspring"])
        mx = self._mx.tree_replace(model)
        data = self._apply_push(data, step, k_push, self._disturbance[0])
        data = data.replace(ctrl=self.motor_controls(data, info, action, model))
        step_fn = self._physics_step
        dadr = self._dadr

        def substep(_, carry):
            # Eq. 4's two terms at every physics step: the force of the step and the velocity it was
            # computed from (the step's start), as the robot's plant integrates it (robot/mujoco_plant.py)
            d, terms = carry
            nd = step_fn(mx, d)
            return nd, terms + jnp.stack(power_terms(nd.actuator_force, d.qvel[dadr]))

        data, term_sums = jax.lax.fori_loop(0, SUBSTEPS, substep, (data, jnp.zeros(2, data.qvel.dtype)),
                                            unroll=SUBSTEP_UNROLL)
        copper_mean, emf_mean = term_sums[0] / SUBSTEPS, term_sums[1] / SUBSTEPS

        q = self._quantities(data, info, action, step)
        done = self._terminated(data, info)
        q = q.replace(done=done)
        terms = {k: fn(q) * self._weights[k] for k, fn in REWARDS.items()}
        reward = sum(terms.values()) * self.dt
        if self.config.clip_reward_at_zero:
            reward = jnp.maximum(reward, 0.0)

        command = jnp.where((step % self.config.command_resample_steps) == 0, self.sample_command(k_cmd),
                            info.command)
        step_obs = self._observe(data, info.design, command, info.standing, action, k_obs, self._disturbance[1])
        contact_filt = q.contact | info.last_contact
        feet = data.site_xpos[self._feet]
        clearance = feet[:, 2] - self._feet_radius(model)
        info = info.replace(
            model=model, command=command, last_action=action,
            history=obs_lib.push_history(jnp, info.history, step_obs),
            air_time=(info.air_time + self.dt) * ~contact_filt,
            swing_peak=jnp.where(q.contact, 0.0, jnp.maximum(info.swing_peak, clearance)),
            last_contact=q.contact, feet_pos=feet, step=step, rng=rng,
        )
        metrics = {k: v * self.dt for k, v in terms.items()}
        metrics |= {"power_motor": REWARDS["torques"](q), "forward_velocity": q.local_lin_vel[0],
                    "power_motor_mean": copper_mean + emf_mean, "power_copper_mean": copper_mean,
                    "power_emf_mean": emf_mean}
        return State(obs=obs_lib.flat(info.history), reward=reward, done=done.astype(jnp.float32),
                     metrics=metrics, info=info, pipeline_state=data)

    # ----- pieces -------------------------------------------------------------------------------
    def _metric_keys(self) -> list[str]:
        return list(REWARDS) + ["power_motor", "forward_velocity", "power_motor_mean", "power_copper_mean",
                                "power_emf_mean"]

    def sample_command(self, rng: jax.Array) -> jax.Array:
        c = self.config
        k1, k2, k3, k4 = jax.random.split(rng, 4)
        cmd = jnp.stack([jax.random.uniform(k1, minval=c.command_vx[0], maxval=c.command_vx[1]),
                         jax.random.uniform(k2, minval=c.command_vy[0], maxval=c.command_vy[1]),
                         jax.random.uniform(k3, minval=c.command_yaw[0], maxval=c.command_yaw[1])])
        return jnp.where(jax.random.uniform(k4) < c.zero_command_probability, jnp.zeros(3), cmd)

    def _randomise(self, fields: dict, design: jax.Array, rng: jax.Array) -> dict:
        """Friction, Kp, Kd and joint damping of Tab. V (torso DR lives in the design bank)."""
        c, mx = self.config, self._mx
        model = dict(fields)
        k1, k2, k3, k4 = jax.random.split(rng, 4)
        on = 1.0 if c.domain_randomisation else 0.0
        u = lambda k, rng_, shape=(): jax.random.uniform(k, shape, minval=rng_[0], maxval=rng_[1]) * on  # noqa: E731
        friction = mx.geom_friction.at[self._foot_geoms, 0].multiply(1.0 + u(k1, (c.friction_scale[0] - 1.0,
                                                                                  c.friction_scale[1] - 1.0)))
        kp = mx.actuator_gainprm[:, 0] + u(k2, c.kp_offset, (12,))
        kd = -mx.actuator_biasprm[:, 2] + u(k3, c.kd_offset, (12,))
        model["geom_friction"] = friction
        model["actuator_gainprm"] = mx.actuator_gainprm.at[:, 0].set(kp)
        model["actuator_biasprm"] = mx.actuator_biasprm.at[:, 1].set(-kp).at[:, 2].set(-jnp.maximum(kd, 0.05))
        model["dof_damping"] = mx.dof_damping.at[self._dadr].add(u(k4, c.damping_offset, (12,)))
        return model

    def _wheel(self, design: jax.Array):
        """ø (mm) of the design (0: no spring, where its space does not drive ø)."""
        return design[self._wheel_at] if self._wheel_at is not None else jnp.zeros((), design.dtype)

    def _offset(self, design: jax.Array):
        """o (mm) of the design (0 where its space does not drive o)."""
        return design[self._offset_at] if self._offset_at is not None else jnp.zeros((), design.dtype)

    def _feet_radius(self, model: dict):
        """The feet's contact-sphere radius (m): the spec's, or each foot's own in this env's model where
        the design space sets it."""
        if not self._foot_radius_varies:
            return self._foot_radius
        return model["geom_size"][self._foot_geoms, 0]

    def design_observation(self, design: jax.Array) -> jax.Array:
        """The policy's view of a design (its space's `observation`: raw, or by the sampling box)."""
        if self._observe_box is None:
            return design
        low, span = self._observe_box
        return (design - low) / span

    def _spring_lengths(self, design: jax.Array, rng: jax.Array, noise_mm: jax.Array) -> jax.Array:
        """Tendon spring lengths with the offset noise of Sec. III-C2 (uniform ± `noise_mm`): onset at
        q = -(o + n)/r."""
        r = self._wheel(design) / 2000.0
        noise = jax.random.uniform(rng, minval=-1.0, maxval=1.0) * noise_mm
        o = jnp.clip(self._offset(design) + noise, 0.0, None) / 1000.0
        onset = jnp.where(r > 0, -o / jnp.where(r > 0, r, 1.0), 0.0)
        lengths = jnp.stack([jnp.full(4, -10.0), jnp.full(4, onset)], axis=1)
        return lengths.astype(self._mx.tendon_lengthspring.dtype)

    def motor_controls(self, data, info: EnvInfo, action: jax.Array, model: dict) -> jax.Array:
        """Targets q_stand + scale·a clipped to the joint ranges, plus the spring feed-forward."""
        targets = jnp.clip(info.standing + self._scale * action, self._lo, self._hi)
        tau_ff = spring_feedforward(jnp, data.qpos[self._qadr], self._wheel(info.design), self._offset(info.design))
        return targets + tau_ff / model["actuator_gainprm"][:, 0]

    def _apply_push(self, data, step: jax.Array, rng: jax.Array, kick_velocity: jax.Array):
        theta = jax.random.uniform(rng, maxval=2 * jnp.pi)
        kick = jnp.array([jnp.cos(theta), jnp.sin(theta)]) * kick_velocity
        kick = kick * ((step % self.config.push_interval_steps) == 0)
        return data.replace(qvel=data.qvel.at[:2].add(kick))

    def _observe(self, data, design, command, standing, last_action, rng, noise: jax.Array) -> jax.Array:
        quat = data.xquat[self._torso]
        step = obs_lib.step_observation(jnp, self.design_observation(design), command,
                                        obs_lib.gravity_in_body(jnp, quat), data.qvel[5], data.qpos[self._qadr],
                                        standing, last_action, layout=self.layout)
        return step + jax.random.uniform(rng, step.shape, minval=-1.0, maxval=1.0) * noise * self._noise_mask

    def _quantities(self, data, info: EnvInfo, action: jax.Array, step: jax.Array) -> Quantities:
        rot = data.xmat[self._torso]
        feet = data.site_xpos[self._feet]
        contact = (feet[:, 2] - self._feet_radius(info.model)) < self.config.contact_threshold
        contact_filt = contact | info.last_contact
        first_contact = (info.air_time > 0) & contact_filt
        return Quantities(
            command=info.command, local_lin_vel=rot.T @ data.qvel[:3], local_ang_vel=data.qvel[3:6],
            quat=data.xquat[self._torso], motor_torque=data.actuator_force, motor_vel=data.qvel[self._dadr],
            action=action, last_action=info.last_action, motor_pos=data.qpos[self._qadr], standing=info.standing,
            first_contact=first_contact, contact=contact, air_time=info.air_time, swing_peak=info.swing_peak,
            step_height_target=self.config.step_height_ratio * info.height,
            foot_vel_xy=(feet[:, :2] - info.feet_pos[:, :2]) / self.dt, done=jnp.zeros((), bool), step=step,
            sigma=self.config.tracking_sigma, early_steps=self.config.early_termination_steps,
        )

    def _terminated(self, data, info: EnvInfo) -> jax.Array:
        up = data.xmat[self._torso][2, 2]
        q = data.qpos[self._qadr]
        flex = q[1::3] - q[2::3]
        limits = jnp.any(q < self._lo) | jnp.any(q > self._hi) | jnp.any(flex < self._flex[0]) | \
            jnp.any(flex > self._flex[1])
        low = data.qpos[2] < self.config.height_termination_ratio * info.height
        return (up < 0.0) | limits | low


def _index_of(space, field: str) -> int | None:
    """Where the parameter that is thesis quantity `field` sits in the space's vector (None: undriven)."""
    for i, p in enumerate(space.parameters):
        if p.core_field == field:
            return i
    return None


def model_of(env: QuadrupedEnv, state: State) -> mjx.Model:
    """The MJX model of one env's state (its design and randomisation)."""
    return env._mx.tree_replace(state.info.model)


__all__ = ["QuadrupedEnv", "EnvInfo", "model_of", "mujoco"]
