"""The ``formfly`` command line (README, "Set up and run"; docs/guide.md, one section per
command).

Exit status: 0 done; 2 bad input (one line on stderr naming the key and the value, never a
traceback); 3 no feasible plan (several deputies: also no plan that keeps them apart); 4 the run
was flown but ended outside the terminal box (``run``; ``study robustness`` and ``study
random``: some feasible point did); 5 a numerical failure no solver resolved; 6 several deputies
flown came closer than the keep-out distance; 130 interrupted (one line: what was kept, how to
resume).
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence
from typing import Any, NoReturn

from formfly.describe import describe, format_describe
from formfly.output import dumps
from formfly.scenario import Scenario, ScenarioError, load_scenario

EXIT_OK = 0
EXIT_BAD_INPUT = 2
EXIT_INFEASIBLE = 3
EXIT_MISSED = 4  #: the run was flown but ended outside the terminal box
EXIT_NUMERICAL = 5  #: a numerical failure that no solver resolved
EXIT_KEEP_OUT = 6  #: several deputies were flown and came closer than the keep-out distance
EXIT_INTERRUPTED = 130  #: Ctrl-C (128 + SIGINT, the shells' convention)


class _Parser(argparse.ArgumentParser):
    """argparse with formfly's error form: one line on stderr, exit status 2."""

    def error(self, message: str) -> NoReturn:
        self.exit(EXIT_BAD_INPUT, f"{self.prog}: error: {message}\n")


def _scenario_args(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "scenario",
        nargs="?",
        default="wu2010",
        help="shipped scenario name or path to a TOML file (default: wu2010)",
    )
    parser.add_argument(
        "--set",
        dest="overrides",
        action="append",
        default=[],
        metavar="SECTION.KEY=VALUE",
        help="override a scenario value (TOML syntax), e.g. --set guidance.N=140; repeatable",
    )
    parser.add_argument("--json", action="store_true", help="print the summary as JSON only")


def build_parser() -> argparse.ArgumentParser:
    """The argument parser of the ``formfly`` command."""
    parser = _Parser(
        prog="formfly",
        description="Fuel-optimal formation initialization with a body-fixed thruster "
        "(Wu et al., Aerosp. Sci. Technol. 14, 2010).",
    )
    from formfly import __version__

    parser.add_argument("--version", action="version", version=f"formfly {__version__}")
    commands = parser.add_subparsers(dest="command", required=True, parser_class=_Parser)
    p = commands.add_parser("describe", help="the scenario, the chief's orbit, the desired state")
    _scenario_args(p)
    p = commands.add_parser("plan", help="the fuel-optimal SOCP plan only")
    _scenario_args(p)
    _out_arg(p)
    p = commands.add_parser("run", help="plan and closed-loop simulation (paper Fig. 3-10)")
    _scenario_args(p)
    _out_arg(p)
    p.add_argument(
        "--plant",
        choices=("formfly", "basilisk"),
        help="what integrates the true motion (simulation.plant; basilisk: pip install "
        "'formfly[basilisk]')",
    )
    from formfly.studies import study_names

    p = commands.add_parser(
        "study",
        help="a parameter study of the paper (Fig. 11-16), or robustness: closed-loop runs "
        "over a family of scenarios",
    )
    p.add_argument("name", choices=study_names(), help="which study")
    _scenario_args(p)
    _out_arg(p)
    _executor_args(p)
    p.add_argument(
        "--grid",
        action="append",
        default=[],
        metavar="KEY=VALUES",
        help="replace a grid axis: KEY=[v1, v2, ...] or KEY=start:stop:count "
        "(robustness: KEY=[] drops that part of the family)",
    )
    p.add_argument(
        "--runs", type=_positive_int, help="random: number of scenarios drawn (default 100)"
    )
    p.add_argument("--seed", type=int, help="random: campaign seed (default 0)")
    p = commands.add_parser("montecarlo", help="closed-loop runs under dispersions")
    _scenario_args(p)
    _out_arg(p)
    _executor_args(p)
    p.add_argument("--runs", type=_positive_int, required=True, help="number of draws")
    p.add_argument("--seed", type=int, default=0, help="campaign seed (default 0)")
    p = commands.add_parser(
        "export-solver",
        help="flight-style C code of the closed loop's plan solver for the scenario's shape",
    )
    _scenario_args(p)
    p.add_argument("--out", metavar="DIR", required=True, help="folder for the C code")
    p.add_argument(
        "--build",
        action="store_true",
        help="also compile it with the system's C compiler and run its example (the "
        "scenario's first plan, checked against the Python solver, timed)",
    )
    return parser


def _positive_int(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a whole number") from None
    if value < 1:
        raise argparse.ArgumentTypeError(f"{text!r} must be at least 1")
    return value


def _executor_args(parser: argparse.ArgumentParser) -> None:
    import os

    parser.add_argument(
        "--workers",
        type=_positive_int,
        default=os.cpu_count() or 1,
        help="local worker processes (default: all cores)",
    )
    parser.add_argument(
        "--scheduler",
        metavar="ADDR",
        help="run on a Dask cluster at this address (tcp://host:8786)",
    )


def _out_arg(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--out", metavar="DIR", help="output folder (default ./out/<command>-<name>)"
    )


def _out_dir(
    args: argparse.Namespace,
    scenario: Scenario,
    label: str | None = None,
    suffix: str | None = None,
    writes: list[str] | None = None,
):
    """``--out``, or ``out/<command>-<name>[-<suffix>]`` (``label`` in place of the command);
    the files of ``writes`` (names or patterns) left there by an earlier run are removed."""
    from formfly.output import prepare_out, remove_outputs

    default = f"out/{label or args.command}-{scenario.name}" + (f"-{suffix}" if suffix else "")
    out = prepare_out(args.out or default)
    remove_outputs(out, writes or [])
    args.out_path = out  # for the interrupt's message
    return out


def _load(args: argparse.Namespace) -> Scenario:
    overrides = list(args.overrides)
    if getattr(args, "plant", None):
        overrides.append(f'simulation.plant="{args.plant}"')
    scenario = load_scenario(args.scenario, overrides)
    if scenario.simulation.plant == "basilisk":
        from formfly.basilisk_plant import INSTALL_HINT, basilisk_available

        if not basilisk_available():
            raise ScenarioError("simulation.plant", "basilisk", INSTALL_HINT)
    return scenario


def _emit(summary: dict[str, Any], as_json: bool, text: str) -> None:
    print(dumps(summary) if as_json else text)


def _cmd_describe(args: argparse.Namespace) -> int:
    summary = describe(_load(args))
    _emit(summary, args.json, format_describe(summary) if not args.json else "")
    return EXIT_OK


def _cmd_plan(args: argparse.Namespace) -> int:
    from formfly.figures import plan_figures
    from formfly.guidance import plan
    from formfly.guidance.planner import NODE_TABLE_COLUMNS
    from formfly.output import write_json, write_table
    from formfly.report import format_plan

    scenario = _load(args)
    out = _out_dir(args, scenario, writes=PLAN_FILES)
    if scenario.is_formation:
        return _plan_formation(args, scenario, out)
    result = plan(scenario)
    write_json(out / "summary.json", result.summary)
    if result.a is not None:
        write_table(out / "plan.csv", NODE_TABLE_COLUMNS, result.node_table())
        plan_figures(result, out)
    _emit(result.summary, args.json, format_plan(result.summary, out))
    if result.status != "optimal":
        print(
            f"formfly: {result.status}: {result.message or 'the solver did not return a plan'}",
            file=sys.stderr,
        )
        return EXIT_INFEASIBLE if result.status == "infeasible" else EXIT_NUMERICAL
    return EXIT_OK


def _plan_formation(args: argparse.Namespace, scenario: Scenario, out) -> int:
    from formfly.figures import formation_plan_figures
    from formfly.formation_loop import plan_formation, plan_table
    from formfly.output import write_json, write_named_table
    from formfly.report import format_formation_plan

    fp = plan_formation(scenario)
    write_json(out / "summary.json", fp.summary)
    if fp.status != "infeasible":
        write_named_table(out / "plan_independent.csv", *plan_table(fp.independent, fp.names))
        formation_plan_figures(fp, out)
    if fp.feasible:
        write_named_table(out / "plan.csv", *plan_table(fp.plans, fp.names))
    _emit(fp.summary, args.json, format_formation_plan(fp.summary, out))
    if not fp.feasible:
        print(f"formfly: {fp.status}: {fp.message}", file=sys.stderr)
        return EXIT_INFEASIBLE if fp.status in ("infeasible", "not_separable") else EXIT_NUMERICAL
    return EXIT_OK


def _run_formation(args: argparse.Namespace, scenario: Scenario, out, progress) -> int:
    from formfly.figures import formation_plan_figures, formation_run_figures
    from formfly.formation_loop import FormationInfeasible, plan_table, simulate_formation
    from formfly.output import write_json, write_named_table
    from formfly.report import format_formation_run, write_formation_report_html

    try:
        result = simulate_formation(scenario, progress=progress)
    except FormationInfeasible as exc:
        fp = exc.plan
        summary = {"landed": False, "status": fp.status, "plan": fp.summary}
        write_json(out / "summary.json", summary)
        if args.json:
            print(dumps(summary))
        print(f"formfly: {fp.status}: {fp.message}", file=sys.stderr)
        return EXIT_INFEASIBLE if fp.status in ("infeasible", "not_separable") else EXIT_NUMERICAL
    write_json(out / "summary.json", result.summary)
    write_named_table(out / "trajectory.csv", *result.trajectory_table())
    write_named_table(out / "plan.csv", *plan_table(result.plan.plans, result.names))
    write_named_table(out / "plan_independent.csv",
                      *plan_table(result.plan.independent, result.names))  # fmt: skip
    figures = formation_run_figures(result, out) + formation_plan_figures(result.plan, out)
    write_formation_report_html(out / "report.html", result.summary, figures)
    _emit(result.summary, args.json, format_formation_run(result.summary, out))
    if not result.kept_apart:
        return EXIT_KEEP_OUT
    return EXIT_OK if result.landed else EXIT_MISSED


def _single_deputy(scenario: Scenario, command: str) -> None:
    """Campaigns and the C export take one deputy: a formation is bad input for them."""
    scenario.require_single_deputy(
        f"formfly {command} takes a single [deputy]; plan and run take [[deputies]]"
    )


def _cmd_run(args: argparse.Namespace) -> int:
    from formfly.campaign import progress_bar
    from formfly.figures import RUN_FIGURES, plan_figures, run_figures
    from formfly.output import write_json, write_table
    from formfly.report import format_run, write_report_html
    from formfly.simulation import TRAJECTORY_COLUMNS, InfeasiblePlan, simulate

    scenario = _load(args)
    run_files = [*RUN_FILES, "plan_*.png", *(f"{name}.png" for name in RUN_FIGURES),
                 *FORMATION_FILES]  # fmt: skip
    out = _out_dir(args, scenario, suffix=scenario.guidance.mode, writes=run_files)
    # progress on stderr once the run has taken two seconds
    with progress_bar(1, f"formfly run {scenario.name}", "step", delay=2.0, leave=False) as bar:

        def progress(step: int, total: int) -> None:
            bar.total = total
            bar.update(step - bar.n)

        if scenario.is_formation:
            return _run_formation(args, scenario, out, progress)
        try:
            result = simulate(scenario, progress=progress)
        except InfeasiblePlan as exc:
            summary = {"landed": False, "status": exc.plan.status, "plan": exc.plan.summary}
            write_json(out / "summary.json", summary)
            if args.json:
                print(dumps(summary))
            status = exc.plan.status
            print(f"formfly: {status}: {exc.plan.message or status}", file=sys.stderr)
            return EXIT_INFEASIBLE if status == "infeasible" else EXIT_NUMERICAL
    write_json(out / "summary.json", result.summary)
    write_table(out / "trajectory.csv", TRAJECTORY_COLUMNS, result.trajectory)
    figures = run_figures(result, out) + plan_figures(result.first_plan, out)
    g = scenario.guidance
    write_report_html(
        out / "report.html", result.summary, figures, (g.box_position_m, g.box_velocity_mps)
    )
    _emit(result.summary, args.json, format_run(result.summary, out))
    return EXIT_OK if result.landed else EXIT_MISSED


def _cmd_study(args: argparse.Namespace) -> int:
    from formfly.output import write_json
    from formfly.studies import (
        build_study,
        format_robustness,
        robustness_summary,
        study_definition,
        study_figure,
    )

    if args.name == "random":
        return _cmd_study_random(args)
    if args.runs is not None or args.seed is not None:
        raise ScenarioError("--runs/--seed", args.name, "only study random takes them")
    scenario = _load(args)
    _single_deputy(scenario, "study")
    out = _out_dir(args, scenario, f"study-{args.name}")
    campaign = build_study(args.name, scenario, out, args.grid)
    rows = campaign.run(args.workers, args.scheduler, desc=f"study {args.name}")
    figure = study_figure(
        args.name, rows, scenario, out / f"study_{args.name.replace('-', '_')}.png"
    )
    summary = {
        "study": args.name,
        "points": len(rows),
        "resumed": campaign.resumed,
        "infeasible": sum(r.get("status") == "infeasible" for r in rows),
        "other_status": sum(r.get("status") not in ("optimal", "infeasible") for r in rows),
        "figure": figure.name,
        "results": "results.csv",
    }
    closed_loop = study_definition(args.name).family
    if closed_loop:
        summary.update(robustness_summary(rows, scenario))
        summary["other_status"] = summary["failed"]
    write_json(out / "summary.json", summary)
    if args.json:
        print(dumps(rows))
    elif closed_loop:
        print(format_robustness(summary, out))
    else:
        print(
            f"study {args.name}: {len(rows)} points ({summary['infeasible']} infeasible), "
            f"files in {out}"
        )
    if campaign.resumed and not args.json:
        print(_resumed_text(campaign.resumed, len(rows), out))
    if closed_loop and summary["missed"]:
        return EXIT_MISSED
    if closed_loop and summary["failed"]:
        return EXIT_NUMERICAL
    return EXIT_OK


def _cmd_study_random(args: argparse.Namespace) -> int:
    """``formfly study random``: closed-loop runs over drawn scenarios (docs/studies.md)."""
    from formfly.figures import random_study_plot
    from formfly.output import write_json
    from formfly.random_study import (
        DEFAULT_RUNS,
        build_random_study,
        format_random,
        random_summary,
    )
    from formfly.scenario import parse_override

    if args.grid:
        raise ScenarioError("--grid", args.grid[0], "study random has no grid (--runs, --seed)")
    _load(args)  # the base scenario with the --set keys: bad input refused before any run
    base = load_scenario(args.scenario)
    _single_deputy(base, "study")
    runs = DEFAULT_RUNS if args.runs is None else args.runs
    seed = 0 if args.seed is None else args.seed
    out = _out_dir(args, base, "study-random", suffix=f"s{seed}")
    user = dict(parse_override(text) for text in args.overrides)
    campaign = build_random_study(base, out, runs, seed, user, source=args.scenario)
    rows = campaign.run(args.workers, args.scheduler, desc="study random")
    figure = random_study_plot(rows, out / "study_random.png")
    summary = {
        **random_summary(rows, args.scenario, seed),
        "resumed": campaign.resumed,
        "figure": figure.name,
        "results": "results.csv",
    }
    write_json(out / "summary.json", summary)
    if args.json:
        print(dumps(rows))
    else:
        print(format_random(summary, out))
        if campaign.resumed:
            print(_resumed_text(campaign.resumed, len(rows), out))
    counts = summary["counts"]
    if counts["missed"]:
        return EXIT_MISSED
    if counts["failed"]:
        return EXIT_NUMERICAL
    return EXIT_OK


def _cmd_montecarlo(args: argparse.Namespace) -> int:
    from formfly.figures import montecarlo_figures
    from formfly.montecarlo import build_montecarlo, summarize
    from formfly.output import write_json

    scenario = _load(args)
    _single_deputy(scenario, "montecarlo")
    out = _out_dir(args, scenario)
    campaign = build_montecarlo(scenario, out, args.runs, args.seed)
    rows = campaign.run(args.workers, args.scheduler, desc="montecarlo")
    summary = summarize(rows, scenario, args.seed)
    summary["resumed"] = campaign.resumed
    write_json(out / "summary.json", summary)
    montecarlo_figures(rows, scenario, out)
    if args.json:
        print(dumps(summary))
    else:

        def limit(v: dict) -> str:
            rate = v.get("navigation_limited_hit_rate")
            return "" if rate is None else f" (the navigation allows {rate:.1%})"

        parts = [
            f"{m}: hit rate {v['hit_rate']:.1%}{limit(v)}, delta-v mean "
            f"{v['delta_v_mps_mean'] or 0:.4f} m/s"
            for m, v in summary["by_mode"].items()
        ]
        print(f"montecarlo: {args.runs} runs; " + "; ".join(parts) + f"; files in {out}")
        if campaign.resumed:
            print(_resumed_text(campaign.resumed, len(rows), out))
    return EXIT_OK


def _cmd_export_solver(args: argparse.Namespace) -> int:
    from pathlib import Path

    from formfly.export import ExportError, compiler, export_solver, run_example
    from formfly.simulation import InfeasiblePlan

    scenario = _load(args)
    _single_deputy(scenario, "export-solver")
    if args.build and compiler() is None:
        print("formfly: error: --build: no C compiler found (set CC, or install cc, gcc or "
              "clang)", file=sys.stderr)  # fmt: skip
        return EXIT_BAD_INPUT
    from formfly.output import prepare_out

    out = prepare_out(Path(args.out))  # (an unwritable --out is bad input, before the run)
    args.out_path = out
    try:
        summary = export_solver(scenario, out)
        if args.build:
            summary["example"] = run_example(out)
    except InfeasiblePlan as exc:
        status = exc.plan.status
        print(f"formfly: {status}: {exc.plan.message or status}", file=sys.stderr)
        return EXIT_INFEASIBLE if status == "infeasible" else EXIT_NUMERICAL
    except ExportError as exc:
        print(f"formfly: export-solver: {exc}", file=sys.stderr)
        return EXIT_NUMERICAL
    if args.json:
        print(dumps(summary))
    else:
        print(
            f"export-solver {scenario.name}: C solver of the {summary['nodes']}-node plan program "
            f"({summary['variables']} variables, {summary['rows']} rows, half-bandwidth "
            f"{summary['half_bandwidth']}, static workspace "
            f"{summary['workspace_bytes'] / 1024:.0f} KiB); files in {out}"
        )
        if "example" in summary:
            ex = summary["example"]
            print(
                f"  built and run: {ex['status']} in {ex['iterations']} iterations, objective "
                f"{ex['objective']:.9g} (Python {summary['objective']:.9g}), "
                f"{ex['solve_ms']:.2f} ms per solve"
            )
    if "example" in summary and not summary["example"]["matches"]:
        return EXIT_NUMERICAL
    return EXIT_OK


def _resumed_text(resumed: int, total: int, out) -> str:
    return (
        f"  resumed: {resumed} of {total} points were already in {out}/results.csv and were "
        "not run again"
    )


#: What ``plan`` writes in its folder (figures: ``plan_*.png``), removed before it writes anew.
#: What a formation's plan and run write besides (deputies' figures are named after them).
FORMATION_FILES = ["plan.csv", "plan_independent.csv", "formation_*.png", "*_fig0*.png"]
PLAN_FILES = ["summary.json", "plan.csv", "plan_*.png", "plan_independent.csv", "formation_*.png"]
#: What ``run`` writes besides its figures (``figures.RUN_FIGURES``).
RUN_FILES = ["summary.json", "trajectory.csv", "report.html"]


_COMMANDS = {
    "describe": _cmd_describe,
    "plan": _cmd_plan,
    "run": _cmd_run,
    "study": _cmd_study,
    "montecarlo": _cmd_montecarlo,
    "export-solver": _cmd_export_solver,
}


def main(argv: Sequence[str] | None = None) -> int:
    """Run the command line; returns the exit status."""
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return _COMMANDS[args.command](args)
    except ScenarioError as exc:
        print(f"formfly: error: {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except KeyboardInterrupt:
        print(f"formfly: interrupted; {_kept(args)}", file=sys.stderr)
        return EXIT_INTERRUPTED


def _kept(args: argparse.Namespace) -> str:
    """What an interrupted command leaves behind, and how to go on."""
    out = getattr(args, "out_path", None)
    if out is None:
        return "nothing was written"
    if args.command == "export-solver":
        return f"the files in {out} may be incomplete; run it again"
    if args.command in ("study", "montecarlo"):
        return (
            f"the points finished so far are in {out}/results.csv; the same command resumes "
            "from them"
        )
    if (out / "summary.json").exists():  # interrupted while writing its files
        return f"this {args.command}'s files in {out} are incomplete; run it again"
    return f"nothing of this {args.command} was written in {out}"


def run() -> NoReturn:
    """Console-script entry point."""
    try:
        status = main()
        sys.stdout.flush()
    except KeyboardInterrupt:  # between commands' own handling (argument parsing, imports)
        print("formfly: interrupted; nothing was written", file=sys.stderr)
        status = EXIT_INTERRUPTED
    except BrokenPipeError:  # e.g. `formfly describe --json | head`: the reader left, not an error
        sys.stdout = None  # type: ignore[assignment]  # nothing more can be written
        status = EXIT_OK
    sys.exit(status)


if __name__ == "__main__":
    run()
