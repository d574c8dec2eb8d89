"""The physics-backend switch without MuJoCo Warp (CI): names, refusals, and AutoReset's merge of a
state that merges itself. The MJWarp-against-MJX-JAX check is tests/env/test_warp_backend.py (opt-in)."""

import importlib.util
import re

import numpy as np
import pytest
from typer.testing import CliRunner

from codesign.cli import app
from codesign.env import backend as backend_lib
from codesign.env.config import EnvConfig, EnvConfigError

runner = CliRunner()


def one_line(text: str) -> str:
    return re.sub(r"\s+", " ", text)


def test_backend_is_an_env_setting_with_jax_the_default():
    assert EnvConfig().backend == "jax"
    assert EnvConfig.from_dict({"backend": "warp"}).backend == "warp"
    with pytest.raises(EnvConfigError, match="env.backend = 'torch' is unknown; allowed: jax, warp"):
        EnvConfig.from_dict({"backend": "torch"})
    with pytest.raises(EnvConfigError, match="must be a string"):
        EnvConfig.from_dict({"backend": 1})


def test_warp_without_warp_lang_is_one_line_naming_the_pip_command(monkeypatch):
    real = importlib.util.find_spec
    monkeypatch.setattr(importlib.util, "find_spec", lambda name, *a: None if name == "warp" else real(name, *a))
    with pytest.raises(backend_lib.BackendError) as err:
        backend_lib.require("warp")
    assert "needs warp-lang, which is not installed" in str(err.value)
    assert "pip install 'dogger-codesign[warp]'" in str(err.value) and "warp-lang==1.19.0" in str(err.value)
    backend_lib.require("jax")  # always runs
    with pytest.raises(backend_lib.BackendError, match="unknown; allowed: jax, warp"):
        backend_lib.require("cuda")


@pytest.mark.skipif(importlib.util.find_spec("warp") is not None, reason="warp-lang is installed here")
def test_cli_refuses_warp_before_anything_compiles(tmp_path):
    out = tmp_path / "run"
    result = runner.invoke(app, ["train", "--preset", "smoke", "--backend", "warp", "--out", str(out)])
    assert result.exit_code == 2
    assert "needs warp-lang, which is not installed: pip install" in one_line(result.output)
    assert not out.exists()  # refused before the run folder (or any compile)
    result = runner.invoke(app, ["train", "--preset", "smoke", "--backend", "torch", "--out", str(out)])
    assert result.exit_code == 2 and "env.backend = 'torch' is unknown" in one_line(result.output)


def test_autoreset_merges_a_self_merging_state_as_a_whole():
    """MJX-Warp's Data keeps buffers shared by all envs (the contact pool): a leaf-wise `where` under
    vmap would give them an env axis, so `_select` hands such a node its own `where`."""
    jax = pytest.importorskip("jax")
    import jax.numpy as jnp
    from flax import struct

    from codesign.ppo.wrappers import _select

    @struct.dataclass
    class Pooled:
        per_env: jax.Array
        shared: jax.Array

        def where(self, done, other):
            return Pooled(per_env=jnp.where(done, other.per_env, self.per_env), shared=self.shared)

    fresh = {"obs": jnp.ones(3), "data": Pooled(per_env=jnp.ones(2), shared=jnp.full(5, 7.0))}
    stepped = {"obs": jnp.zeros(3), "data": Pooled(per_env=jnp.zeros(2), shared=jnp.arange(5.0))}
    done = jnp.array([True, False])
    batched_fresh = {"obs": jnp.stack([fresh["obs"]] * 2), "data": Pooled(jnp.stack([fresh["data"].per_env] * 2),
                                                                          fresh["data"].shared)}
    batched_stepped = {"obs": jnp.stack([stepped["obs"]] * 2),
                       "data": Pooled(jnp.stack([stepped["data"].per_env] * 2), stepped["data"].shared)}
    out = jax.vmap(_select, in_axes=(0, {"obs": 0, "data": Pooled(0, None)}, {"obs": 0, "data": Pooled(0, None)}),
                   out_axes={"obs": 0, "data": Pooled(0, None)})(done, batched_fresh, batched_stepped)
    np.testing.assert_array_equal(out["obs"], [[1, 1, 1], [0, 0, 0]])
    np.testing.assert_array_equal(out["data"].per_env, [[1, 1], [0, 0]])
    np.testing.assert_array_equal(out["data"].shared, np.arange(5.0))  # the stepped pool, unbatched
    # a leaf-wise merge of the same node would have given the pool an env axis
    leafwise = jax.vmap(lambda d, a, b: jax.tree.map(lambda x, y: jnp.where(d, x, y), a, b),
                        in_axes=(0, Pooled(0, None), Pooled(0, None)))(done, batched_fresh["data"],
                                                                       batched_stepped["data"])
    assert leafwise.shared.shape == (2, 5)
