"""Health of the appliance: metrics, the health HTTP endpoint and the picture of the last cycle."""

from edge.health.metrics import Metrics
from edge.health.picture import LastCycle, cycle_page, cycle_png, reason_lines
from edge.health.server import HealthServer, HealthServerError

__all__ = [
    "HealthServer",
    "HealthServerError",
    "LastCycle",
    "Metrics",
    "cycle_page",
    "cycle_png",
    "reason_lines",
]
