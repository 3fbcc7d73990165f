"""The ``edge`` command: the only place that prints for people and maps errors to exit codes.

Each sub-module registers its sub-commands with ``register(subparsers)``; a
command function takes the parsed arguments and returns the exit status.
Errors of the project (:class:`edge.errors.EdgeError`) become one line on
stderr and exit status 2; anything else is a bug and shows its traceback.
"""

from __future__ import annotations

import argparse
import importlib
import logging
import os
import sys
from collections.abc import Sequence

from edge.errors import EdgeError

# Sub-command modules, in the order ``edge --help`` lists them.
COMMAND_MODULES = (
    "edge.cli.detection",
    "edge.cli.calibration",
    "edge.cli.camera",
    "edge.cli.rfid",
    "edge.cli.models",
    "edge.cli.plc",
    "edge.cli.service",
    "edge.cli.warmup",
    "edge.cli.cycles",
    "edge.cli.health",
)

EXIT_ERROR = 2


class VersionAction(argparse.Action):
    """``--version``: the package version and the git revision it was built from."""

    def __init__(self, option_strings: Sequence[str], dest: str, **kwargs: object) -> None:
        super().__init__(option_strings, dest, nargs=0, help="show the version and exit")

    def __call__(self, parser: argparse.ArgumentParser, *args: object) -> None:
        from edge.build_info import build_info  # runs git in a checkout: only when asked

        print(f"edge {build_info()}")
        parser.exit()


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="edge",
        description="Euro pallet load detection appliance (PMD camera, RFID, PLC).",
    )
    parser.add_argument("--version", action=VersionAction)
    parser.add_argument(
        "--log-level",
        default="WARNING",
        choices=["DEBUG", "INFO", "WARNING", "ERROR"],
        help="log level for messages on stderr (default WARNING)",
    )
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)
    for name in COMMAND_MODULES:
        importlib.import_module(name).register(sub)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    logging.basicConfig(level=args.log_level, format="%(levelname)s %(name)s: %(message)s")
    try:
        return int(args.func(args))
    except EdgeError as err:
        print(f"edge {args.command}: error: {err}", file=sys.stderr)
        return EXIT_ERROR
    except KeyboardInterrupt:
        return 130
    except BrokenPipeError:
        # The reader of our output went away (``edge detect ... | head``): not an error.
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
        return 0
