"""Every reason and fault has one PLC number, in its documented range."""

from __future__ import annotations

from edge.errors import FaultCode
from edge.plc.codes import (
    FAULT_CODES,
    FAULT_RANGE,
    NOK_RANGE,
    NORMAL_CODES,
    NORMAL_RANGE,
    REASON_CODES,
    InterfaceCode,
    RequestError,
    code_rows,
)
from edge.result import ReasonCode


def test_every_reason_code_has_a_nok_number() -> None:
    assert set(REASON_CODES) == set(ReasonCode)
    assert all(n in NOK_RANGE for n in REASON_CODES.values())


def test_every_fault_code_has_a_fault_number() -> None:
    assert set(FAULT_CODES) == set(FaultCode)
    assert all(n in FAULT_RANGE for n in FAULT_CODES.values())
    assert FAULT_CODES[FaultCode.PLC_BAD_REQUEST] == RequestError.PLC_BAD_REQUEST


def test_numbers_are_unique_and_documented() -> None:
    numbers = [
        *NORMAL_CODES.values(),
        *REASON_CODES.values(),
        *FAULT_CODES.values(),
        *(int(e) for e in RequestError if e is not RequestError.PLC_BAD_REQUEST),
        *(int(e) for e in InterfaceCode),
    ]
    assert len(numbers) == len(set(numbers))
    assert all(n in NORMAL_RANGE for n in NORMAL_CODES.values())
    assert all(int(e) in FAULT_RANGE for e in (*RequestError, *InterfaceCode))
    rows = code_rows()
    assert [r[0] for r in rows] == sorted({0, *numbers})
    assert all(r[3] for r in rows)
