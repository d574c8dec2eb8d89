"""The MJX env over the second design space (hips_and_feet): its bank carries each design's hip spacing
and foot radius in the model fields, the policy observes 8 design entries by the sampling box, and
the spring and feet read the design's own numbers. The thesis's env is unchanged (its observation
stays raw; tests/env/test_quadruped.py)."""

import numpy as np
import pytest

jax = pytest.importorskip("jax")
import jax.numpy as jnp  # noqa: E402

from codesign.env.config import EnvConfig  # noqa: E402
from codesign.env.quadruped import QuadrupedEnv  # noqa: E402
from geometry import Design  # noqa: E402
from geometry.space import load_space  # noqa: E402
from mjcf_builder import names  # noqa: E402
from mjcf_builder.fields import design_fields  # noqa: E402

SPACE = load_space("hips_and_feet")


@pytest.fixture(scope="module")
def env():
    return QuadrupedEnv(EnvConfig(design_space="hips_and_feet", design_bank_size=16), seed=2)


def test_the_bank_holds_designs_of_the_space_with_their_own_fields(env):
    bank = env.bank
    assert bank.values.shape == (16, 8) and bank.designs.shape == (16, 5)
    assert SPACE.feasible(bank.values).all()
    assert np.array_equal(bank.designs, SPACE.quantities(bank.values))
    assert len(np.unique(bank.values[:, 5:], axis=0)) == 16  # hips and feet drawn per design
    fields, _ = design_fields([Design.from_vector(v.tolist(), SPACE) for v in bank.values[:3]],
                              torso=None)
    m = env.model
    foot, hip = m.geom(names.foot_geom("RL")).id, m.body(names.body("FL", "hip")).id
    assert np.allclose(bank.fields["geom_size"][:, foot, 0], bank.values[:, 7] / 1000, rtol=0, atol=1e-15)
    assert np.allclose(bank.fields["body_pos"][:, hip, :2], bank.values[:, 5:7] / 1000, rtol=0, atol=1e-15)
    # torso randomisation aside, the bank's rows are the fields of its designs
    for k in ("geom_size", "body_pos", "eq_data", "key_qpos"):
        assert np.array_equal(bank.fields[k][:3], fields[k]), k


def test_the_policy_observes_eight_design_entries_by_the_box(env):
    assert env.layout.sizes[0] == 8 and env.layout.step_size == 36 + 3
    assert env.observation_size == 15 * 39 == 540 + 15 * 3
    mask = np.asarray(env._noise_mask)
    assert mask.shape == (39,) and (mask[:8] == 0).all() and (mask[8:] == 1).all()
    seen = np.asarray(env.design_observation(jnp.asarray(env.bank.values, jnp.float32)))
    assert np.allclose(seen, SPACE.observe(env.bank.values), atol=1e-6)  # float32 of the float64 map
    assert seen.min() >= 0.0 and seen.max() <= 1.0
    corners = np.array([SPACE.box_low, SPACE.box_high])
    assert np.allclose(np.asarray(env.design_observation(jnp.asarray(corners, jnp.float32))),
                       [[0.0] * 8, [1.0] * 8], rtol=0, atol=2e-7)


def test_spring_and_feet_read_the_design_s_own_numbers(env):
    v = jnp.asarray(env.bank.values[3], jnp.float32)
    assert float(env._wheel(v)) == pytest.approx(env.bank.values[3, 3], rel=1e-6)
    assert float(env._offset(v)) == pytest.approx(env.bank.values[3, 4], rel=1e-6)
    row = env.row(3)
    radius = np.asarray(env._feet_radius(row["fields"]))
    assert radius.shape == (4,) and np.allclose(radius, env.bank.values[3, 7] / 1000, rtol=1e-6)
    thesis = QuadrupedEnv(EnvConfig(design_bank_size=2), seed=0)
    assert thesis._feet_radius(thesis.row(0)["fields"]) == 0.020  # the spec's, as before design spaces
    assert thesis.observation_size == 540


@pytest.mark.slow
def test_a_reset_observes_the_design_of_its_bank_row(env):
    state = jax.jit(env.reset_at)(jax.random.PRNGKey(1), jnp.asarray(5))
    assert state.obs.shape == (env.observation_size,)
    step = np.asarray(state.obs).reshape(15, 39)
    assert np.allclose(step[0, :8], SPACE.observe(env.bank.values[5]), atol=1e-6)
    assert np.array_equal(step[0], step[-1])  # the history is filled with the first step
    assert np.asarray(state.info.design).tolist() == np.asarray(env.bank.values[5], np.float32).tolist()
    assert abs(float(state.pipeline_state.qpos[2]) - env.bank.height[5]) < 1e-6
