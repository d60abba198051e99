"""Fly the formation families that docs/formation.md quotes, and write their table.

    python docs/measure_formation.py            # fly what is missing, then write the table

The families (each deputy in closed loop, kept apart, on formfly's plant):

* the seeded clusters of the tests (``tests/formation_cases.py``, seeds 0-19: 3-5 deputies,
  spaced 1.2 × the keep-out at release and at their slots), perfect navigation;
* the same clusters with J2 in the model and the plant and relative-GPS navigation;
* ``formation4`` over N = 160, 180, 220 × a_max = 2.0, 2.5 mm/s²;
* ``formation4`` with deputy i of seed s at the attitude ``random_attitude(100 s + i)``,
  seeds 0-5.

Each flight's outcome is kept in ``out/measured/formation-families/flights.json`` as it is
flown (an interrupted measurement goes on where it stopped). The table is written between
``<!-- formation-families:begin -->`` and ``<!-- formation-families:end -->`` in
docs/formation.md.
"""

from __future__ import annotations

import json
import re
import sys
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
OUT = ROOT / "out" / "measured" / "formation-families"
DOC = ROOT / "docs" / "formation.md"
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


def fly(job: tuple[str, int, dict]) -> dict:
    """One formation flown in closed loop: its outcome, or why it was refused."""
    from formfly.formation_loop import FormationInfeasible, simulate_formation

    kind, seed, overrides = job
    try:
        s = simulate_formation(_scenario(kind, seed, overrides)).summary
    except FormationInfeasible as exc:
        return {"refused": " ".join((exc.plan.message or exc.plan.status).split())}
    return {
        "kept_apart": s["keep_out_kept"],
        "min_separation_m": s["min_separation_m"],
        "landed": [d["landed"] for d in s["deputies"]],
        "boxes": [d["terminal_error_in_boxes"] for d in s["deputies"]],
    }


def _key(job: tuple[str, int, dict]) -> str:
    return json.dumps(job, sort_keys=True)


def measure() -> dict[str, list[dict]]:
    OUT.mkdir(parents=True, exist_ok=True)
    path = OUT / "flights.json"
    done = json.loads(path.read_text()) if path.exists() else {}
    todo = [job for jobs in FAMILIES.values() for job in jobs if _key(job) not in done]
    with ProcessPoolExecutor(2) as pool:
        for job, result in zip(todo, pool.map(fly, todo), strict=True):
            done[_key(job)] = result
            path.write_text(json.dumps(done, indent=1))
    return {name: [done[_key(job)] for job in jobs] for name, jobs in FAMILIES.items()}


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
        "Measured with `python docs/measure_formation.py` (each deputy's outcome in "
        "`out/measured/formation-families/flights.json`):\n\n| family | result |\n"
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


def _write(name: str, text: str) -> None:
    begin, end = f"<!-- {name}:begin -->", f"<!-- {name}:end -->"
    doc = DOC.read_text(encoding="utf-8")
    pattern = re.compile(re.escape(begin) + ".*?" + re.escape(end), re.S)
    DOC.write_text(pattern.sub(lambda _: f"{begin}\n{text}\n{end}", doc), encoding="utf-8")
    print(text)


def main() -> int:
    _write("formation-run", run_paragraph())
    _write("formation-families", table(measure()))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
