"""``edge warm-up``: the detection's kernels compiled into the cache ``edge run`` loads them from.

The Debian package's postinst runs it as the service's user, so that the first
start after an install loads the kernels instead of compiling them (about 20 s
before ``READY=1``). Run by hand as that user (``sudo -u edge edge warm-up
--config /etc/edge/cell.yaml``) after moving the state folder or the disk to
another PC: numba's cache holds machine code for one CPU model.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
from pathlib import Path

from edge.cli.state import cell_config


def register(sub: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    w = sub.add_parser(
        "warm-up",
        help="compile the detection's kernels into the cache the service loads them from",
    )
    w.add_argument("--config", type=Path, help="cell configuration (.yaml); default: the defaults")
    w.add_argument("--json", action="store_true", help="print what was done as JSON")
    w.set_defaults(func=cmd_warm_up)


def cmd_warm_up(args: argparse.Namespace) -> int:
    """Exit 0 when the kernels are in use (or the configured detection has none), else 1."""
    from edge.kernel_cache import load_kernels  # imports numba: only when asked

    kernels = load_kernels(cell_config(args.config))
    if args.json:
        print(json.dumps(dataclasses.asdict(kernels), indent=2))
    else:
        print(f"detection kernels: {kernels.describe()}")
    return 0 if kernels.in_use or not kernels.needed else 1
