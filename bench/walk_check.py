"""Does a trained universal policy walk? Issue 4's check, printed as a table and kept as JSON.

For d1n, d2n, d1star, d2star and N random designs of the box (seeded): 20 s at a 0.5 m/s forward
command, no domain randomisation, all designs in one MJX batch with common random numbers.
Passes when every design tracks within 0.1 m/s (mean |vx - 0.5| after the first quarter) and none
falls. Exit status 0 when it passes, 1 when not.

Run: python bench/walk_check.py RUN_DIR [--random 16] [--seed 0] [--json walk.json] [--backend warp]
"""

from __future__ import annotations

import argparse
import contextlib
import io
import json
import sys
import time

import numpy as np

with contextlib.redirect_stdout(io.StringIO()):
    from codesign.evaluation import evaluate_policy
from geometry.design import BOX_HIGH, BOX_LOW, Design

MAX_ERROR, SPEED, SECONDS = 0.1, 0.5, 20.0


def designs(n_random: int, seed: int) -> list[Design]:
    rng = np.random.default_rng(seed)
    named = [Design.named(n) for n in ("d1n", "d2n", "d1star", "d2star")]
    return named + [Design.from_box(rng.uniform(BOX_LOW, BOX_HIGH)) for _ in range(n_random)]


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("policy", help="run folder or checkpoint file")
    parser.add_argument("--random", type=int, default=16)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--json", help="write the rows here")
    parser.add_argument("--backend", default="jax", help="physics: jax (MJX) or warp (MuJoCo Warp, NVIDIA GPU)")
    args = parser.parse_args()
    from codesign.env.backend import BackendError, require

    try:
        require(args.backend)
    except BackendError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    tic = time.perf_counter()
    rows = evaluate_policy(args.policy, designs(args.random, args.seed), speed=SPEED, seconds=SECONDS, seed=args.seed,
                           backend=args.backend)
    print(f"backend {args.backend}")
    print(f"{'design':42s} {'vx mean':>8s} {'|vx-0.5|':>9s} {'fell':>5s} {'CoT J/m':>8s}")
    for r in rows:
        ok = r["tracking_error"] <= MAX_ERROR and not r["fell"]
        print(f"{r['label']:42s} {r['vx_mean']:8.3f} {r['tracking_error']:9.3f} {str(r['fell']):>5s} {r['cot']:8.1f}"
              f"  {'ok' if ok else 'FAIL'}")
    passed = sum(r["tracking_error"] <= MAX_ERROR and not r["fell"] for r in rows)
    worst = max(r["tracking_error"] for r in rows)
    print(f"{passed}/{len(rows)} designs walk (error <= {MAX_ERROR} m/s, no fall in {SECONDS:g} s); "
          f"worst error {worst:.3f} m/s; falls {sum(r['fell'] for r in rows)}; {time.perf_counter() - tic:.1f} s")
    if args.json:
        with open(args.json, "w") as f:
            json.dump({"rows": rows, "passed": passed, "total": len(rows)}, f, indent=1)
    return 0 if passed == len(rows) else 1


if __name__ == "__main__":
    sys.exit(main())
