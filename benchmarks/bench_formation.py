"""The joint plan of several deputies (N = 200): formfly's beside the deputies planned alone and
beside the same joint plan solved by a general sparse conic solver.

* alone: each deputy's fuel-optimal plan, no keep-out (what the joint plan starts from);
* joint: :func:`formfly.formation_loop.plan_formation`, the default (formfly's banded interior
  point, the keep-out rows taken through its Schur complement);
* reference: the same sequential convex programming with Clarabel as the solver of every
  program (the keep-out rows are dense rows of the condensed program, which a general sparse
  factorization handles as fill).

Each figure is the median of ``--repeat`` calls after one call that loads the compiled code.
Also the random family of the tests (seeded clusters of 3-5 deputies), median and largest.

Run: ``python benchmarks/bench_formation.py [--repeat 5] [--family 20]``.
"""

from __future__ import annotations

import argparse
import platform
import statistics
import sys
import time
from pathlib import Path

import numpy as np

from formfly import load_scenario
from formfly.formation_loop import plan_formation
from formfly.guidance import planner as planner_module
from formfly.guidance.planner import Planner

sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "tests"))
from formation_cases import random_cluster


def timed(fn, repeat: int):
    fn()  # (loads the compiled code, fills the program cache)
    times, out = [], None
    for _ in range(repeat):
        t0 = time.perf_counter()
        out = fn()
        times.append(time.perf_counter() - t0)
    return out, statistics.median(times), min(times), max(times)


def alone(scenario):
    return [Planner(scenario.for_deputy(i)).plan() for i in range(len(scenario.deputies))]


def with_solvers(solvers):
    """plan_formation with every program solved by ``solvers`` (the planner's default options
    patched for the call)."""
    original = planner_module.PlanOptions.__init__

    def run(scenario):
        def patched(self, *args, **kwargs):
            original(self, *args, **kwargs)
            object.__setattr__(self, "solvers", solvers)  # (a frozen dataclass)

        planner_module.PlanOptions.__init__ = patched
        try:
            return plan_formation(scenario)
        finally:
            planner_module.PlanOptions.__init__ = original

    return run


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--repeat", type=int, default=5)
    parser.add_argument("--family", type=int, default=20)
    args = parser.parse_args()
    print(f"machine: {platform.machine()}, {platform.python_implementation()} "
          f"{platform.python_version()}, numpy {np.__version__}")  # fmt: skip
    scn = load_scenario("formation4")
    D = len(scn.deputies)
    _, t_alone, lo, hi = timed(lambda: alone(scn), args.repeat)
    print(f"formation4, {D} deputies, N = {scn.guidance.N}")
    print(f"  {D} plans alone             {t_alone * 1e3:8.1f} ms  ({lo * 1e3:.1f}-{hi * 1e3:.1f})")
    fp, t_joint, lo, hi = timed(lambda: plan_formation(scn), args.repeat)
    s = fp.summary
    print(f"  joint plan (formfly)       {t_joint * 1e3:8.1f} ms  ({lo * 1e3:.1f}-{hi * 1e3:.1f}); "
          f"{s['sweeps']} sweeps, status {s['status']}, least distance "
          f"{s['min_separation_m']:.2f} m (alone {s['independent_min_separation_m']:.2f} m), "
          f"delta-v {s['delta_v_mps']:.4f} m/s "
          f"({s['safety_delta_v_fraction'] * 100:+.1f} %)")  # fmt: skip
    ref, t_ref, lo, hi = timed(lambda: with_solvers(("CLARABEL",))(scn), max(1, args.repeat // 2))
    print(f"  joint plan (Clarabel)      {t_ref * 1e3:8.1f} ms  ({lo * 1e3:.1f}-{hi * 1e3:.1f}); "
          f"delta-v {ref.summary['delta_v_mps']:.4f} m/s")  # fmt: skip
    print(f"  joint / alone {t_joint / t_alone:.1f}x; Clarabel / formfly {t_ref / t_joint:.1f}x")
    times, worst = [], (0.0, None)
    for seed in range(args.family):
        c = random_cluster(seed)
        plan_formation(c)  # (programs of its shapes built)
        t0 = time.perf_counter()
        f = plan_formation(c)
        dt = time.perf_counter() - t0
        times.append(dt)
        worst = max(worst, (dt, f"seed {seed}, {len(c.deputies)} deputies, {f.sweeps} sweeps"))
    if times:
        print(f"random clusters ({args.family}): median {statistics.median(times) * 1e3:.0f} ms, "
              f"largest {worst[0] * 1e3:.0f} ms ({worst[1]})")  # fmt: skip


if __name__ == "__main__":
    main()
