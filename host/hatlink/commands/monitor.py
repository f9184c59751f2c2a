"""``hatlink monitor SOURCE``: the live terminal view of a session, with no robot to move.

A thin shell: it runs exactly what ``hatlink teleop SOURCE --robot sim --monitor``
runs (the same Session, Teleop, safety gate and switch input), so the view
shows what a real robot would be told; the commands go to the kinematic
simulated Stretch, which moves nothing.  The view is in docs/live-view.md.
"""

from __future__ import annotations

import argparse
import sys

from .linkopts import add_link_options
from .webopts import add_web_options


def register(sub: "argparse._SubParsersAction[argparse.ArgumentParser]") -> None:
    from .teleop import SWITCHES

    p = sub.add_parser(
        "monitor",
        help="live terminal view of head tilt, thresholds, mode and commands (moves no robot)",
        description=(
            "Open SOURCE (ble:NAME, serial:PORT, sim:..., replay:FILE) and show it live: roll and pitch "
            "against the profile's dead zone and saturation, what each tilt does in the current mode, "
            "mode and state, what the switch input waits for, the speeds a robot would be given after "
            "the safety gate, the gate's interventions and the link's health. It runs the same session as "
            "'hatlink teleop --monitor', but the commands go to a simulated Stretch: no robot moves. "
            "Ctrl-C ends it."
        ),
    )
    p.add_argument("source", help="link URL, e.g. ble:HAT-1A2B, serial:/dev/ttyUSB0, sim:blanket, replay:FILE")
    p.add_argument("--profile", default=None, help="Teleop profile: paper (default), study, a user profile or a TOML path")
    p.add_argument("--switch", choices=SWITCHES, default=None,
                   help="who decides start/stop/modes, as for 'hatlink teleop' (default: script for a built-in "
                   "sim: motion, else clicker)")
    p.add_argument("--duration", type=float, metavar="S", help="stop after S seconds of session time")
    p.add_argument("--mic", default=None, metavar="DEVICE", help="microphone for --switch speech")
    add_link_options(p)
    add_web_options(p)  # --web/--host/--camera: teleop's run serves them
    p.set_defaults(func=run)


def teleop_args(args: argparse.Namespace) -> argparse.Namespace:
    """The ``hatlink teleop`` arguments this monitor stands for: teleop's defaults,
    this command's options, ``--robot sim --monitor``."""
    from . import teleop

    parser = argparse.ArgumentParser(prog="hatlink")
    teleop.register(parser.add_subparsers(dest="command"))
    ns = parser.parse_args(["teleop", args.source])  # every teleop option at its default
    for k, v in vars(args).items():
        if k not in ("func", "subcommand_parsers"):
            setattr(ns, k, v)
    ns.robot = "sim"
    ns.monitor = True
    ns.quiet = False
    ns.prog_name = "hatlink monitor"
    return ns


def run(args: argparse.Namespace) -> int:
    from . import teleop

    print("hatlink monitor: no robot moves; the commands go to a simulated Stretch "
          "(the view shows what a robot would be told)", file=sys.stderr)
    return teleop.run(teleop_args(args))
