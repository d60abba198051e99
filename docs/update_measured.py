"""Write the measured numbers that docs/guide.md and the other docs quote, from the runs.

    python docs/update_measured.py            # run what is missing, then write the blocks
    python docs/update_measured.py --only policy,robustness

Each measurement is a formfly command with its own output folder under ``out/measured/``.
A folder that already holds the command's ``summary.json`` is read, not flown again (the
campaigns are resumable: an interrupted one goes on where it stopped). The numbers are then
written between ``<!-- NAME:begin -->`` and ``<!-- NAME:end -->`` in the files below, each
with the command that reproduces it, so that no quoted number is typed by hand.

The campaigns take 5-20 minutes each on two cores.
"""

from __future__ import annotations

import argparse
import csv
import json
import re
import shlex
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
OUT = ROOT / "out" / "measured"
DOCS = [
    ROOT / "docs" / f"{name}.md"
    for name in ("closed_loop", "formation", "guide", "montecarlo", "studies")
]

MPC = "--set 'montecarlo.modes=[\"mpc\"]'"
GPS2 = "--set navigation.position_sigma_m=0.04 --set navigation.velocity_sigma_mps=0.001"
RANDOM = "formfly study random"
J2GPS = "--set dynamics.j2=true --set 'navigation.sensor=\"relative-gps\"'"

ROB = "formfly study robustness --workers 2"
ALONE = "--grid guidance.N=[] --grid guidance.a_max_mps2=[] --grid shooting_angle_deg=[]"


def _family(n: int, seeds: str, extra: str = "") -> str:
    """The robustness study's initial attitudes alone, at one horizon."""
    return f"{ROB} --set guidance.N={n} {extra}{ALONE} --grid attitude_seed={seeds}".replace(
        "  ", " "
    )


#: name: (command without --out, kind)
MEASUREMENTS: dict[str, tuple[str, str]] = {
    "robustness": (ROB, "study"),
    "robustness-N150": (f"{ROB} --set guidance.N=150", "study"),
    **{f"family-N{n}-seeds0": (_family(n, "0:19:20"), "study") for n in (155, 160, 170, 180)},
    **{f"family-N{n}-seeds20": (_family(n, "20:39:20"), "study") for n in (155, 165, 175, 200)},
    **{
        f"family-amax2.5-N{n}": (
            _family(n, "0:19:20", "--set guidance.a_max_mps2=0.0025 "),
            "study",
        )
        for n in (150, 170, 190)
    },
    "family-N150-seeds10-angles": (
        f"{ROB} --set guidance.N=150 --grid guidance.N=[] --grid guidance.a_max_mps2=[] "
        "--grid attitude_seed=10:29:20 --grid shooting_angle_deg=15:345:12",
        "study",
    ),
    "mc-seed1": (f"formfly montecarlo --runs 200 --seed 1 {MPC} --workers 2", "montecarlo"),
    "mc-seed2": (f"formfly montecarlo --runs 200 --seed 2 {MPC} --workers 2", "montecarlo"),
    "mc-gps2": (f"formfly montecarlo --runs 200 --seed 3 {MPC} {GPS2} --workers 2", "montecarlo"),
    "random-seed1": ("formfly study random --runs 500 --seed 1 --workers 2", "random"),
    "random-seed2": ("formfly study random --runs 500 --seed 2 --workers 2", "random"),
    "random-j2gps-seed3": (f"{RANDOM} --runs 20 --seed 3 {J2GPS} --workers 2", "random"),
}


def _run(name: str) -> Path:
    command, _ = MEASUREMENTS[name]
    out = OUT / name
    if not (out / "summary.json").exists():
        print(f"+ {command} --out {out}", file=sys.stderr)
        subprocess.run([*shlex.split(command), "--out", str(out)], check=False, cwd=ROOT)
    return out


def _replace(name: str, text: str) -> None:
    begin, end = f"<!-- {name}:begin -->", f"<!-- {name}:end -->"
    for path in DOCS:
        doc = path.read_text(encoding="utf-8")
        if begin not in doc:
            continue
        pattern = re.compile(re.escape(begin) + ".*?" + re.escape(end), re.S)
        doc = pattern.sub(lambda _: f"{begin}\n{text.rstrip()}\n{end}", doc)
        path.write_text(doc, encoding="utf-8")


def policy_block() -> str:
    """The paper scenario's policy, as ``formfly describe`` prints it."""
    text = subprocess.run(
        ["formfly", "describe", "wu2010"], capture_output=True, text=True, check=True, cwd=ROOT
    ).stdout
    lines = text.splitlines()
    start = next(i for i, line in enumerate(lines) if line.startswith("closed-loop policy"))
    return "```text\n" + "\n".join(lines[start:]) + "\n```"


def paper_run_block() -> str:
    """The paper scenario flown by the MPC and by the paper's open loop."""
    runs = {}
    for mode in ("mpc", "open-loop"):
        out = OUT / f"run-wu2010-{mode}"
        cmd = ["formfly", "run", "wu2010", "--set", f'guidance.mode="{mode}"', "--json"]
        done = subprocess.run([*cmd, "--out", str(out)], capture_output=True, text=True, cwd=ROOT)
        runs[mode] = json.loads(done.stdout)

    def vec(v: list[float], scale: float, unit: str) -> str:
        return "(" + ", ".join(f"{scale * x:+.3g}" for x in v) + f") {unit}"

    m, o = runs["mpc"], runs["open-loop"]
    lines = [
        "| | `mpc` | `open-loop` (the paper's loop) |",
        "| --- | --- | --- |",
        f"| verdict (first line) | `{m['notes'][0]}` | `{o['notes'][0]}` |",
        f"| terminal position error | {vec(m['terminal_position_error_m'], 100, 'cm')} | "
        f"{vec(o['terminal_position_error_m'], 1, 'm')} |",
        f"| terminal velocity error | {vec(m['terminal_velocity_error_mps'], 1e3, 'mm/s')} | "
        f"{vec(o['terminal_velocity_error_mps'], 1e3, 'mm/s')} |",
        f"| applied Δv | {m['delta_v_mps']:.4f} m/s, first plan "
        f"{m['plan']['delta_v_mps']:.4f} m/s | {o['delta_v_mps']:.4f} m/s, the plan "
        f"{o['plan']['delta_v_mps']:.4f} m/s |",
        f"| max body rate | {m['max_body_rate_deg_s']:.3g}°/s (ω_max "
        f"{m['omega_max_deg_s']:g}°/s) | {o['max_body_rate_deg_s']:.3g}°/s |",
        f"| pointing error while thrusting, mean / max | {m['mean_pointing_error_deg']:.2f}° / "
        f"{m['max_pointing_error_deg']:.1f}° | {o['mean_pointing_error_deg']:.2f}° / "
        f"{o['max_pointing_error_deg']:.1f}° |",
        f"| re-plans | {m['replans']} of {m['replan_checks']} checks, "
        f"{m['replan_failures']} failed | — |",
    ]
    cmds = (
        "`formfly run wu2010 --json` and "
        "`formfly run wu2010 --set 'guidance.mode=\"open-loop\"' --json`"
    )
    return "Measured with " + cmds + ":\n\n" + "\n".join(lines)


def formulations_block() -> str:
    """The paper scenario planned in each formulation (``formfly plan --json``)."""
    head = (
        "| formulation | Δv, m/s | objective, m/s | max include angle | violations | iterations |\n"
        "| --- | --- | --- | --- | --- | --- |\n"
    )
    rows = []
    for form in ("wu2010", "none", "exact"):
        out = OUT / f"plan-wu2010-{form}"
        cmd = ["formfly", "plan", "--set", f'guidance.relaxation="{form}"', "--json"]
        done = subprocess.run([*cmd, "--out", str(out)], capture_output=True, text=True, cwd=ROOT)
        s = json.loads(done.stdout)
        limit = f" (limit {s['include_angle_limit_deg']:g}°)" if form == "wu2010" else ""
        rows.append(
            f"| `{form}` | {s['delta_v_mps']:.5f} | {s['objective_mps']:.5f} | "
            f"{s['include_angle_max_deg']:.3f}°{limit} | {s['include_angle_violations']} | "
            f"{s['iterations']} |"
        )
    cmd = "`formfly plan --set 'guidance.relaxation=\"<formulation>\"' --json`"
    return f"Paper scenario, as measured ({cmd}):\n\n" + head + "\n".join(rows)


def horizon_block() -> str:
    """The closed loop's wall time against N (benchmarks/bench_horizon_scaling.py)."""
    cmd = [sys.executable, "benchmarks/bench_horizon_scaling.py"]
    text = subprocess.run(cmd, capture_output=True, text=True, check=True, cwd=ROOT).stdout
    return (
        "`python benchmarks/bench_horizon_scaling.py` (this 2-core machine, shared):\n\n"
        f"```text\n{text.rstrip()}\n```"
    )


def _rows(out: Path) -> list[dict[str, str]]:
    with open(out / "results.csv", newline="", encoding="utf-8") as f:
        return list(csv.DictReader(f))


def _pct(x: float) -> str:
    return f"{100 * x:.1f} %"


def montecarlo_row(name: str) -> str:
    out = _run(name)
    s = json.loads((out / "summary.json").read_text())
    limit = s.get("navigation_limited_hit_rate")
    cmd = MEASUREMENTS[name][0]
    return (
        f"| `{cmd}` | {s['runs']} | **{_pct(s['hit_rate'])}** | "
        f"{'—' if limit is None else _pct(limit)} | {s.get('misses_navigation', 0)} / "
        f"{s.get('misses_control', 0)} | {s.get('reduced_margin_runs', 0)} | "
        f"{s['terminal_velocity_error_mps_p95'] * 1e3:.3f} mm/s |"
    )


def random_row(name: str) -> tuple[str, list[str]]:
    out = _run(name)
    rows = _rows(out)
    classes: dict[str, int] = {}
    for r in rows:
        classes[r.get("class", "")] = classes.get(r.get("class", ""), 0) + 1
    flown = sum(classes.get(c, 0) for c in ("landed", "landed_reduced_margins", "missed"))
    landed = classes.get("landed", 0) + classes.get("landed_reduced_margins", 0)
    cmd = MEASUREMENTS[name][0]
    row = (
        f"| `{cmd}` | {len(rows)} | **{_pct(landed / len(rows))}** | "
        f"{classes.get('landed', 0)} | {classes.get('landed_reduced_margins', 0)} | "
        f"{classes.get('missed', 0)} | {classes.get('refused', 0)} | "
        f"{classes.get('failed', 0)} | {flown} |"
    )

    def limit(r: dict) -> str:
        """The miss's navigation limit, where the sensor allowed less than every landing."""
        p = r.get("navigation_limited_hit_probability")
        return f" (navigation limit {100 * float(p):.1f} %)" if p and float(p) < 1.0 else ""

    misses = [
        f"- `{cmd.split(' --workers')[0]}`, run {r.get('run')}: {r.get('class')}{limit(r)}, "
        f"{r.get('message', '')[:160]}; `formfly run {r.get('set_keys', '')}`"
        for r in rows
        if r.get("class") in ("missed", "refused", "failed")
    ]
    return row, misses


def study_row(name: str) -> str:
    out = _run(name)
    s = json.loads((out / "summary.json").read_text())
    return (
        f"| `{MEASUREMENTS[name][0]}` | {s['points']} | {s['feasible']} | "
        f"**{s['landed']} of {s['feasible']}** | {s['missed']} | {s['infeasible']} |"
    )


def _scenario_of(set_keys: str):
    """The scenario a results.csv row's ``set_keys`` reproduces (on the paper's base), read
    as the command line reads its ``--set`` arguments."""
    from formfly.scenario import load_scenario

    return load_scenario("wu2010", [t for t in shlex.split(set_keys) if t != "--set"])


def frame_rate_block() -> str:
    """The random campaigns' outcomes split by whether the RM frame's peak rate is above the
    15 % of ω_max between the plan's and the pointing's rates: measured in RM, those bodies
    would have no reserve to catch up a plan they lag."""
    from formfly.geometry import Formation
    from formfly.policy import NOMINAL_PLAN_RATE, NOMINAL_POINTING_RATE, peak_frame_rate

    head = (
        "| command | frame faster than 0.15 ω_max: scenarios | of them landed | "
        "the others: scenarios | of them landed |\n| --- | --- | --- | --- | --- |\n"
    )
    rows = []
    for name, (command, kind) in MEASUREMENTS.items():
        if kind != "random":
            continue
        split = {True: [0, 0], False: [0, 0]}
        for r in _rows(_run(name)):
            scn = _scenario_of(r.get("set_keys", ""))
            g = scn.guidance
            frame = peak_frame_rate(Formation.from_scenario(scn), g.t_f_s) / g.omega_max_rad_s
            faster = frame > NOMINAL_POINTING_RATE - NOMINAL_PLAN_RATE
            split[faster][0] += 1
            split[faster][1] += r.get("class") in ("landed", "landed_reduced_margins")
        rows.append(
            f"| `{command.split(' --workers')[0]}` | {split[True][0]} | {split[True][1]} | "
            f"{split[False][0]} | {split[False][1]} |"
        )
    return head + "\n".join(rows)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    blocks = (
        "policy", "paper-run", "horizon", "robustness", "montecarlo", "random", "frame-rate",
        "formulations",
    )  # fmt: skip
    parser.add_argument("--only", help="comma-separated blocks: " + ", ".join(blocks))
    args = parser.parse_args(argv)
    only = set(args.only.split(",")) if args.only else set(blocks)
    if "policy" in only:
        _replace("policy", policy_block())
    if "paper-run" in only:
        _replace("paper-run", paper_run_block())
    if "horizon" in only:
        _replace("horizon", horizon_block())
    if "robustness" in only:
        head = "| command | points | flown | landed | missed | no plan at the limits |\n"
        head += "| --- | --- | --- | --- | --- | --- |\n"
        names = [n for n in MEASUREMENTS if MEASUREMENTS[n][1] == "study"]
        rows = [study_row(n) for n in names]
        totals = [json.loads((OUT / n / "summary.json").read_text()) for n in names]
        flown = sum(t["feasible"] for t in totals)
        landed = sum(t["landed"] for t in totals)
        total = f"\n\nIn all, **{landed} of {flown} flown points land**."
        _replace("robustness", head + "\n".join(rows) + total)
    if "montecarlo" in only:
        head = (
            "| command | runs | hit rate | navigation limit | misses nav / control | "
            "reduced margins | velocity error p95 |\n| --- | --- | --- | --- | --- | --- | --- |\n"
        )
        rows = [montecarlo_row(n) for n in MEASUREMENTS if MEASUREMENTS[n][1] == "montecarlo"]
        _replace("montecarlo", head + "\n".join(rows))
    if "random" in only:
        head = (
            "| command | scenarios | landed | nominal | reduced margins | missed | refused | "
            "failed | flown |\n| --- | --- | --- | --- | --- | --- | --- | --- | --- |\n"
        )
        table, misses = [], []
        for n in MEASUREMENTS:
            if MEASUREMENTS[n][1] == "random":
                row, m = random_row(n)
                table.append(row)
                misses += m
        text = head + "\n".join(table) + "\n\nEvery scenario that did not land:\n\n"
        text += "\n".join(misses) if misses else "- none"
        _replace("random", text)
    if "frame-rate" in only:
        _replace("frame-rate", frame_rate_block())
    if "formulations" in only:
        _replace("formulations", formulations_block())
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
