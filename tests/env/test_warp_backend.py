"""MuJoCo Warp (on Warp's CPU device) against MJX-JAX: the env's model/field plumbing on a few steps.

Opt-in (marker `warp`): needs warp-lang (`pip install 'dogger-codesign[warp]'`) and
DOGGER_TEST_WARP=1. Cost on this 2-core machine: the first run compiles every MJWarp kernel for
the CPU (~3 min; cached in ~/.cache/warp, then ~50 s for the warp half) plus MJX-JAX's compile of the
env's reset and step, which dominates: 12 min 31 s and 19 min 12 s in all (two runs on 2026-12-18,
the cores shared with five other engineers' runs, load 6-12), 1.7 GB peak memory. Run it as
    DOGGER_TEST_WARP=1 python -m pytest -m warp tests/env/test_warp_backend.py
"""

import os

import numpy as np
import pytest

pytestmark = [
    pytest.mark.warp,
    pytest.mark.skipif(os.environ.get("DOGGER_TEST_WARP") != "1",
                       reason="opt-in: DOGGER_TEST_WARP=1 (minutes of MJWarp kernel compilation on a CPU)"),
]

N, STEPS = 4, 10
# qpos after up to STEPS control steps (50 physics steps): MJWarp's Newton solver stops at its
# tolerance or at 2 iterations, the env's JAX step always runs both; float32 either way. Measured on
# 2026-12-18: joints within 3.7e-3 rad (1.8e-3 at step 10); the torso position drifts apart about
# linearly, 2.4e-4 m at step 10 (a 1.2 mm/s velocity difference), its height within 2e-5 m.
QPOS_TOL = 5e-3  # any coordinate (joints, rad)
TORSO_TOL = 1e-3  # torso position, m


def _rollout(backend: str):
    jax = pytest.importorskip("jax")
    import jax.numpy as jnp

    from codesign.env.config import EnvConfig
    from codesign.env.quadruped import QuadrupedEnv
    from codesign.ppo.wrappers import AutoReset, EpisodeWrapper

    env = QuadrupedEnv(EnvConfig(design_bank_size=16, backend=backend), seed=3, worlds=N)
    wrapped = AutoReset(EpisodeWrapper(env, 1000))
    reset, step = jax.jit(jax.vmap(wrapped.reset)), jax.jit(jax.vmap(wrapped.step))
    state = reset(jax.random.split(jax.random.PRNGKey(0), N))
    rng = np.random.default_rng(0)
    qpos = [np.asarray(state.pipeline_state.qpos)]
    for _ in range(STEPS):
        state = step(state, jnp.asarray(rng.uniform(-0.3, 0.3, (N, 12)), dtype=jnp.float32))
        qpos.append(np.asarray(state.pipeline_state.qpos))
    return env, state, np.stack(qpos)


@pytest.fixture(scope="module")
def both():
    pytest.importorskip("warp")
    from codesign.env.backend import require

    require("warp", allow_cpu=True)
    return {backend: _rollout(backend) for backend in ("warp", "jax")}


def test_warp_steps_the_same_designs_as_jax(both):
    (env_w, state_w, q_w), (env_j, state_j, q_j) = both["warp"], both["jax"]
    np.testing.assert_array_equal(np.asarray(state_w.info.env.bank_index), np.asarray(state_j.info.env.bank_index))
    assert len(set(np.asarray(state_w.info.env.bank_index).tolist())) > 1  # several designs in the batch
    # each env stands at its own design's height: the per-env fields reached MJWarp
    heights = q_w[0, :, 2]
    assert np.ptp(heights) > 1e-3
    np.testing.assert_allclose(q_w[0], q_j[0], atol=1e-5)  # reset: mjx.forward of the same pose
    assert np.isfinite(q_w).all() and not np.asarray(state_w.done).any()
    err = np.abs(q_w - q_j).max()
    assert err < QPOS_TOL, f"max |qpos_warp - qpos_jax| over {STEPS} steps = {err:.2e}"
    torso = np.abs(q_w[..., :3] - q_j[..., :3]).max()
    assert torso < TORSO_TOL, f"max torso position difference over {STEPS} steps = {torso:.2e} m"
    # the envs moved (the comparison is not of standing still)
    assert np.abs(q_j[-1] - q_j[0]).max() > 10 * QPOS_TOL


def test_warp_state_keeps_one_contact_pool_for_all_envs(both):
    from codesign.env.backend import buffer_sizes
    from codesign.env.quadruped import stepping_model

    env_w, state_w, _ = both["warp"]
    data = state_w.pipeline_state
    contacts, _ = buffer_sizes(stepping_model(env_w.model, env_w.config))
    assert data._impl.contact__pos.shape == (contacts * N, 3)  # shared, not given an env axis
    assert data.qpos.shape == (N, env_w.model.nq)
    assert 0 < int(np.asarray(data._impl.nacon).ravel()[0]) <= contacts * N


def test_the_agreement_bench_passes_on_a_short_episode(tmp_path):
    """bench/backend_agreement.py as the GPU runs it, shortened: the four named designs on MJX-JAX
    then MJWarp (CPU device), task-1 CoT within 2 %, loops under 1 mm (measured 2026-12-18 over 100
    steps: |dCoT| <= 0.83 %, widest loop 0.79 mm on d2star, Spearman 1.0)."""
    import json
    import subprocess
    import sys
    from pathlib import Path

    root = Path(__file__).resolve().parents[2]
    out = tmp_path / "agree.json"
    r = subprocess.run([sys.executable, str(root / "bench/backend_agreement.py"), str(root / "codesign/policies/universal"),
                        "--random", "0", "--steps", "100", "--walk-seconds", "2", "--json", str(out)],
                       env={**os.environ, "DOGGER_WARP_CPU": "1"}, capture_output=True, text=True, timeout=1800)
    assert r.returncode == 0, r.stdout[-2000:] + r.stderr[-2000:]
    rows = json.loads(out.read_text())["rows"]
    assert len(rows) == 4 and all(row["ok"] for row in rows)
    assert max(abs(row["cot_rel"]) for row in rows) <= 0.02
    assert all(40 < row["warp"]["task"]["cot"] < 200 for row in rows)
