"""`embank` command line: a thin root that lets each area register its own subcommands.

Each module in COMMAND_MODULES defines ``register(subparsers)``, adding parsers whose
``func(args) -> int`` runs the command. Those modules import their heavy libraries inside
the command functions, so `embank --help` stays fast. A UsageError (bad input named in one
sentence) exits with code 2 and leaves no output file.
"""

from __future__ import annotations

import argparse
import importlib
import sys

COMMAND_MODULES = (
    "embank.cmd_terrain",  # grid, info
    "embank.cmd_design",  # design
    "embank.cmd_simulate",  # simulate
    "embank.cmd_service",  # serve, token
    "embank.cmd_bridge",  # relay, worker
    "embank.cmd_demo",  # demo
)


DESCRIPTION = (
    "Robotic embankment: grid surveys, design balanced embankments, simulate the excavator, "
    "and run the design service, the rosbridge relay and the excavator worker."
)


class UsageError(Exception):
    """Bad input from the command line or its files: printed as one sentence, exit code 2."""


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="embank", description=DESCRIPTION)
    parser.add_argument(
        "--version", action="store_true", help="print the version and where each area comes from"
    )
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    doctor = sub.add_parser(
        "doctor", help="where each area was imported from; warns when two clones mix"
    )
    doctor.set_defaults(func=_doctor)
    for name in COMMAND_MODULES:
        try:
            module = importlib.import_module(name)
        except ModuleNotFoundError as exc:
            if exc.name != name:
                raise
            continue
        module.register(sub)
    return parser


def _doctor(args: argparse.Namespace) -> int:
    from embank.doctor import report

    text, code = report()
    print(text)
    return code


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if args.version and not args.command:
        return _doctor(args)
    if not getattr(args, "func", None):
        parser.print_help()
        return 2
    try:
        return int(args.func(args) or 0)
    except UsageError as exc:
        print(f"embank {args.command}: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        return 130


if __name__ == "__main__":
    raise SystemExit(main())
