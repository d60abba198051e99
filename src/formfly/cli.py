"""The ``formfly`` command line (CONTRACT.md, "Commands").

Exit status: 0 done; 2 bad input (one line on stderr naming the key and the value, never a
traceback); 3 no feasible plan.
"""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Sequence
from typing import Any, NoReturn

from formfly.describe import describe, format_describe
from formfly.scenario import Scenario, ScenarioError, load_scenario

EXIT_OK = 0
EXIT_BAD_INPUT = 2
EXIT_INFEASIBLE = 3


class _Parser(argparse.ArgumentParser):
    """argparse with CONTRACT's error form: one line on stderr, exit status 2."""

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
    return parser


def _load(args: argparse.Namespace) -> Scenario:
    return load_scenario(args.scenario, args.overrides)


def _emit(summary: dict[str, Any], as_json: bool, text: str) -> None:
    if as_json:
        json.dump(summary, sys.stdout, indent=2, allow_nan=True)
        sys.stdout.write("\n")
    else:
        print(text)


def _cmd_describe(args: argparse.Namespace) -> int:
    summary = describe(_load(args))
    _emit(summary, args.json, format_describe(summary) if not args.json else "")
    return EXIT_OK


_COMMANDS = {"describe": _cmd_describe}


def main(argv: Sequence[str] | None = None) -> int:
    """Run the command line; returns the exit status."""
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return _COMMANDS[args.command](args)
    except ScenarioError as exc:
        print(f"formfly: error: {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT


def run() -> NoReturn:
    """Console-script entry point."""
    try:
        status = main()
        sys.stdout.flush()
    except BrokenPipeError:  # e.g. `formfly describe --json | head`: the reader left, not an error
        sys.stdout = None  # type: ignore[assignment]  # nothing more can be written
        status = EXIT_OK
    sys.exit(status)


if __name__ == "__main__":
    run()
