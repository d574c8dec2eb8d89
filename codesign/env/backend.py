"""The physics backend of the env: MJX's JAX implementation (default) or MuJoCo Warp (`env.backend`).

Only how the model is put on the device and stepped differs; the model, the per-env design fields
and everything the env computes around the step are the same. MJX 3.17 calls MuJoCo Warp as
`mjx.put_model(m, impl="warp")`: it ships its own copy of MJWarp (`mujoco.mjx.third_party.mujoco_warp`)
and needs only the `warp-lang` package (`pip install 'dogger-codesign[warp]'`; the `mujoco-warp`
package is not used). What changes under "warp":

- The step is `mjx.step` (MJWarp's whole step, one FFI call, its Newton iterations in its own loop
  with the tolerance exit) instead of `codesign.env.physics.step`: MJX's stage functions
  (`fwd_position`, `solve`, ...) exist for the JAX implementation only.
- `mjx.Data` is made from the MjModel with fixed buffer sizes: contacts live in one pool shared by
  every env of a vmapped call (`naconmax`, sized here as the MJX-JAX contact count of the model times
  `worlds`, the largest batch the env is stepped at, so it cannot overflow) and constraint rows per env
  (`njmax`, MJX-JAX's row count, an upper bound). Those pool fields are not batched: a vmap leaves them
  shared, and a state merge must go through `mjx.Data.where` (AutoReset does).
- Per-env model fields are passed with a leading env axis, as for JAX; MJWarp reads world `i`'s row.
  Fields MJWarp does not have (`dof_M0`, `actuator_length0`: its step never reads them) are not
  carried; `dof_length` is one array for all worlds in MJWarp and read only by island sleeping (off
  in this model), so it is not carried either; any other field MJWarp cannot batch is refused.
- One device only (the shared pools are not split over a mesh).

`require(backend)` checks, before anything compiles, that the backend can run here.
"""

from __future__ import annotations

import contextlib
import dataclasses
import importlib.util
import io
import os

import numpy as np

BACKENDS = ("jax", "warp")
WARP_PIN = "warp-lang==1.19.0"
INSTALL_HINT = f"pip install 'dogger-codesign[warp]' (or: pip install {WARP_PIN})"
# Set to 1 to run the warp backend on Warp's CPU device (development and tests: slow, and the first
# run compiles every MJWarp kernel for the CPU, minutes on 2 cores; cached in ~/.cache/warp).
CPU_FLAG = "DOGGER_WARP_CPU"
# MJWarp keeps these as one array for all worlds; the step does not read them (see the docstring).
WARP_SHARED_UNREAD = {"dof_length": "read only by MJWarp's island sleeping, which the model leaves off"}


class BackendError(ValueError):
    """The backend asked for cannot run here (a missing package or device)."""


def check_name(backend: str) -> str:
    if backend not in BACKENDS:
        raise BackendError(f"backend = {backend!r} is unknown; allowed: {', '.join(BACKENDS)}")
    return backend


def require(backend: str, *, allow_cpu: bool | None = None) -> None:
    """Refuse, with one line naming what is missing and how to get it, a backend that cannot run.

    "warp" needs warp-lang importable and a CUDA GPU that both JAX and Warp see; with `allow_cpu`
    (default: the DOGGER_WARP_CPU=1 environment variable) Warp's CPU device is accepted instead.
    """
    check_name(backend)
    if backend == "jax":
        return
    if importlib.util.find_spec("warp") is None:
        raise BackendError(f"the warp backend needs warp-lang, which is not installed: {INSTALL_HINT}")
    wp = _warp()
    with contextlib.redirect_stdout(io.StringIO()):
        import mujoco.mjx.warp as mjxw
    if not mjxw.WARP_INSTALLED or mjxw.mujoco_warp is None:
        raise BackendError(f"the warp backend: MJX could not load warp-lang {wp.__version__} "
                           f"(mujoco-mjx needs a compatible one: {INSTALL_HINT})")
    import jax

    if allow_cpu is None:
        allow_cpu = os.environ.get(CPU_FLAG, "") == "1"
    has_gpu = any(d.platform == "gpu" for d in jax.devices())
    warp_gpu = wp.get_cuda_device_count() > 0
    if has_gpu and warp_gpu:
        return
    if allow_cpu:
        return
    missing = "JAX sees no CUDA GPU (install jax[cuda12] on a machine with one)" if not has_gpu else \
        "Warp sees no CUDA device (NVIDIA driver not found)"
    raise BackendError(f"the warp backend needs an NVIDIA GPU: {missing}; set {CPU_FLAG}=1 to run MJWarp on "
                       "Warp's CPU device (development only: slow, minutes of kernel compilation)")


def _warp():
    """warp, imported with its start-up banner and kernel-load lines kept off stdout."""
    with contextlib.redirect_stdout(io.StringIO()):
        import warp as wp

        wp.config.log_level = wp.LOG_WARNING
        wp.init()
    return wp


def put_model(m, backend: str):
    """`m` (an MjModel, already the stepping model) on the device for `backend`."""
    with contextlib.redirect_stdout(io.StringIO()):
        from mujoco import mjx
    if check_name(backend) == "jax":
        return mjx.put_model(m)
    _warp()
    with contextlib.redirect_stdout(io.StringIO()):
        mx = mjx.put_model(m, impl="warp")
        from mujoco.mjx.third_party.mujoco_warp._src.types import OverflowType
    # MJWarp prints a line per env and step when the solver stops at opt.iterations without reaching
    # the tolerance; the env asks for a fixed count (2), as its JAX step runs, so that is the design,
    # not an overflow. Warnings of real overflows (contacts, constraint rows) stay on.
    impl = mx.opt._impl  # noqa: SLF001
    impl = impl.replace(warn_overflow=int(impl.warn_overflow) & ~int(OverflowType.ITERATIONS))
    return mx.replace(opt=mx.opt.replace(_impl=impl))


def buffer_sizes(m) -> tuple[int, int]:
    """(contacts, constraint rows) one env can have: MJX-JAX's static counts for the model."""
    import jax
    with contextlib.redirect_stdout(io.StringIO()):
        from mujoco import mjx

    d = mjx.make_data(m, impl="jax", device=jax.devices("cpu")[0])
    return int(d._impl.contact.dist.shape[0]), int(d._impl.efc_J.shape[0])


def data_template(m, backend: str, worlds: int):
    """The initial `mjx.Data` for "warp" (pools for `worlds` envs); None for "jax" (made per env)."""
    if check_name(backend) == "jax":
        return None
    if worlds < 1:
        raise ValueError(f"worlds = {worlds} must be >= 1")
    with contextlib.redirect_stdout(io.StringIO()):
        from mujoco import mjx
    contacts, rows = buffer_sizes(m)
    _warp()
    with contextlib.redirect_stdout(io.StringIO()):
        return mjx.make_data(m, impl="warp", naconmax=max(contacts, 1) * worlds, njmax=max(rows, 1))


def step_fn(backend: str):
    """One physics step `(mjx.Model, mjx.Data) -> mjx.Data` for `backend`."""
    if check_name(backend) == "jax":
        from codesign.env import physics

        # looked up when traced (bench/step_variants.py swaps it); traced once per process (physics.py)
        return lambda m, d: physics.traced_once(physics.step)(m, d)
    with contextlib.redirect_stdout(io.StringIO()):
        from mujoco import mjx
    return mjx.step


def device_fields(mx, fields: dict[str, np.ndarray], backend: str) -> dict:
    """The per-env model fields (N, ...) the step varies, as device arrays of `mx`'s dtypes.

    "jax": the fields that are arrays of `mx` (not static metadata), as they come. "warp": only those
    MJWarp batches over worlds, each row shaped as `mx`'s field (cam_mat0: rows of 9, (3, 3) in MJX);
    see the module docstring for the fields left out.
    """
    import jax
    import jax.numpy as jnp

    if check_name(backend) == "jax":
        return {k: jnp.asarray(v, dtype=getattr(mx, k).dtype) for k, v in fields.items()
                if isinstance(getattr(mx, k, None), jax.Array)}
    public = {f.name for f in dataclasses.fields(mx)}
    batchable = _warp_batch_dims()
    out = {}
    for k, v in fields.items():
        if k not in public or k not in batchable:
            continue  # not an MJX model field, or one MJWarp does not have (its step never reads it)
        cur = getattr(mx, k)
        if not isinstance(cur, jax.Array):
            continue  # static metadata of the model (keyframes): the step does not take it per env
        if not batchable[k]:  # MJWarp holds one array for all worlds
            if k not in WARP_SHARED_UNREAD and not np.allclose(v, np.asarray(cur)[None]):
                raise BackendError(f"the warp backend cannot vary model field {k} per env "
                                   "(MJWarp holds one for all worlds)")
            continue
        v = np.asarray(v)
        if v.shape[1:] != cur.shape:
            v = v.reshape((len(v),) + cur.shape)
        out[k] = jnp.asarray(v, dtype=cur.dtype)
    return out


def _warp_batch_dims() -> dict[str, bool]:
    """MJX's table of MJWarp model fields: name -> whether it can carry one row per world."""
    with contextlib.redirect_stdout(io.StringIO()):
        from mujoco.mjx.warp import types as mjxw_types
    batch, ndim = mjxw_types._BATCH_DIM["Model"], mjxw_types._NDIM["Model"]  # noqa: SLF001
    return {k: bool(batch.get(k, False)) for k in ndim}


__all__ = ["BACKENDS", "BackendError", "require", "put_model", "data_template", "step_fn", "device_fields",
           "buffer_sizes", "CPU_FLAG", "INSTALL_HINT"]
