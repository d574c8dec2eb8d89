"""One physics step of the env: `mjx.step` with the constraint solver's Newton iterations unrolled.

`mjx.solve` runs its Newton iterations in a `lax.while_loop` whenever the model asks for more than
one (ours asks for 2: docs/model.md, converged within 0.5 % of 8 in CoT). Under `vmap` that loop
runs until every env has stopped, and on a GPU each of its trips waits for the device to report
the loop condition, five times per 20 ms control step. Here the same stages run through MJX's
public functions and the solver is called once per iteration with `iterations = 1`, which MJX
runs without a loop; each call starts from the previous call's acceleration (passed in as the
warm start, which the step restores afterwards, as mj_step leaves it). The one difference from
`mjx.step` is that every iteration runs: the loop's early exit (cost improvement or gradient
below `opt.tolerance`, 1e-8) is not taken, so the result is the same or closer to converged.
`tests/env/test_physics.py` checks it against `mjx.step`.

Written here because MJX has no option for a fixed-count solver without the loop.

`traced_once(fn)` is `fn` under its own `jax.jit`, one per function object in this process. The env
calls its physics step and its reset's `mjx.forward` through it: every program that contains them (the
training step, its evaluation, each evaluator's episode) then reuses their traced jaxpr instead of
running MJX's Python again. MJX's model code is most of a program's tracing; with it traced once, a
second program of the env traces and lowers in about 2 s instead of 16 s on a CPU core (measured
with `jax.jit(...).lower` of reset+step, 4 envs). XLA inlines the call; the results are bit for bit
those of the plain function (tests/env/test_physics.py).
"""

from __future__ import annotations

import contextlib
import io
from typing import Callable

import jax
import mujoco

with contextlib.redirect_stdout(io.StringIO()):  # mjx prints "Failed to import warp" on stdout
    from mujoco import mjx


_TRACED_ONCE: dict[Callable, Callable] = {}


def traced_once(fn: Callable) -> Callable:
    """`jax.jit(fn)`, made once per function object (see the module docstring)."""
    if fn not in _TRACED_ONCE:
        _TRACED_ONCE[fn] = jax.jit(fn)
    return _TRACED_ONCE[fn]


def step(m: mjx.Model, d: mjx.Data) -> mjx.Data:
    """Advance `d` by one timestep of `m`, as `mjx.step` does (Euler or implicitfast integrator)."""
    integrate = _integrator(m)
    d = mjx.fwd_position(m, d)
    d = mjx.sensor_pos(m, d)
    d = mjx.fwd_velocity(m, d)
    d = mjx.sensor_vel(m, d)
    d = mjx.fwd_actuation(m, d)
    d = mjx.fwd_acceleration(m, d)
    if d._impl.efc_J.size == 0:  # no constraint rows: nothing to solve (as mjx.forward)
        d = d.replace(qacc=d.qacc_smooth)
    else:
        d = _solve_unrolled(m, d)
        d = mjx.sensor_acc(m, d)
    return integrate(m, d)


def _solve_unrolled(m: mjx.Model, d: mjx.Data) -> mjx.Data:
    one = m.tree_replace({"opt.iterations": 1})
    warmstart = d.qacc_warmstart
    for _ in range(max(int(m.opt.iterations), 1)):
        d = mjx.solve(one, d)
        d = d.replace(qacc_warmstart=d.qacc)
    return d.replace(qacc_warmstart=warmstart)


def _integrator(m: mjx.Model):
    integrator = mujoco.mjtIntegrator(int(m.opt.integrator))
    if integrator == mujoco.mjtIntegrator.mjINT_EULER:
        return mjx.euler
    if integrator == mujoco.mjtIntegrator.mjINT_IMPLICITFAST:
        return mjx.implicit
    raise ValueError(f"integrator {integrator.name} is not supported by the env's step; allowed: Euler, implicitfast")
