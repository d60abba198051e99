"""Fly the formation families that docs/formation.md quotes, and write their table.

    python docs/measure_formation.py            # fly what is missing, then write the table

The families (each deputy in closed loop, kept apart, on formfly's plant):

* the seeded clusters of the tests (``tests/formation_cases.py``, seeds 0-19: 3-5 deputies,
  spaced 1.2 × the keep-out at release and at their slots), perfect navigation;
* the same clusters with J2 in the model and the plant and relative-GPS navigation;
* ``formation4`` over N = 160, 180, 220 × a_max = 2.0, 2.5 mm/s²;
* ``formation4`` with deputy i of seed s at the attitude ``random_attitude(100 s + i)``,
  seeds 0-5.

The flights are a campaign of :mod:`formfly.campaign` in ``out/measured/formation-families``:
each outcome is appended to its ``results.csv`` as it is flown, on two processes, and an
interrupted measurement goes on where it stopped. The table and the ``formation4`` run are
written between their markers in docs/formation.md by ``update_measured._replace``.
"""

from __future__ import annotations

import sys
from pathlib import Path

from update_measured import _replace

from formfly.campaign import Campaign

ROOT = Path(__file__).resolve().parents[1]
OUT = ROOT / "out" / "measured" / "formation-families"
GPS = {"dynamics.j2": True, "navigation.sensor": "relative-gps"}
FAMILIES = {
    "clusters": [("cluster", s, {}) for s in range(20)],
    "clusters-j2-gps": [("cluster", s, GPS) for s in range(20)],
    "formation4-grid": [
        ("formation4", 0, {"guidance.N": n, "guidance.a_max_mps2": a})
        for n in (160, 180, 220)
        for a in (0.002, 0.0025)
    ],
    "formation4-attitudes": [("formation4-q0", s, {}) for s in range(6)],
}
#: results.csv: a flight's outcome (the deputies' as ";"-joined lists), or why it was refused
HEADER = ["point", "family", "refused", "kept_apart", "min_separation_m", "landed", "boxes"]


def _scenario(kind: str, seed: int, overrides: dict):
    from formfly import load_scenario
    from formfly.studies import random_attitude

    if kind == "cluster":
        sys.path.insert(0, str(ROOT / "tests"))
        from formation_cases import random_cluster

        scn = random_cluster(seed)
        return scn.with_overrides(overrides) if overrides else scn
    if kind == "formation4-q0":
        base = load_scenario("formation4")
        raw = dict(base.raw)
        raw["deputies"] = [
            {**d, "q0": [float(v) for v in random_attitude(100 * seed + i)]}
            for i, d in enumerate(base.raw["deputies"])
        ]
        from formfly.scenario import scenario_from_dict

        return scenario_from_dict(raw)
    return load_scenario("formation4", overrides)


def fly(context: dict, point: dict) -> dict:
    """One formation flown in closed loop (a campaign point): its outcome, or why it was
    refused."""
    from formfly.formation_loop import FormationInfeasible, simulate_formation

    row = {"family": point["family"]}
    try:
        s = simulate_formation(_scenario(*point["job"])).summary
    except FormationInfeasible as exc:
        return {**row, "refused": " ".join((exc.plan.message or exc.plan.status).split())}
    return {
        **row,
        "kept_apart": s["keep_out_kept"],
        "min_separation_m": s["min_separation_m"],
        "landed": ";".join(str(d["landed"]) for d in s["deputies"]),
        "boxes": ";".join(repr(d["terminal_error_in_boxes"]) for d in s["deputies"]),
    }


def _jobs() -> list[tuple[str, tuple[str, int, dict]]]:
    return [(name, job) for name, jobs in FAMILIES.items() for job in jobs]


def measure() -> dict[str, list[dict]]:
    """Every family's flights, in order (flown where not yet in results.csv)."""
    points = [{"index": i, "family": n, "job": job} for i, (n, job) in enumerate(_jobs())]
    identity = {"kind": "formation-families", "jobs": [[n, *job] for n, job in _jobs()]}
    rows = Campaign(OUT, identity, points, HEADER, fly, {}).run(workers=2, desc="formations")
    flights: dict[str, list[dict]] = {name: [] for name in FAMILIES}
    for row in rows:
        if row["refused"]:
            flights[row["family"]].append({"refused": row["refused"]})
            continue
        flights[row["family"]].append({
            "kept_apart": row["kept_apart"],
            "min_separation_m": row["min_separation_m"],
            "landed": [v == "True" for v in str(row["landed"]).split(";")],
            "boxes": [float(v) for v in str(row["boxes"]).split(";")],
        })  # fmt: skip
    return flights


def _name(job: tuple[str, int, dict]) -> str:
    kind, seed, over = job
    if kind == "formation4" and over:
        return f"N = {over['guidance.N']} at {over['guidance.a_max_mps2'] * 1e3:g} mm/s²"
    return f"seed {seed}"


def _row(label: str, flights: list[dict], jobs: list) -> str:
    flown = [f for f in flights if "refused" not in f]
    refused = [(j, f) for j, f in zip(jobs, flights, strict=True) if "refused" in f]
    apart = sum(f["kept_apart"] for f in flown)
    landed = sum(sum(f["landed"]) for f in flown)
    deputies = sum(len(f["landed"]) for f in flown)
    least = min((f["min_separation_m"] for f in flown), default=float("nan"))
    misses = sorted(b for f in flown for b, ok in zip(f["boxes"], f["landed"], strict=True)
                    if not ok)  # fmt: skip
    worst = max((b for f in flown for b in f["boxes"]), default=float("nan"))
    text = (
        f"{len(flown)} / {len(flights)} flown, {apart} kept apart (least distance flown "
        f"{least:.2f} m); {landed} / {deputies} deputies landed"
    )
    text += (
        f", the misses {', '.join(f'{b:.2f}' for b in misses)} boxes out"
        if misses
        else f" (worst {worst:.2f} of the box)"
    )
    for job, f in refused:
        text += f"; {_name(job)} refused before flying: {f['refused'].split(' (')[0]}"
    return f"| {label} | {text} |"


def table(results: dict[str, list[dict]]) -> str:
    labels = {
        "clusters": "closed loop, perfect navigation, the test clusters' seeds 0–19",
        "clusters-j2-gps": "closed loop, J2 in model and plant and relative GPS, seeds 0–19",
        "formation4-grid": "`formation4` closed loop over N = 160, 180, 220 × a_max = 2.0, "
        "2.5 mm/s²",
        "formation4-attitudes": "`formation4` closed loop, deputy i of seed s at "
        "`random_attitude(100 s + i)`, seeds 0–5",
    }
    rows = [_row(labels[n], results[n], FAMILIES[n]) for n in FAMILIES]
    return (
        "Measured with `python docs/measure_formation.py` (each flight's outcome in "
        "`out/measured/formation-families/results.csv`):\n\n| family | result |\n"
        "| --- | --- |\n" + "\n".join(rows)
    )


def run_paragraph() -> str:
    """``formfly run formation4``, as flown now."""
    from formfly import load_scenario
    from formfly.formation_loop import simulate_formation

    s = simulate_formation(load_scenario("formation4")).summary
    boxes = [d["terminal_error_in_boxes"] for d in s["deputies"]]
    verdict = "every deputy lands" if s["landed"] else f"{s['deputies_landed']} deputies land"
    return (
        f"`formfly run formation4`: {verdict} ({min(boxes):.2f}–{max(boxes):.2f} of the box), "
        f"least distance flown {s['min_separation_m']:.2f} m between deputies (keep-out "
        f"{s['keep_out_m']:g} m) and {s['min_chief_separation_m']:.1f} m from the chief; "
        f"{s['delta_v_mps']:.2f} m/s in all; {s['replans']} re-plans."
    )


def main() -> int:
    for name, text in (
        ("formation-run", run_paragraph()),
        ("formation-families", table(measure())),
    ):
        _replace(name, text)
        print(text)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
