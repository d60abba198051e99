"""Closed-loop wall time against the number of nodes N, at the paper's t_f = 1000 s.

The paper run (``wu2010``, MPC mode, the attitude loop at T = 0.5 s) is flown at N = 200,
400, 1000 (Ts = 5, 2.5, 1 s) and N = 2000 (Ts = 0.5 s: one attitude step per node). The
plant, navigation and attitude control take the same 2000 attitude steps at every N; what
grows with N is guidance: every node checks the active plan (its remaining thrust pushed to
the horizon's end, and its burns against the body's reach), and every re-plan solves the
remaining horizon, O(N) with the banded interior point. The straightforward reference is the
smallest run itself: the wall time per node relative to N = 200's (1 for linear growth) and
the exponent p of t ∝ N^p fitted over all N (1 for linear growth, about 1.1 for N log N over
this range), both from the same process.

Times are medians over :data:`REPEATS` runs after a warm-up run that loads numba's compiled
code (the one-time compile is not timed); CPU time is given beside the wall time, since on a
machine shared with other work the wall time varies by tens of percent from run to run.

Run: ``python benchmarks/bench_horizon_scaling.py``.
"""

from __future__ import annotations

import itertools
import math
import statistics
import time

import numpy as np

from formfly import load_scenario
from formfly.simulation import simulate

#: Runs per horizon whose medians are reported.
REPEATS = 3
#: (N, Ts) at the paper's t_f = 1000 s.
CASES = ((200, 5.0), (400, 2.5), (1000, 1.0), (2000, 0.5))


def timed(fn, repeat):
    """fn() ``repeat`` times: its last result, the median wall and CPU times, s."""
    out, wall, cpu = None, [], []
    for _ in range(repeat):
        t0, c0 = time.perf_counter(), time.process_time()
        out = fn()
        wall.append(time.perf_counter() - t0)
        cpu.append(time.process_time() - c0)
    return out, statistics.median(wall), statistics.median(cpu)


def exponent(n: list[int], t: list[float]) -> float:
    """The least-squares p of log t = p log N + c."""
    return float(np.polyfit(np.log(n), np.log(t), 1)[0])


def main() -> None:
    simulate(load_scenario("wu2010"))  # warm: numba's compiled code loaded (or compiled) once
    print(f"closed-loop time against N, paper run (t_f = 1000 s, T = 0.5 s), medians of {REPEATS}")
    rows = []
    for N, Ts in CASES:
        scn = load_scenario("wu2010", {"guidance.N": N, "guidance.Ts_s": Ts})
        run, wall, cpu = timed(lambda scn=scn: simulate(scn), REPEATS)
        rows.append((N, Ts, wall, cpu, run.summary))
    n0, wall0, cpu0 = rows[0][0], rows[0][2], rows[0][3]
    for N, Ts, wall, cpu, s in rows:
        per_node = (wall / N) / (wall0 / n0)
        print(
            f"N = {N:5d} (Ts = {Ts:g} s): wall {wall:6.2f} s  cpu {cpu:6.2f} s   "
            f"per node x{per_node:.2f} of N = {n0}'s ({N / n0 * wall0:.2f} s if linear)   "
            f"re-plans {s['replans']:3d} of {s['replan_checks']} checks   "
            f"landed: {s['landed']}   delta-v {s['delta_v_mps']:.5f} m/s"
        )
    ns = [r[0] for r in rows]
    p_wall, p_cpu = exponent(ns, [r[2] for r in rows]), exponent(ns, [r[3] for r in rows])
    # N log N over the same range, for scale
    p_nlogn = exponent(ns, [N * math.log(N) for N in ns])
    local = "  ".join(
        f"{a[0]}→{b[0]}: {math.log(b[2] / a[2]) / math.log(b[0] / a[0]):.2f}"
        for a, b in itertools.pairwise(rows)
    )
    print(
        f"fitted exponent of t ∝ N^p: wall {p_wall:.2f}, cpu {p_cpu:.2f} "
        f"(N log N over this range: {p_nlogn:.2f}; linear 1); between neighbours (wall): {local}"
    )
    print(f"(N = {n0}: {wall0:.2f} s wall, {cpu0:.2f} s cpu, the reference the ratios divide by)")


if __name__ == "__main__":
    main()
