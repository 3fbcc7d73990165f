"""Metrics as a Prometheus scraper reads them (parsed with prometheus_client's own parser)."""

from __future__ import annotations

import math
import threading

import pytest
from prometheus_client.parser import text_string_to_metric_families

from edge.health.metrics import TIME_BUCKETS_S, Metrics


class FakeClock:
    def __init__(self) -> None:
        self.now = 1000.0

    def __call__(self) -> float:
        return self.now


def samples(metrics: Metrics) -> dict[tuple[str, tuple[tuple[str, str], ...]], float]:
    body, ctype = metrics.exposition()
    assert ctype.startswith("text/plain; version=0.0.4")
    out = {}
    for family in text_string_to_metric_families(body.decode("utf-8")):
        for s in family.samples:
            out[(s.name, tuple(sorted(s.labels.items())))] = s.value
    return out


def test_cycles_by_verdict_with_times_and_reasons() -> None:
    m = Metrics()
    m.cycle_done("OK", 0.8)
    m.cycle_done("NOK", 1.2, ["PARCEL_MISSING"])
    m.cycle_done("NOK", 0.004, ["PARCEL_MISSING", "UNEXPECTED_OBJECT"])
    m.cycle_done("FAULT", 12.0, ["CAMERA_LOST"])
    s = samples(m)
    assert s[("edge_cycles_total", (("verdict", "OK"),))] == 1
    assert s[("edge_cycles_total", (("verdict", "NOK"),))] == 2
    assert s[("edge_cycles_total", (("verdict", "FAULT"),))] == 1
    assert s[("edge_nok_reasons_total", (("code", "PARCEL_MISSING"),))] == 2
    assert s[("edge_nok_reasons_total", (("code", "CAMERA_LOST"),))] == 1
    assert s[("edge_cycle_seconds_count", ())] == 4
    assert s[("edge_cycle_seconds_sum", ())] == pytest.approx(14.004)
    assert s[("edge_cycle_seconds_bucket", (("le", "0.005"),))] == 1  # the 4 ms one
    assert s[("edge_cycle_seconds_bucket", (("le", "1.0"),))] == 2
    assert s[("edge_cycle_seconds_bucket", (("le", "10.0"),))] == 3
    assert s[("edge_cycle_seconds_bucket", (("le", "+Inf"),))] == 4  # 12 s is beyond the last


def test_counters_start_at_zero_for_every_verdict() -> None:
    s = samples(Metrics())
    assert {k[1] for k in s if k[0] == "edge_cycles_total"} == {
        (("verdict", v),) for v in ("OK", "NOK", "FAULT")
    }
    assert all(s[k] == 0 for k in s if k[0] == "edge_cycles_total")


def test_detection_time_and_invalid_pixel_share() -> None:
    m = Metrics()
    m.detection_done(0.061, 0.08)
    m.detection_done(0.030, 0.25)
    s = samples(m)
    assert s[("edge_detection_seconds_count", ())] == 2
    assert s[("edge_detection_seconds_bucket", (("le", "0.05"),))] == 1
    assert s[("edge_detection_seconds_bucket", (("le", "0.075"),))] == 2
    assert s[("edge_invalid_pixel_share_bucket", (("le", "0.1"),))] == 1
    assert s[("edge_last_invalid_pixel_share", ())] == 0.25


def test_buckets_span_5_ms_to_10_s() -> None:
    assert TIME_BUCKETS_S[0] == 0.005 and TIME_BUCKETS_S[-1] == 10.0
    assert list(TIME_BUCKETS_S) == sorted(TIME_BUCKETS_S)


def test_errors_by_component_and_fault() -> None:
    m = Metrics()
    m.error("camera", "CAMERA_LOST")
    m.error("camera", "CAMERA_LOST")
    m.error("rfid", "RFID_NO_TAG")
    s = samples(m)
    assert s[("edge_errors_total", (("component", "camera"), ("fault", "CAMERA_LOST")))] == 2
    assert s[("edge_errors_total", (("component", "rfid"), ("fault", "RFID_NO_TAG")))] == 1


@pytest.mark.parametrize(
    "call",
    [
        lambda m: m.cycle_done("MAYBE", 1.0),
        lambda m: m.cycle_done("OK", -1.0),
        lambda m: m.cycle_done("OK", math.nan),
        lambda m: m.detection_done(0.1, 1.5),
        lambda m: m.error("toaster", "X"),
    ],
)
def test_wrong_calls_are_refused_and_count_nothing(call) -> None:  # type: ignore[no-untyped-def]
    m = Metrics()
    before = samples(m)
    with pytest.raises(ValueError):
        call(m)
    after = samples(m)
    # repr: NaN (no cycle yet) must stay NaN; uptime moves on by itself.
    assert {k: repr(v) for k, v in after.items() if "uptime" not in k[0]} == {
        k: repr(v) for k, v in before.items() if "uptime" not in k[0]
    }


def test_uptime_and_last_cycle_age_follow_the_clock() -> None:
    clock = FakeClock()
    m = Metrics(clock=clock)
    clock.now += 30.0
    s = samples(m)
    assert s[("edge_uptime_seconds", ())] == 30.0
    assert math.isnan(s[("edge_last_cycle_age_seconds", ())])
    m.cycle_done("OK", 1.0)
    clock.now += 4.5
    s = samples(m)
    assert s[("edge_last_cycle_age_seconds", ())] == 4.5
    assert s[("edge_uptime_seconds", ())] == 34.5


def test_health_snapshot_mirrored_into_gauges() -> None:
    m = Metrics()
    m.health(
        {
            "healthy": False,
            "components": {"camera": {"state": "ok"}, "plc": {"state": "down", "detail": "gone"}},
        }
    )
    s = samples(m)
    assert s[("edge_healthy", ())] == 0
    assert s[("edge_component_up", (("component", "camera"),))] == 1
    assert s[("edge_component_up", (("component", "plc"),))] == 0
    m.health({"healthy": True, "components": {}})
    assert samples(m)[("edge_healthy", ())] == 1


def test_two_appliances_do_not_share_numbers() -> None:
    a, b = Metrics(), Metrics()
    a.cycle_done("OK", 1.0)
    assert samples(b)[("edge_cycles_total", (("verdict", "OK"),))] == 0


def test_counts_from_many_threads_add_up() -> None:
    m = Metrics()

    def work() -> None:
        for _ in range(500):
            m.cycle_done("OK", 0.1)
            m.error("plc", "PLC_LOST")

    threads = [threading.Thread(target=work) for _ in range(8)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    s = samples(m)
    assert s[("edge_cycles_total", (("verdict", "OK"),))] == 4000
    assert s[("edge_cycle_seconds_count", ())] == 4000
    assert s[("edge_errors_total", (("component", "plc"), ("fault", "PLC_LOST")))] == 4000


def test_openmetrics_when_the_scraper_asks() -> None:
    m = Metrics()
    body, ctype = m.exposition("application/openmetrics-text; version=1.0.0")
    assert ctype.startswith("application/openmetrics-text")
    assert body.rstrip().endswith(b"# EOF")
