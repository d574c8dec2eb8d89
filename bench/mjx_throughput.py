"""MJX env steps/s of the Dogger model at 8192 envs, each env with its own design.

Same method as ../shared/bench/mjx_throughput.py (one env step = 5 physics steps of 4 ms, unroll 20,
median of 5 rollouts, standing controls + N(0, 0.05) noise held constant), so the two can run in one
command on one GPU and be divided. Two variants: `dogger_universal` vmaps over per-env design fields
(what training does), `dogger_nominal` shares one model (the anchor's set-up); both are the model as
built. `dogger_env` is `dogger_universal` stepped as the training env steps it
(`codesign.env.quadruped.stepping_model`: sensors off, joint ranges as terminations instead of limit
rows; `codesign.env.physics.step`: the solver's Newton iterations unrolled): the physics rate the
trainer sees. `dogger_env_loop` is the same with `mjx.step` (the iterations in a while loop).

`--backend warp` runs the same variants on MuJoCo Warp through MJX (codesign/env/backend.py: the
model put with impl="warp", the same per-env design fields, `mjx.step` as the step, so `env` and
`env_loop` are one variant there); `--backend jax,warp` runs both, one after the other, and prints
the ratios warp / jax per variant and batch.

Run: python bench/mjx_throughput.py [--backend jax|warp|jax,warp] [--anchor ../shared/bench/mjx_throughput.py]
     (env BATCHES="8192")
With --anchor, the anchor script runs afterwards in subprocesses of the same command (MODELS=dogger_connect,
same BATCHES) twice: with its own solver settings (1 Newton iteration, 5 line-search: ~1.5 % of its envs
go NaN, FINDINGS.md) and with ours (2 / 4, which keep every loop closed); the ratios ours / anchor
`connect` are printed per batch size. SOLVER="it,ls" overrides our model's settings too;
VARIANTS="env,universal" picks variants; DISABLE="EQUALITY,CONTACT" (mjtDisableBit names without
mjDSBL_) switches parts of the physics off in ours, to see what each costs.
"""

from __future__ import annotations

import contextlib
import io
import argparse
import os
import re
import subprocess
import sys
import time

import numpy as np

with contextlib.redirect_stdout(io.StringIO()):
    import jax
    import jax.numpy as jnp
    import mujoco
    from mujoco import mjx

from geometry.design import BOX_HIGH, BOX_LOW, Design
from codesign.env import backend as backend_lib
from codesign.env import physics
from codesign.env.config import EnvConfig
from codesign.env.quadruped import stepping_model
from mjcf_builder.fields import design_fields, mjx_batched, nominal_model

BATCHES = [int(b) for b in os.environ.get("BATCHES", "8192").split(",")]
SUBSTEPS, UNROLL, REPS = 5, 20, 5


def _rollout_fn(step_model, in_axes, step=mjx.step):
    def env_step(model, dd):
        def sub(x, _):
            return step(model, x), None
        dd, _ = jax.lax.scan(sub, dd, None, length=SUBSTEPS)
        return dd

    vstep = jax.vmap(env_step, in_axes=(in_axes, 0))

    @jax.jit
    def rollout(model, dd):
        def body(d, _):
            d = vstep(model, d)
            return d, d.qpos[:, 2]
        return jax.lax.scan(body, dd, None, length=UNROLL)

    return rollout


def solver_of(m: mujoco.MjModel) -> str:
    return f"{m.opt.iterations},{m.opt.ls_iterations}"


def bench(name: str, batch: int, universal: bool, as_env: bool = False, step=mjx.step,
          backend: str = "jax") -> tuple[float, float, int]:
    m = nominal_model()
    if as_env:
        m = stepping_model(m, EnvConfig())
    if os.environ.get("SOLVER"):
        m.opt.iterations, m.opt.ls_iterations = (int(x) for x in os.environ["SOLVER"].split(","))
    for flag in filter(None, os.environ.get("DISABLE", "").split(",")):  # e.g. DISABLE=EQUALITY: cost breakdown
        m.opt.disableflags |= getattr(mujoco.mjtDisableBit, f"mjDSBL_{flag}")
    warp = backend == "warp"
    mx = backend_lib.put_model(m, "warp") if warp else mjx.put_model(m)
    if warp:  # MJWarp's whole step; Data from the MjModel with contact/constraint pools for `batch` envs
        step, template = mjx.step, backend_lib.data_template(m, "warp", batch)
    rng = np.random.default_rng(0)
    designs = np.array([Design.from_box(rng.uniform(BOX_LOW, BOX_HIGH)).as_vector() for _ in range(batch)])
    fields, _ = design_fields(designs)
    if universal and warp:
        present = backend_lib.device_fields(mx, fields, "warp")
        model = mx.tree_replace(present)
        axes = jax.tree_util.tree_map(lambda _: None, mx).tree_replace(dict.fromkeys(present, 0))
        qpos = jnp.asarray(fields["key_qpos"][:, 0], dtype=jnp.float32)
        ctrl = jnp.asarray(fields["key_ctrl"][:, 0], dtype=jnp.float32)
    elif universal:
        model, axes = mjx_batched(mx, fields)
        qpos = jnp.asarray(fields["key_qpos"][:, 0], dtype=jnp.float32)
        ctrl = jnp.asarray(fields["key_ctrl"][:, 0], dtype=jnp.float32)
    else:
        model, axes = mx, None
        qpos = jnp.tile(jnp.asarray(m.key_qpos[0], dtype=jnp.float32), (batch, 1))
        ctrl = jnp.tile(jnp.asarray(m.key_ctrl[0], dtype=jnp.float32), (batch, 1))
    keys = jax.random.split(jax.random.PRNGKey(0), batch)
    fresh = (lambda: template) if warp else (lambda: mjx.make_data(m))
    make = jax.vmap(lambda q, c, k: fresh().replace(qpos=q, ctrl=c + 0.05 * jax.random.normal(k, c.shape)))
    dd = make(qpos, ctrl, keys)
    rollout = _rollout_fn(model, axes, step)
    t0 = time.perf_counter()
    dd, z = rollout(model, dd)
    jax.block_until_ready(z)
    compile_s = time.perf_counter() - t0
    times = []
    for _ in range(REPS):
        t0 = time.perf_counter()
        dd, z = rollout(model, dd)
        jax.block_until_ready(z)
        times.append(time.perf_counter() - t0)
    sps = batch * UNROLL / float(np.median(times))
    nan = int(jnp.isnan(z[-1]).sum())
    if warp:
        name = f"{name}@warp"
    print(f"{name:16s} B={batch:6d} env_steps/s={sps:12.0f}  compile={compile_s:6.1f}s  "
          f"mean_torso_z={float(jnp.nanmean(z[-1])):.3f}  nan_envs={nan}", flush=True)
    return sps, compile_s, nan


def run_anchor(path: str, solver: str | None) -> dict[int, float]:
    """The anchor's `dogger_connect` env steps/s per batch, from its own output (same GPU, same command)."""
    env = dict(os.environ, MODELS="dogger_connect", BATCHES=",".join(map(str, BATCHES)), PYTHONUNBUFFERED="1")
    env.pop("SOLVER", None)
    if solver:
        env["SOLVER"] = solver
    proc = subprocess.run([sys.executable, path], env=env, capture_output=True, text=True, check=False)
    print(proc.stdout, proc.stderr[-2000:] if proc.returncode else "", flush=True)
    found = re.findall(r"^dogger_connect\s+B=\s*(\d+) env_steps/s=\s*([\d.]+)", proc.stdout, flags=re.M)
    return {int(b): float(v) for b, v in found}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--anchor", help="path of ../shared/bench/mjx_throughput.py to run after ours")
    parser.add_argument("--backend", default="jax", help="jax, warp or jax,warp (in that order of the list)")
    args = parser.parse_args()
    backends = args.backend.split(",")
    for b in backends:
        backend_lib.require(b)  # one line and exit 2 below when warp cannot run here
    m = nominal_model()
    ours_solver = os.environ.get("SOLVER") or solver_of(m)
    print("jax", jax.__version__, "devices", jax.devices(), "mujoco", mujoco.__version__,
          "solver (iterations,ls_iterations)", ours_solver, flush=True)
    if "warp" in backends:
        import warp

        print("warp-lang", warp.__version__, flush=True)
    variants = {"universal": (True, False), "nominal": (False, False), "env": (True, True, physics.step),
                "env_loop": (True, True, mjx.step)}
    if os.environ.get("VARIANTS"):
        variants = {k: variants[k] for k in os.environ["VARIANTS"].split(",")}
    by_backend = {}
    for be in backends:
        names = [k for k in variants if not (be == "warp" and k == "env_loop" and "env" in variants)]
        by_backend[be] = {b: {k: bench(f"dogger_{k}", b, *variants[k], backend=be)[0] for k in names}
                          for b in BATCHES}
    if len(by_backend) == 2:
        print("\nwarp / jax, env steps/s")
        for b in BATCHES:
            for k, w in by_backend["warp"][b].items():
                j = by_backend["jax"][b].get(k)
                print(f"  {k:10s} B={b:6d}  jax {j:10.0f}  warp {w:10.0f}  ratio {w / j:.2f}")
    ours = by_backend[backends[0]]
    if not args.anchor:
        return
    anchors = {"anchor's own 1,5": run_anchor(args.anchor, None), f"ours {ours_solver}": run_anchor(args.anchor, ours_solver)}
    print("\nanchor solver      batch  anchor_connect  " + "  ".join(f"{k:>9s} {k + '/anchor':>16s}" for k in variants))
    for label, anchor in anchors.items():
        for b, row in ours.items():
            a = anchor.get(b)
            cells = "  ".join(f"{row[k]:9.0f} {'-' if a is None else f'{row[k] / a:.2f}':>16s}" for k in variants)
            print(f"{label:17s}  {b:6d}  {'failed' if a is None else f'{a:.0f}':>14s}  {cells}")


if __name__ == "__main__":
    try:
        main()
    except backend_lib.BackendError as exc:
        print(f"error: {exc}", file=sys.stderr)
        sys.exit(2)
