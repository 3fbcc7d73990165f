"""``edge health``: ask a running appliance how it is (exit status for scripts)."""

from __future__ import annotations

import argparse
import json

from edge.errors import EdgeError
from edge.health.client import fetch_health, summary_lines

DEFAULT_URL = "http://127.0.0.1:8081"
EXIT_UNHEALTHY = 1  # unreachable is the CLI's EdgeError exit, 2


def register(sub: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    p = sub.add_parser(
        "health",
        help="query a running appliance's health endpoint (exit 0 healthy, 1 not, 2 unreachable)",
    )
    p.add_argument("--url", default=DEFAULT_URL, help=f"health endpoint (default {DEFAULT_URL})")
    p.add_argument("--json", action="store_true", help="print the snapshot as JSON")
    p.add_argument(
        "--timeout", type=float, default=3.0, help="seconds to wait for an answer (default 3)"
    )
    p.set_defaults(func=cmd_health)


def cmd_health(args: argparse.Namespace) -> int:
    if not args.timeout > 0:
        raise EdgeError(f"--timeout must be a positive number of seconds, got {args.timeout}")
    status, snap = fetch_health(args.url, args.timeout)
    if args.json:
        print(json.dumps(snap, indent=1))
    else:
        print("\n".join(summary_lines(args.url, status, snap)))
    return 0 if status == 200 and snap.get("healthy") is True else EXIT_UNHEALTHY
