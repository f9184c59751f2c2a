"""The ``hatlink`` command: a thin argparse shell over the library.

Each subcommand lives in its own module under ``hatlink.commands`` and
defines ``register(subparsers)``, which adds its parser and sets
``func(args) -> int`` as the default.  Add a module name to COMMANDS to add
a subcommand.
"""

from __future__ import annotations

import argparse
import importlib
import logging
import sys

from . import __version__
from .errors import HatlinkError

COMMANDS = [
    "doctor",
    "config",
    "demo",
    "teleop",
    "monitor",
    "plot",
    "scan",
    "pair",
    "record",
    "decode",
    "profile",
    "export",
]


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="hatlink",
        description="Head-worn teleoperation hat: receive, record, decode and drive.",
    )
    parser.add_argument("--version", action="version", version=f"hatlink {__version__}")
    parser.add_argument("-v", "--verbose", action="count", default=0, help="more log output (-vv for debug)")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name in COMMANDS:
        importlib.import_module(f"hatlink.commands.{name}").register(sub)
    parser.set_defaults(subcommand_parsers=sub.choices)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args, extra = parser.parse_known_args(argv)
    if extra:
        sub = args.subcommand_parsers.get(args.command, parser) if args.command else parser
        hint = ""
        if any(a.startswith("--speed") for a in extra):
            hint = " (the speed is an option of the source URL, e.g. sim:blanket?speed=1 or replay:x.hcap?speed=max)"
        sub.error(f"unrecognized arguments: {' '.join(extra)}{hint}")
    level = logging.WARNING - 10 * min(args.verbose, 2)
    logging.basicConfig(level=level, format="%(levelname)s %(name)s: %(message)s")
    if not getattr(args, "func", None):
        parser.print_help()
        return 2
    from .commands.sigterm import EXIT_TERMINATED, sigterm_interrupts

    with sigterm_interrupts() as term:  # SIGTERM closes links and stops robots as Ctrl-C does
        try:
            rc = int(args.func(args) or 0)
        except HatlinkError as e:
            print(f"hatlink {args.command}: error: {e}", file=sys.stderr)
            rc = 1
        except KeyboardInterrupt:
            print(f"hatlink {args.command}: {'terminated' if term.fired else 'interrupted'}", file=sys.stderr)
            return EXIT_TERMINATED if term.fired else 130
    if term.fired:
        print(f"hatlink {args.command}: terminated", file=sys.stderr)
        return EXIT_TERMINATED
    return rc
