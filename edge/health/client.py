"""Asking a running appliance how it is (``edge health``)."""

from __future__ import annotations

import json
import urllib.error
import urllib.request
from collections.abc import Mapping
from typing import Any

from edge.errors import EdgeError


class HealthUnreachableError(EdgeError):
    """The health endpoint did not answer, or answered with something that is not ours."""


def fetch_health(url: str, timeout: float = 3.0) -> tuple[int, Mapping[str, Any]]:
    """GET ``url``/health: the HTTP status and the snapshot.

    A 503 (unhealthy) or 500 (the snapshot failed) is an answer, not an error;
    :class:`HealthUnreachableError` when nothing answers in time or the answer
    is not a JSON object.
    """
    target = url.rstrip("/") + "/health"
    if not target.startswith(("http://", "https://")):
        raise HealthUnreachableError(f"{url}: not an http:// URL")
    try:
        with urllib.request.urlopen(target, timeout=timeout) as response:  # noqa: S310 - http(s) only
            status, body = int(response.status), response.read()
    except urllib.error.HTTPError as err:
        status, body = int(err.code), err.read()
    except (urllib.error.URLError, OSError, ValueError) as err:
        reason = getattr(err, "reason", err)
        raise HealthUnreachableError(f"cannot reach {target}: {reason}") from err
    try:
        data = json.loads(body)
    except (UnicodeDecodeError, json.JSONDecodeError):
        if status >= 500:  # our server's 500 is a line of text: reachable, but not healthy
            return status, {"healthy": False, "error": body.decode("utf-8", "replace").strip()}
        raise HealthUnreachableError(
            f"{target} answered HTTP {status} but not with JSON: is it an edge appliance?"
        ) from None
    if not isinstance(data, Mapping):
        raise HealthUnreachableError(f"{target} answered JSON that is not an object")
    return status, data


def summary_lines(url: str, status: int, snap: Mapping[str, Any]) -> list[str]:
    """A one-line head and one line per component, for people."""
    healthy = snap.get("healthy") is True and status == 200
    head = f"{url}: {'healthy' if healthy else 'NOT healthy'} (HTTP {status})"
    uptime = snap.get("uptime_s")
    if isinstance(uptime, int | float):
        head += f", up {_duration(float(uptime))}"
    last = snap.get("last_cycle")
    if isinstance(last, Mapping):
        head += f", last cycle {last.get('number', '?')} {last.get('verdict', '?')}"
        if last.get("pallet_id"):
            head += f" (pallet {last['pallet_id']})"
    elif "last_cycle" in snap:
        head += ", no cycle yet"
    lines = [head]
    if snap.get("error"):
        lines.append(f"  error: {snap['error']}")
    components = snap.get("components")
    if isinstance(components, Mapping):
        width = max((len(str(n)) for n in components), default=0)
        for name, info in components.items():
            info = info if isinstance(info, Mapping) else {"state": str(info)}
            state = str(info.get("state", "?"))
            detail = str(info.get("detail", ""))
            lines.append(f"  {str(name):<{width}}  {state:<8}  {detail}".rstrip())
    return lines


def _duration(seconds: float) -> str:
    s = int(seconds)
    d, s = divmod(s, 86400)
    h, s = divmod(s, 3600)
    m, s = divmod(s, 60)
    if d:
        return f"{d}d{h:02d}h"
    if h:
        return f"{h}h{m:02d}m"
    return f"{m}m{s:02d}s"
