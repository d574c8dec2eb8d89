"""The shared observation builder: layout, gravity, history, numpy vs jax.numpy."""

import math

import numpy as np
import pytest

from robot import observation as ob


def _inputs(rng, batch=()):
    return dict(
        design=np.array([0.86, 1.02, 1.28, 33.0, 6.0]),
        command=rng.normal(size=batch + (3,)),
        gravity=rng.normal(size=batch + (3,)),
        yaw_rate=rng.normal(size=batch),
        joint_pos=rng.normal(size=batch + (12,)),
        standing_pose=rng.normal(size=(12,)),
        prev_action=rng.normal(size=batch + (12,)),
    )


def test_layout_sizes_and_slices():
    lay = ob.DEFAULT_LAYOUT
    assert lay.step_size == 36 and lay.size == 540 and lay.history == 15
    assert lay.slices == {"design": slice(0, 5), "command": slice(5, 8), "gravity": slice(8, 11),
                          "yaw_rate": slice(11, 12), "joint_pos": slice(12, 24), "prev_action": slice(24, 36)}
    assert lay.flat_slice("command", 2) == slice(77, 80)
    assert ob.ACTUATOR_NAMES[4] == "FR_hip_pitch" and len(ob.ACTUATOR_NAMES) == 12


def test_layout_round_trip_and_refusals():
    lay = ob.DEFAULT_LAYOUT
    assert ob.ObsLayout.from_dict(lay.to_dict()) == lay
    with pytest.raises(ValueError, match="unknown key"):
        ob.ObsLayout.from_dict({**lay.to_dict(), "noise": 0.1})
    with pytest.raises(ValueError, match="missing"):
        ob.ObsLayout.from_dict({"names": ["a"], "sizes": [1], "version": "x"})
    with pytest.raises(ValueError, match="sizes"):
        ob.ObsLayout.from_dict({**lay.to_dict(), "sizes": [5, 3, 3, 1, 12, "12"]})


def test_gravity_upright_and_pitched():
    assert np.allclose(ob.gravity_in_body(np, np.array([1.0, 0, 0, 0])), [0, 0, -1])
    c = math.cos(math.pi / 4)
    # +90° about y: body x points down, so gravity reads +x in the body frame
    assert np.allclose(ob.gravity_in_body(np, np.array([c, 0, c, 0])), [1, 0, 0], atol=1e-12)
    # +90° about x (roll): body y points up, so gravity reads -y in the body frame
    g = ob.gravity_in_body(np, np.array([c, c, 0, 0]))
    assert np.allclose(g, [0, -1, 0], atol=1e-12)
    # an unnormalised quaternion gives a unit vector
    assert np.linalg.norm(ob.gravity_in_body(np, np.array([2.0, 0.3, -0.4, 0.1]))) == pytest.approx(1.0)


def test_step_order_and_standing_offset():
    rng = np.random.default_rng(0)
    x = _inputs(rng)
    step = ob.step_observation(np, **x)
    s = ob.DEFAULT_LAYOUT.slices
    assert step.shape == (36,)
    assert np.array_equal(step[s["design"]], x["design"])
    assert np.array_equal(step[s["yaw_rate"]], [x["yaw_rate"]])
    assert np.allclose(step[s["joint_pos"]], x["joint_pos"] - x["standing_pose"])
    assert np.array_equal(step[s["prev_action"]], x["prev_action"])


def test_batch_broadcasts_a_single_design():
    rng = np.random.default_rng(1)
    step = ob.step_observation(np, **_inputs(rng, (7,)))
    assert step.shape == (7, 36)
    assert np.allclose(step[:, :5], [0.86, 1.02, 1.28, 33.0, 6.0])


def test_wrong_block_size_refused():
    x = _inputs(np.random.default_rng(2))
    x["command"] = np.zeros(2)
    with pytest.raises(ValueError, match="command"):
        ob.step_observation(np, **x)


def test_history_newest_first_and_flat_order():
    h = ob.fill_history(np, np.zeros(36))
    assert h.shape == (15, 36)
    for k in range(1, 17):
        h = ob.push_history(np, h, np.full(36, float(k)))
    flat = ob.flat(h)
    assert flat.shape == (540,)
    assert flat[0] == 16 and flat[36] == 15 and flat[-1] == 2  # newest first, oldest dropped
    assert ob.noise_mask()[:5].sum() == 0 and ob.noise_mask()[5:].min() == 1


def test_numpy_and_jax_agree():
    jax = pytest.importorskip("jax")
    jnp = jax.numpy
    rng = np.random.default_rng(3)
    x = {k: np.asarray(v, np.float32) for k, v in _inputs(rng, (4,)).items()}
    quat = rng.normal(size=(4, 4)).astype(np.float32)
    x["gravity"] = ob.gravity_in_body(np, quat)
    xj = {k: jnp.asarray(v) for k, v in x.items()}
    xj["gravity"] = ob.gravity_in_body(jnp, jnp.asarray(quat))
    hist_np = ob.push_history(np, ob.fill_history(np, ob.step_observation(np, **x)), ob.step_observation(np, **x) * 2)

    @jax.jit
    def build(inputs):
        step = ob.step_observation(jnp, **inputs)
        return ob.flat(ob.push_history(jnp, ob.fill_history(jnp, step), step * 2))

    out = np.asarray(build(xj))
    assert out.shape == (4, 540)
    assert np.allclose(out, ob.flat(hist_np), atol=1e-6)
