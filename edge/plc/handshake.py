"""The PLC handshake as a pure state machine: no I/O, no clock (time is passed in).

Both the Modbus server and the S7 client run this machine; they only move its
writes to the PLC and its view of the PLC's request fields back to it.

Every call returns a :class:`Step`: the events for the cell and the writes to
make, as *ordered groups* of field values. A link applies the groups in order
and each group as atomically as its transport allows.

Rules (the PLC programmer's version is in ``docs/plc.md``):

- **Trigger**: a request is ``trigger`` = 1 with a ``job_id`` (1..65535) not
  seen with the trigger before: a rising edge, or a new ``job_id`` while the
  trigger stayed high (the PLC's drop fell between two reads). It is accepted
  when ready: ``state`` = busy, ``verdict`` = 0, ``result_job_id`` = 0.
  Refused (``request_error``, no answer): job id 0, the previous request's
  job id on a new edge (which also clears ``result_job_id``, so the old result
  cannot pass for the new one), an edge (264) or a new job id (263) while
  busy. Answered at once with ``verdict`` 3: a request while starting (271)
  or faulted (the fault's code).
- **Answer** (a result, or a fault): ``result_job_id`` = 0, then the whole result
  block, then ``result_job_id`` = job id and ``result_seq`` + 1 with ``state``.
  A reader that sees the same ``result_job_id`` and ``result_seq`` before and
  after reading the block has read one result, never a mix.
- **Trigger drop**: the PLC clears ``trigger`` after the answer. A drop while
  busy is reported (:class:`TriggerDropped`); the answer still comes. A
  trigger held longer than ``trigger_hold_s`` after the answer is reported
  (265) until it drops.
- **Picked**: each change of ``picked`` to a non-zero index of a PICK slot of
  the last result reports that parcel removed (:class:`PickedReport`) and sets
  ``picked_ack`` to it; the PLC then writes 0 and ``picked_ack`` returns to 0.
  Other indices, and a parcel reported twice, are refused (266, 267).
- **Fault**: :meth:`Handshake.fault` latches ``state`` = fault with
  ``fault_code`` (answering a running request with it); a rising edge of
  ``fault_reset`` is reported (:class:`FaultResetRequest`) and clears
  ``request_error``; the owner clears the fault with :meth:`Handshake.clear_fault`
  once it has recovered.
- **Timeouts**: a request not answered within ``result_s`` is answered with
  fault 270 and reported (:class:`JobTimedOut`); a late result for it is refused.
- **Heartbeat**: :meth:`Handshake.beat` (the owner's proof of progress) adds 1
  at most every ``heartbeat_period_s``; nothing else moves it.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field

from edge.errors import PlcStateError
from edge.plc.block import ResultBlock, fault_block
from edge.plc.codec import Encoded, Encoder
from edge.plc.codes import InterfaceCode, RequestError, StateCode, VerdictCode
from edge.plc.regmap import RegisterMap

Value = bool | int | float | str
Writes = tuple[Mapping[str, Value], ...]

COUNTER_WRAP = 1 << 16


@dataclass(frozen=True)
class Request:
    """The PLC-owned fields as last read."""

    trigger: bool = False
    job_id: int = 0
    picked: int = 0
    fault_reset: bool = False


# ----------------------------------------------------------------------------- events


@dataclass(frozen=True)
class TriggerRequest:
    """The PLC asks for a detection; answer it with ``publish`` or ``answer_fault``."""

    job_id: int


@dataclass(frozen=True)
class TriggerDropped:
    """The PLC cleared ``trigger`` before the answer (the answer still comes)."""

    job_id: int


@dataclass(frozen=True)
class PickedReport:
    """The robot removed a parcel of the result for ``job_id``."""

    job_id: int
    index: int
    parcel_id: str


@dataclass(frozen=True)
class FaultResetRequest:
    """The PLC asks a faulted appliance to recover (``clear_fault`` when it has)."""


@dataclass(frozen=True)
class RequestRefused:
    """The PLC's request was nonsense; ``request_error`` shows ``error``."""

    error: RequestError
    detail: str


@dataclass(frozen=True)
class JobTimedOut:
    """No answer came within the result timeout: the PLC got fault 270 instead."""

    job_id: int


@dataclass(frozen=True)
class PlcLost:
    """The PLC is gone (S7: connection lost; Modbus: no client request for a while)."""

    detail: str


@dataclass(frozen=True)
class PlcBack:
    """The PLC is there again."""

    detail: str


PlcEvent = (
    TriggerRequest
    | TriggerDropped
    | PickedReport
    | FaultResetRequest
    | RequestRefused
    | JobTimedOut
    | PlcLost
    | PlcBack
)


@dataclass(frozen=True)
class Step:
    """What one call of the machine asks for: events for the owner, writes for the PLC."""

    events: tuple[PlcEvent, ...] = ()
    writes: Writes = ()


@dataclass(frozen=True)
class Timeouts:
    """The machine's time limits, seconds."""

    result_s: float = 60.0
    trigger_hold_s: float = 10.0
    heartbeat_period_s: float = 0.5


@dataclass
class _Pending:
    events: list[PlcEvent] = field(default_factory=list)
    writes: list[Mapping[str, Value]] = field(default_factory=list)
    status: dict[str, Value] = field(default_factory=dict)

    def step(self, regmap: RegisterMap) -> Step:
        groups = [*self.writes, self.status] if self.status else self.writes
        mapped = tuple(g for g in (_mapped(w, regmap) for w in groups) if g)
        return Step(tuple(self.events), mapped)


def _mapped(values: Mapping[str, Value], regmap: RegisterMap) -> Mapping[str, Value]:
    """The values of fields the map has (an encoded group has only those already)."""
    if isinstance(values, Encoded):
        return values
    return {k: v for k, v in values.items() if k in regmap}


class Handshake:
    """The handshake's state, advanced by the PLC's requests and the owner's calls."""

    def __init__(self, regmap: RegisterMap, timeouts: Timeouts | None = None) -> None:
        self.regmap = regmap
        self.encoder = Encoder(regmap)
        self.timeouts = timeouts or Timeouts()
        self.state = StateCode.STARTING
        self.fault_code = 0
        self.request_error = 0
        self.heartbeat = 0
        self.result_seq = 0
        self.result_job_id = 0
        self.busy_job: int | None = None
        self.last_request = Request()  # the PLC's fields as last seen
        self._busy_since = 0.0
        self._last_job = 0  # the last request's job id (accepted or answered)
        self._edge_job = 0  # job_id of the last request seen with trigger high
        self._trigger = False
        self._reset = False
        self._answered_at: float | None = None  # answer written while trigger was high
        self._held_reported = False
        self._picked = 0  # the last value of picked seen
        self._pickable: dict[int, str] = {}
        self._removed: set[int] = set()
        self._pick_job = 0
        self._last_beat: float | None = None

    # ------------------------------------------------------------------ owner's calls

    def initial(self) -> Step:
        """Every appliance-owned field, as the link writes it when it (re)starts."""
        p = _Pending()
        block = ResultBlock(VerdictCode.NONE, 0).values(self.regmap)
        p.writes += [{"result_job_id": 0}, {**block, "cycle_time_ms": 0}]
        p.status = self._status() | {
            "result_job_id": self.result_job_id,
            "result_seq": self.result_seq,
            "picked_ack": 0,
        }
        return p.step(self.regmap)

    def ready(self) -> Step:
        """The appliance finished starting."""
        if self.state is not StateCode.STARTING:
            return Step()
        self.state = StateCode.READY
        return Step(writes=({"state": int(self.state)},))

    def beat(self, now: float) -> Step:
        """The owner's cycle made progress: advance the heartbeat if its period has passed."""
        if self._last_beat is not None and now - self._last_beat < self.timeouts.heartbeat_period_s:
            return Step()
        self._last_beat = now
        self.heartbeat = (self.heartbeat + 1) % COUNTER_WRAP
        return Step(writes=({"heartbeat": self.heartbeat},))

    def publish(self, job_id: int, block: ResultBlock, now: float) -> Step:
        """Answer the running request with a result.

        Raises :class:`PlcStateError` if ``job_id`` is not waiting for an answer and
        :class:`PlcValueError` if a value does not fit its field; the state is then
        unchanged (the caller answers with a fault instead).
        """
        self._check_busy(job_id)
        p = _Pending()
        self._answer(p, job_id, block, now)
        return p.step(self.regmap)

    def answer_fault(self, job_id: int, code: int, now: float) -> Step:
        """Answer the running request with verdict 3 and ``code``; the appliance stays ready."""
        return self.publish(job_id, fault_block(code), now)

    def fault(self, code: int, now: float) -> Step:
        """Latch a fault (answering a running request with it) until :meth:`clear_fault`."""
        p = _Pending()
        self.state = StateCode.FAULT
        self.fault_code = code
        if self.busy_job is not None:
            self._answer(p, self.busy_job, fault_block(code), now)
        p.status.update(self._status())
        return p.step(self.regmap)

    def clear_fault(self) -> Step:
        """The owner has recovered from its fault."""
        if self.state is not StateCode.FAULT:
            return Step()
        self.state = StateCode.READY
        self.fault_code = 0
        return Step(writes=({"state": int(self.state), "fault_code": 0},))

    # ------------------------------------------------------------------ PLC's requests

    def update(self, req: Request, now: float) -> Step:
        """Advance on the PLC's request fields as just read (and on time)."""
        p = _Pending()
        self.last_request = req
        if req.fault_reset and not self._reset:
            p.events.append(FaultResetRequest())
            self._set_error(p, 0)
        self._reset = req.fault_reset
        self._on_picked(p, req.picked)
        self._on_trigger(p, req, now)
        if self.busy_job is not None and now - self._busy_since > self.timeouts.result_s:
            job = self.busy_job
            p.events.append(JobTimedOut(job))
            self._answer(p, job, fault_block(int(InterfaceCode.RESULT_TIMEOUT)), now)
        return p.step(self.regmap)

    def _on_picked(self, p: _Pending, picked: int) -> None:
        if picked == self._picked:
            return
        self._picked = picked
        if picked == 0:
            p.status["picked_ack"] = 0
        elif picked in self._removed:
            self._refuse(
                p, RequestError.PICKED_TWICE, f"picked {picked}: parcel already reported as removed"
            )
        elif picked not in self._pickable:
            known = sorted(self._pickable) or "none"
            self._refuse(
                p,
                RequestError.PICKED_UNKNOWN,
                f"picked {picked}: not a PICK slot of the last result (PICK: {known})",
            )
        else:
            self._removed.add(picked)
            p.events.append(PickedReport(self._pick_job, picked, self._pickable[picked]))
            p.status["picked_ack"] = picked

    def _on_trigger(self, p: _Pending, req: Request, now: float) -> None:
        rising = req.trigger and not self._trigger
        falling = self._trigger and not req.trigger
        self._trigger = req.trigger
        if req.trigger and (rising or req.job_id != self._edge_job):
            # A request: an edge, or a new job_id while trigger stayed high (the drop
            # after the previous answer fell between two reads of the request fields).
            self._edge_job = req.job_id
            self._answered_at = None
            self._held_reported = False
            self._on_request(p, req.job_id, rising, now)
        elif falling:
            if self.busy_job is not None:
                p.events.append(TriggerDropped(self.busy_job))
            if self.request_error in (RequestError.TRIGGER_HELD, RequestError.JOB_ID_CHANGED):
                self._set_error(p, 0)
        elif (
            req.trigger
            and self._answered_at is not None
            and not self._held_reported
            and now - self._answered_at > self.timeouts.trigger_hold_s
        ):
            self._held_reported = True
            self._refuse(
                p,
                RequestError.TRIGGER_HELD,
                f"trigger still high {self.timeouts.trigger_hold_s:g} s after "
                f"answering job {self._last_job}",
            )

    def _on_request(self, p: _Pending, job: int, rising: bool, now: float) -> None:
        if job == 0:
            self._refuse(p, RequestError.JOB_ID_ZERO, "trigger raised with job_id 0")
        elif self.busy_job is not None and rising:
            self._refuse(
                p,
                RequestError.TRIGGER_WHILE_BUSY,
                f"trigger raised for job {job} while job {self.busy_job} runs",
            )
        elif self.busy_job is not None:
            self._refuse(
                p,
                RequestError.JOB_ID_CHANGED,
                f"job_id changed to {job} while job {self.busy_job} runs",
            )
        elif job == self._last_job:
            self._refuse(
                p,
                RequestError.JOB_ID_REPEATED,
                f"trigger raised again with job_id {job}: use a new job id",
            )
            self.result_job_id = 0
            p.writes.append({"result_job_id": 0, "verdict": int(VerdictCode.NONE)})
        elif self.state is StateCode.STARTING:
            self._last_job = job
            self._set_error(p, 0)
            self._answer(p, job, fault_block(int(InterfaceCode.NOT_READY)), now)
        elif self.state is StateCode.FAULT:
            self._last_job = job
            self._set_error(p, 0)
            self._answer(p, job, fault_block(self.fault_code), now)
        else:
            self._last_job = job
            self.busy_job, self._busy_since = job, now
            self.state = StateCode.BUSY
            self.result_job_id = 0
            self._set_error(p, 0)
            p.writes.append({"result_job_id": 0, "verdict": int(VerdictCode.NONE)})
            p.status["state"] = int(self.state)
            p.events.append(TriggerRequest(job))

    # ------------------------------------------------------------------ helpers

    def _check_busy(self, job_id: int) -> None:
        if self.busy_job != job_id:
            waiting = f"job {self.busy_job} is" if self.busy_job is not None else "no job is"
            raise PlcStateError(f"cannot answer job {job_id}: {waiting} waiting for an answer")

    def _answer(self, p: _Pending, job: int, block: ResultBlock, now: float) -> None:
        values = block.values(self.regmap)  # a new dict, of the map's fields only
        busy = self.busy_job == job
        if "cycle_time_ms" in self.regmap:
            values["cycle_time_ms"] = max(0.0, (now - self._busy_since) * 1000.0) if busy else 0
        # Encoded here, once, so that a value beyond its field refuses before any state
        # changes; the link writes these raws as they are.
        body = self.encoder.check(values)
        if busy:
            self.busy_job = None
            if self.state is StateCode.BUSY:
                self.state = StateCode.READY
        self.result_seq = (self.result_seq + 1) % COUNTER_WRAP
        self.result_job_id = job
        self._pickable = block.pickable
        self._removed = set()
        self._pick_job = job
        self._answered_at = now if self._trigger else None
        p.writes += [
            {"result_job_id": 0},
            body,
            {"result_job_id": job, "result_seq": self.result_seq, "state": int(self.state)},
        ]

    def _refuse(self, p: _Pending, error: RequestError, detail: str) -> None:
        p.events.append(RequestRefused(error, detail))
        self._set_error(p, int(error))

    def _set_error(self, p: _Pending, code: int) -> None:
        if self.request_error != code:
            self.request_error = code
            p.status["request_error"] = code

    def _status(self) -> dict[str, Value]:
        return {
            "heartbeat": self.heartbeat,
            "state": int(self.state),
            "fault_code": self.fault_code,
            "request_error": self.request_error,
        }


def request_from_values(values: Mapping[str, Value]) -> Request:
    """A :class:`Request` from decoded PLC-owned fields (``fault_reset`` is optional)."""
    return Request(
        bool(values["trigger"]),
        int(values["job_id"]),
        int(values["picked"]),
        bool(values.get("fault_reset", False)),
    )
