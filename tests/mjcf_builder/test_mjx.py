"""MJX with the solver settings training uses: the batch stands, and random actions give no NaN."""

import io
import contextlib

import numpy as np
import pytest

jax = pytest.importorskip("jax")
with contextlib.redirect_stdout(io.StringIO()):
    from mujoco import mjx

import jax.numpy as jnp  # noqa: E402

from mjcf_builder.fields import design_fields, mjx_batched, nominal_model  # noqa: E402
from mjcf_builder.params import model_params  # noqa: E402
from robot.spring import spring_feedforward  # noqa: E402

STEPS = 200  # control steps of 5 physics steps (50 Hz)


def test_batch_stands_and_random_actions_stay_finite(mjx_designs):
    designs = mjx_designs
    vec = np.array([d.as_vector() for d in designs])
    m = nominal_model()
    mx = mjx.put_model(m)
    fields, _ = design_fields(designs)
    bmx, axes = mjx_batched(mx, fields)
    p = model_params(vec)
    qadr = np.array([m.jnt_qposadr[m.actuator_trnid[i, 0]] for i in range(m.nu)])
    kp = jnp.asarray(m.actuator_gainprm[:, 0])
    # the keyframe's targets carry the spring feed-forward at the standing pose; the loop adds it at q
    home = jnp.asarray(fields["key_ctrl"][:, 0] - spring_feedforward(np, p.standing_motor, vec[:, 3], vec[:, 4])
                       / m.actuator_gainprm[:, 0])
    qpos0 = jnp.asarray(fields["key_qpos"][:, 0])
    wheel, offset = jnp.asarray(vec[:, 3]), jnp.asarray(vec[:, 4])
    scale = jnp.tile(jnp.asarray([0.4, 0.5, 1.2]), 4)

    def one(model, qpos, target, w, o, key):
        data = mjx.make_data(model).replace(qpos=qpos)
        data = mjx.forward(model, data)

        def control(carry, k):
            data, worst = carry
            moving = k[0].astype(jnp.float32)  # first half: hold the home pose; second: random actions
            a = jax.random.uniform(jax.random.fold_in(key, k[1]), (12,), minval=-1.0, maxval=1.0) * moving
            tau = spring_feedforward(jnp, data.qpos[qadr], w, o)
            data = data.replace(ctrl=target + scale * a + tau / kp)
            data = jax.lax.fori_loop(0, 5, lambda _, d: mjx.step(model, d), data)
            return (data, jnp.maximum(worst, jnp.abs(data.qacc).max())), data.qpos[2]

        ks = jnp.stack([jnp.arange(STEPS) >= STEPS // 2, jnp.arange(STEPS)], axis=1).astype(jnp.int32)
        (data, worst), heights = jax.lax.scan(control, (data, 0.0), ks)
        return heights, jnp.all(jnp.isfinite(data.qpos)), worst

    run = jax.jit(jax.vmap(one, in_axes=(axes, 0, 0, 0, 0, 0)))
    keys = jax.random.split(jax.random.PRNGKey(0), len(designs))
    heights, finite, _ = run(bmx, qpos0, home, wheel, offset, keys)
    heights, finite = np.asarray(heights), np.asarray(finite)
    assert finite.all(), f"NaN in designs {np.flatnonzero(~finite).tolist()}"
    standing = heights[:, STEPS // 2 - 1]
    assert np.all(np.abs(standing - p.home_height) < 0.01), np.abs(standing - p.home_height).max()
    # Random targets over the whole action range (new every 20 ms) knock designs over — feet-only
    # contacts let a fallen torso sink — but nothing diverges: every state stays finite.
    assert np.isfinite(heights).all()
