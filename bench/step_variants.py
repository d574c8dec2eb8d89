"""The env's physics-step variants that the GPU benchmarks compare, applied in a benchmark process.

  unrolled  the env as shipped: `codesign.env.physics.step`, Newton iterations without a loop
  loop      `mjx.step`: the solver's Newton iterations in a `lax.while_loop`
  flat      the env's step with its 5 substeps unrolled (no substep loop)
  flat_ls   `flat`, and MJX's 4-trip line-search scan unrolled as well, by swapping its private
            scan helper (MJX has no option for it), so a control step has no loop left

All four are the same physics (the line search's trips and early stops are kept); their CoT agrees
to float noise. Call `apply(name)` before the first episode is traced.
"""

from __future__ import annotations

VARIANTS = ("unrolled", "loop", "flat", "flat_ls")


def apply(name: str) -> None:
    """Switch this process's env step to variant `name` (one of VARIANTS)."""
    if name not in VARIANTS:
        raise SystemExit(f"unknown step variant {name!r}; allowed: {', '.join(VARIANTS)}")
    from codesign.env import physics, quadruped

    if name == "loop":
        from mujoco import mjx

        physics.step = mjx.step
    if name.startswith("flat"):
        quadruped.SUBSTEP_UNROLL = True
    if name == "flat_ls":
        _unroll_line_search()


def _unroll_line_search() -> None:
    """Make MJX's line search (a fixed-length scan of `lax.cond`s) an unrolled one: same trips."""
    import jax
    from mujoco.mjx._src import solver

    def scan_unrolled(cond_fun, body_fun, init_val, max_iter):
        def stepped(val):
            new = body_fun(val)
            return new, cond_fun(new)

        def trip(carry, _):
            val, going = carry
            return jax.lax.cond(going, stepped, lambda v: (v, False), val), None

        (val, _), _ = jax.lax.scan(trip, (init_val, cond_fun(init_val)), None, length=max_iter, unroll=True)
        return val

    solver._while_loop_scan = scan_unrolled
