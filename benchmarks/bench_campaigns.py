"""Campaign speed: the five studies with their default grids, and Monte Carlo runs, each with
one worker and with two (the parallel speed-up, measured in the same run).

Run: ``python benchmarks/bench_campaigns.py [--mc-runs 10]``. The full acceptance campaign is
``formfly montecarlo --runs 100`` (its wall time is printed by ``time``).
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

from formfly import load_scenario
from formfly.guidance import plan
from formfly.guidance.program import get_program
from formfly.montecarlo import build_montecarlo
from formfly.studies import STUDIES, build_study


def timed(fn):
    t0 = time.perf_counter()
    out = fn()
    return out, time.perf_counter() - t0


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--mc-runs", type=int, default=10)
    args = parser.parse_args()
    scn = load_scenario("wu2010")
    print("campaign benchmark (this machine; programs compiled anew for every measurement)")
    # numba loads each compiled function's machine code at its first call in a process: once,
    # before the first study (a pool's workers are forked from this process and inherit it)
    _, load = timed(lambda: plan(scn))
    print(f"loading the compiled code (once per process; the paper's first plan): {load:.2f} s")
    for workers in (1, 2):
        total = 0.0
        with tempfile.TemporaryDirectory() as tmp:
            for name in STUDIES:
                get_program.cache_clear()  # every measurement compiles its programs anew
                camp = build_study(name, scn, Path(tmp) / name)
                rows, dt = timed(lambda camp=camp, w=workers: camp.run(w, progress=False))
                total += dt
                print(f"  study {name:15s} {len(rows):3d} points  {dt:6.2f} s  (workers={workers})")
        print(f"five studies, default grids, workers={workers}: {total:.1f} s (after the load)")
        if workers == 1:
            serial = total
    print(f"studies speed-up with 2 workers: x{serial / total:.2f}")

    times = {}
    for workers in (1, 2):
        get_program.cache_clear()
        with tempfile.TemporaryDirectory() as tmp:
            camp = build_montecarlo(scn, Path(tmp) / "mc", args.mc_runs, seed=3)
            rows, dt = timed(lambda camp=camp, w=workers: camp.run(w, progress=False))
        times[workers] = dt
        per_run = dt / args.mc_runs
        print(
            f"Monte Carlo {args.mc_runs} draws x {len(scn.montecarlo['modes'])} modes, "
            f"workers={workers}: {dt:.1f} s ({per_run:.1f} s per draw; 100 draws ~ "
            f"{100 * per_run / 60:.1f} min)"
        )
    print(f"Monte Carlo speed-up with 2 workers: x{times[1] / times[2]:.2f}")


if __name__ == "__main__":
    main()
