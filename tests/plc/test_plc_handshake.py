"""The handshake state machine, transition by transition (pure: no I/O, time passed in)."""

from __future__ import annotations

from typing import Any

import pytest
import yaml
from plc_helpers import MODBUS_MAP, detection

from edge.errors import PlcStateError
from edge.plc.block import result_block
from edge.plc.codes import RequestError, SlotStatus, StateCode, VerdictCode
from edge.plc.config import CellCalibration
from edge.plc.handshake import (
    FaultResetRequest,
    Handshake,
    JobTimedOut,
    PickedReport,
    Request,
    RequestRefused,
    Step,
    Timeouts,
    TriggerDropped,
    TriggerRequest,
)
from edge.plc.regmap import RegisterMap, parse_map
from edge.result import Verdict

T = Timeouts(result_s=10.0, trigger_hold_s=5.0, heartbeat_period_s=0.5)


def merged(step: Step) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for group in step.writes:
        out.update(group)
    return out


def refused(step: Step) -> list[RequestError]:
    return [e.error for e in step.events if isinstance(e, RequestRefused)]


@pytest.fixture
def hs(modbus_map: RegisterMap) -> Handshake:
    h = Handshake(modbus_map, T)
    h.initial()
    h.ready()
    return h


def block(n: int = 3, verdict: Verdict = Verdict.OK):  # type: ignore[no-untyped-def]
    return result_block(detection(n, verdict), CellCalibration(), 20)


def accept(hs: Handshake, job: int, now: float = 0.0) -> Step:
    hs.update(Request(trigger=False, job_id=job), now)
    step = hs.update(Request(trigger=True, job_id=job), now)
    assert step.events == (TriggerRequest(job),)
    return step


def answer(hs: Handshake, job: int, now: float = 1.0, n: int = 3) -> Step:
    accept(hs, job, now - 1.0)
    return hs.publish(job, block(n), now)


def test_initial_writes_every_appliance_field_and_starts_starting(modbus_map: RegisterMap) -> None:
    h = Handshake(modbus_map, T)
    values = merged(h.initial())
    assert {f.name for f in modbus_map.owned_by_appliance()} == set(values)
    assert values["state"] == StateCode.STARTING
    assert values["result_job_id"] == 0 and values["verdict"] == 0
    assert h.ready().writes == ({"state": StateCode.READY},)
    assert h.ready() == Step()


def test_trigger_while_starting_is_answered_not_ready(modbus_map: RegisterMap) -> None:
    h = Handshake(modbus_map, T)
    step = h.update(Request(trigger=True, job_id=4), 0.0)
    assert not [e for e in step.events if isinstance(e, TriggerRequest)]
    values = merged(step)
    assert (values["result_job_id"], values["verdict"], values["reason_code"]) == (4, 3, 271)


def test_accept_invalidates_the_old_result_and_goes_busy(hs: Handshake) -> None:
    step = accept(hs, 7)
    assert step.writes[0] == {"result_job_id": 0, "verdict": 0}
    assert merged(step)["state"] == StateCode.BUSY
    assert hs.state is StateCode.BUSY and hs.busy_job == 7


def test_publish_writes_block_then_job_id_and_seq(hs: Handshake) -> None:
    accept(hs, 7, now=10.0)
    step = hs.publish(7, block(), 10.25)
    first, body, header = step.writes
    assert first == {"result_job_id": 0}
    assert body["verdict"] == VerdictCode.OK and body["parcel_count"] == 3
    assert body["parcels[0].status"] == SlotStatus.PICK
    assert body["cycle_time_ms"] == pytest.approx(250.0)
    assert "result_job_id" not in body and "result_seq" not in body
    assert header == {"result_job_id": 7, "result_seq": 1, "state": StateCode.READY}
    assert hs.state is StateCode.READY and hs.busy_job is None
    assert hs.update(Request(trigger=True, job_id=7), 10.3) == Step()  # held: nothing new


def test_publish_for_a_job_not_waiting_is_refused(hs: Handshake) -> None:
    with pytest.raises(PlcStateError, match="cannot answer job 3: no job is waiting"):
        hs.publish(3, block(), 0.0)
    accept(hs, 4)
    with pytest.raises(PlcStateError, match="cannot answer job 3: job 4 is waiting"):
        hs.publish(3, block(), 0.0)


def test_a_new_request_needs_a_new_edge_and_a_new_job_id(hs: Handshake) -> None:
    answer(hs, 1)
    assert hs.update(Request(trigger=False, job_id=1), 2.0).events == ()
    step = hs.update(Request(trigger=True, job_id=1), 2.1)
    assert refused(step) == [RequestError.JOB_ID_REPEATED]
    assert {"result_job_id": 0, "verdict": 0} in step.writes  # the old answer cannot pass
    assert merged(step)["request_error"] == RequestError.JOB_ID_REPEATED
    hs.update(Request(trigger=False, job_id=1), 2.2)
    step = hs.update(Request(trigger=True, job_id=2), 2.3)
    assert step.events == (TriggerRequest(2),)
    assert merged(step)["request_error"] == 0


def test_job_id_zero_is_refused_without_an_answer(hs: Handshake) -> None:
    step = hs.update(Request(trigger=True, job_id=0), 0.0)
    assert refused(step) == [RequestError.JOB_ID_ZERO]
    assert "result_job_id" not in merged(step) and hs.state is StateCode.READY


def test_trigger_drop_while_busy_is_reported_and_the_answer_still_comes(hs: Handshake) -> None:
    accept(hs, 5)
    assert hs.update(Request(trigger=False, job_id=5), 0.5).events == (TriggerDropped(5),)
    step = hs.update(Request(trigger=True, job_id=6), 0.6)
    assert refused(step) == [RequestError.TRIGGER_WHILE_BUSY]
    assert merged(hs.publish(5, block(), 1.0))["result_job_id"] == 5


def test_a_new_job_id_while_trigger_stayed_high_is_a_new_request(hs: Handshake) -> None:
    answer(hs, 1)  # the PLC's drop to 0 fell between two reads: only the new id is seen
    assert hs.update(Request(trigger=True, job_id=2), 1.1).events == (TriggerRequest(2),)


def test_job_id_changed_while_busy_is_refused_once(hs: Handshake) -> None:
    accept(hs, 1)
    assert refused(hs.update(Request(trigger=True, job_id=2), 0.1)) == [RequestError.JOB_ID_CHANGED]
    assert hs.update(Request(trigger=True, job_id=2), 0.2).events == ()
    assert hs.busy_job == 1
    step = hs.update(Request(trigger=False, job_id=2), 0.3)
    assert step.events == (TriggerDropped(1),)
    assert merged(step)["request_error"] == 0


def test_trigger_held_after_the_answer_is_reported_once_until_dropped(hs: Handshake) -> None:
    answer(hs, 1, now=1.0)
    assert hs.update(Request(trigger=True, job_id=1), 5.9).events == ()
    assert refused(hs.update(Request(trigger=True, job_id=1), 6.1)) == [RequestError.TRIGGER_HELD]
    assert hs.update(Request(trigger=True, job_id=1), 100.0).events == ()
    step = hs.update(Request(trigger=False, job_id=1), 100.1)
    assert merged(step)["request_error"] == 0
    assert hs.update(Request(trigger=True, job_id=2), 100.2).events == (TriggerRequest(2),)


def test_picked_reports_a_removed_parcel_with_a_four_phase_ack(hs: Handshake) -> None:
    answer(hs, 1)
    step = hs.update(Request(trigger=False, job_id=1, picked=2), 2.0)
    assert step.events == (PickedReport(1, 2, "P1"),)
    assert merged(step) == {"picked_ack": 2}
    assert hs.update(Request(trigger=False, job_id=1, picked=2), 2.1).events == ()
    assert merged(hs.update(Request(trigger=False, job_id=1, picked=0), 2.2)) == {"picked_ack": 0}
    assert refused(hs.update(Request(picked=2, job_id=1), 2.3)) == [RequestError.PICKED_TWICE]
    assert refused(hs.update(Request(picked=9, job_id=1), 2.4)) == [RequestError.PICKED_UNKNOWN]
    assert refused(hs.update(Request(picked=4, job_id=1), 2.5)) == [
        RequestError.PICKED_UNKNOWN
    ]  # the hidden parcel is not a slot


def test_picked_refers_to_the_latest_result_only(hs: Handshake) -> None:
    answer(hs, 1, n=3)
    hs.update(Request(trigger=False, job_id=1, picked=3), 2.0)
    hs.update(Request(trigger=False, job_id=1, picked=0), 2.1)
    accept(hs, 2, 3.0)
    hs.publish(2, block(2, Verdict.NOK), 4.0)
    assert refused(hs.update(Request(job_id=2, picked=1), 5.0)) == [RequestError.PICKED_UNKNOWN]


def test_picked_is_processed_before_a_trigger_in_the_same_read(hs: Handshake) -> None:
    answer(hs, 1)
    hs.update(Request(trigger=False, job_id=1), 2.0)
    step = hs.update(Request(trigger=True, job_id=2, picked=1), 2.1)
    assert step.events == (PickedReport(1, 1, "P0"), TriggerRequest(2))


def test_fault_answers_the_running_job_and_latches(hs: Handshake) -> None:
    accept(hs, 3)
    step = hs.fault(211, 0.5)
    values = merged(step)
    assert (values["result_job_id"], values["verdict"], values["reason_code"]) == (3, 3, 211)
    assert (values["state"], values["fault_code"]) == (StateCode.FAULT, 211)
    hs.update(Request(trigger=False, job_id=3), 0.6)
    step = hs.update(Request(trigger=True, job_id=4), 0.7)
    assert not [e for e in step.events if isinstance(e, TriggerRequest)]
    assert (merged(step)["result_job_id"], merged(step)["reason_code"]) == (4, 211)
    assert hs.state is StateCode.FAULT


def test_fault_reset_edge_is_reported_once_and_the_owner_clears(hs: Handshake) -> None:
    hs.fault(220, 0.0)
    hs.update(Request(job_id=0), 0.05)  # job id 0 with no trigger: nothing
    hs.update(Request(trigger=True, job_id=0), 0.1)  # leaves request_error 261
    hs.update(Request(trigger=False, job_id=0), 0.15)
    step = hs.update(Request(fault_reset=True), 0.2)
    assert step.events == (FaultResetRequest(),)
    assert merged(step)["request_error"] == 0
    assert hs.update(Request(fault_reset=True), 0.3).events == ()
    assert hs.state is StateCode.FAULT  # the owner decides whether it has recovered
    assert merged(hs.clear_fault()) == {"state": StateCode.READY, "fault_code": 0}
    assert hs.clear_fault() == Step()


def test_answer_fault_keeps_the_appliance_ready(hs: Handshake) -> None:
    accept(hs, 8)
    values = merged(hs.answer_fault(8, 230, 1.0))
    assert (values["verdict"], values["reason_code"], values["state"]) == (3, 230, StateCode.READY)


def test_no_answer_in_time_is_answered_270_and_a_late_result_refused(hs: Handshake) -> None:
    accept(hs, 9, now=0.0)
    assert hs.update(Request(trigger=True, job_id=9), 9.9).events == ()
    step = hs.update(Request(trigger=True, job_id=9), 10.1)
    assert JobTimedOut(9) in step.events
    assert (merged(step)["result_job_id"], merged(step)["reason_code"]) == (9, 270)
    with pytest.raises(PlcStateError):
        hs.publish(9, block(), 10.2)


def test_heartbeat_moves_only_when_beaten_at_most_once_a_period(hs: Handshake) -> None:
    assert merged(hs.beat(0.0)) == {"heartbeat": 1}
    assert hs.beat(0.4) == Step()
    assert merged(hs.beat(0.5)) == {"heartbeat": 2}
    hs.update(Request(), 100.0)
    assert hs.heartbeat == 2  # requests and time alone never move it
    hs.heartbeat = 65535
    assert merged(hs.beat(1.0)) == {"heartbeat": 0}


def test_result_seq_counts_every_answer_and_wraps(hs: Handshake) -> None:
    answer(hs, 1)
    hs.result_seq = 65535
    hs.update(Request(trigger=False, job_id=1), 2.0)
    assert merged(answer(hs, 2, now=3.0))["result_seq"] == 0


def test_a_map_without_the_optional_fields_still_works() -> None:
    data = yaml.safe_load(MODBUS_MAP.read_text())
    optional = {
        "fault_code",
        "request_error",
        "picked_ack",
        "reason_parcel",
        "cycle_time_ms",
        "pallet_id",
        "fault_reset",
    }
    data["fields"] = [f for f in data["fields"] if f["name"] not in optional]
    minimal = parse_map(data, "minimal.yaml")
    h = Handshake(minimal, T)
    assert set(merged(h.initial())) == {f.name for f in minimal.owned_by_appliance()}
    h.ready()
    answer(h, 1)
    assert merged(h.update(Request(job_id=1, picked=1), 2.0)) == {}


def test_an_unencodable_result_leaves_the_state_unchanged(hs: Handshake) -> None:
    from dataclasses import replace

    from edge.errors import PlcValueError

    accept(hs, 1)
    bad = block()
    bad = replace(bad, slots=(replace(bad.slots[0], x=1e12), *bad.slots[1:]))
    with pytest.raises(PlcValueError, match=r"parcels\[0\].x"):
        hs.publish(1, bad, 1.0)
    assert hs.busy_job == 1 and hs.result_seq == 0
    assert merged(hs.answer_fault(1, 272, 1.1))["reason_code"] == 272
