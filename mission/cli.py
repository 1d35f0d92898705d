"""The `mission` command line: one sub-command per module in :mod:`mission.commands`."""

from __future__ import annotations

import argparse
import importlib
import os
import sys

from mission import __version__
from mission.errors import EXIT_USAGE, MissionError
from planner.params import ParamError

# Sub-command name -> module under mission.commands. Order is the order of `mission --help`.
COMMANDS: dict[str, str] = {
    "plan": "plan",
    "validate": "validate",
    "datasets": "datasets",
    "bench": "bench",
    "export": "export",
    "upload": "upload",
    "download": "download",
    "clear": "clear",
    "sim": "sim",
    "run": "run",
    "analyze": "analyze",
}


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="mission",
        description="Plan, upload, drive, log and analyse weed-removal missions.",
    )
    parser.add_argument("--version", action="version", version=f"%(prog)s {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    sub.required = True
    for module_name in COMMANDS.values():
        try:
            module = importlib.import_module(f"mission.commands.{module_name}")
        except ModuleNotFoundError as exc:
            if exc.name == f"mission.commands.{module_name}":
                continue  # command not built yet
            raise
        module.add_parser(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return int(args.func(args) or 0)
    except MissionError as exc:
        print(f"mission {args.command}: error: {exc}", file=sys.stderr)
        return exc.exit_code
    except ParamError as exc:
        # A parameter error escaping a command (not caught where the file is read) is bad input.
        print(f"mission {args.command}: error: column '{exc.key}': {exc}", file=sys.stderr)
        return EXIT_USAGE
    except KeyboardInterrupt:
        print(f"mission {args.command}: interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:
        # The reader went away (e.g. `| head`): silence the final flush and report it the way
        # a SIGPIPE death would, never as success.
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
        return 128 + 13


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
